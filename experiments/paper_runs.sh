#!/usr/bin/env bash
# The full runs behind experiments/RESULTS.md (about two and a half hours on 2 cores), then the report.
# Usage: experiments/paper_runs.sh [DATA_DIR]   (DATA_DIR defaults to ../shared/data: bandai/ and kinect/)
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${1:-../shared/data}
LAB=${LAB:-.venv/bin/plbm-lab}
SPLIT=${SPLIT:-.venv/bin/plbm-data}
RUNS=runs/paper
mapfile -t TEST < <($SPLIT split "$DATA/bandai" --which test)
mapfile -t VAL < <($SPLIT split "$DATA/bandai" --which validation)
K="$DATA/kinect"

# the default models (the recency-pooled pair), then the paper's mean pooling (`--models mocap`) as `<run>_mean`
M="--models mocap"
synthetic() {
  $LAB reconstruct --out $RUNS/synthetic/reconstruct --json > /dev/null
  $LAB associator --out $RUNS/synthetic/associator --json > /dev/null
  $LAB dropout --out $RUNS/synthetic/dropout --json > /dev/null
  $LAB collision --out $RUNS/synthetic/collision --json > /dev/null
  $LAB follow --max-sequences 8 --out $RUNS/synthetic/follow --json > /dev/null  # the executed motion, by mode
  $LAB predictability --out $RUNS/synthetic/predictability --json > /dev/null  # what a gap fill can give
  $LAB reconstruct $M --out $RUNS/synthetic/reconstruct_mean --json > /dev/null
  $LAB associator $M --out $RUNS/synthetic/associator_mean --json > /dev/null
  $LAB dropout $M --out $RUNS/synthetic/dropout_mean --json > /dev/null
  $LAB collision $M --out $RUNS/synthetic/collision_mean --json > /dev/null
}
real() {
  for m in "" "$M"; do
    sfx=${m:+_mean}
    $LAB reconstruct "${TEST[@]}" $m --out $RUNS/bandai/reconstruct$sfx --json > /dev/null
    $LAB reconstruct "$K" $m --out $RUNS/kinect/reconstruct$sfx --json > /dev/null
    $LAB dropout --data "$K/drawlines.csv" --validation "$K/wavehand.csv" $m --out $RUNS/kinect/dropout_drawlines$sfx \
      --json > /dev/null
    $LAB dropout --data "$K/wavehand.csv" --validation "$K/drawlines.csv" $m --out $RUNS/kinect/dropout_wavehand$sfx \
      --json > /dev/null
    $LAB collision --data "$K" $m --out $RUNS/kinect/collision$sfx --json > /dev/null
    $LAB dropout --data "${TEST[@]}" --validation "${VAL[@]}" $m --out $RUNS/bandai/dropout$sfx --json > /dev/null
    $LAB collision --data "${TEST[@]}" $m --out $RUNS/bandai/collision$sfx --json > /dev/null
  done
  # what the live robot executes, by decoding mode and loss (the default pair): the mode is chosen on half the
  # validation takes (the Kalman baseline tuned on the other half), then scored on the test takes and the captures
  n=$(( ${#VAL[@]} / 2 ))
  $LAB follow --data "${VAL[@]:0:$n}" --validation "${VAL[@]:$n}" --out $RUNS/bandai/follow_validation --json > /dev/null
  $LAB follow --data "${TEST[@]}" --validation "${VAL[@]}" --out $RUNS/bandai/follow --json > /dev/null
  $LAB follow --data "$K/drawlines.csv" --validation "$K/wavehand.csv" --replicas 5 \
    --out $RUNS/kinect/follow_drawlines --json > /dev/null
  $LAB follow --data "$K/wavehand.csv" --validation "$K/drawlines.csv" --replicas 5 \
    --out $RUNS/kinect/follow_wavehand --json > /dev/null
  # what a gap fill can give: the jerk's split, and a linear predictor fitted on the clips themselves (a bound)
  $LAB predictability --data "${TEST[@]}" --fit "${VAL[@]}" --out $RUNS/bandai/predictability --json > /dev/null
  $LAB predictability --data "$K" --out $RUNS/kinect/predictability --json > /dev/null
}
PART=${PART:-all}  # all | synthetic | real
if [ "$PART" != real ]; then synthetic & s=$!; fi
if [ "$PART" != synthetic ]; then real & r=$!; fi
[ -z "${s:-}" ] || wait "$s"
[ -z "${r:-}" ] || wait "$r"
$LAB report --collect $RUNS/synthetic --dataset synthetic --figures
$LAB report --collect $RUNS/bandai --dataset mocap  # a folder named after the licensed data set holds no data, but
# is kept out of the tree all the same
$LAB report --collect $RUNS/kinect --dataset kinect
