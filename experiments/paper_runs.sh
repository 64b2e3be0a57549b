#!/usr/bin/env bash
# The full runs behind experiments/RESULTS.md (about an hour on 2 cores), then the report.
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

synthetic() {
  $LAB reconstruct --out $RUNS/synthetic/reconstruct --json > /dev/null
  $LAB reconstruct --models mocap.recency --out $RUNS/synthetic/reconstruct_recency --json > /dev/null
  $LAB associator --out $RUNS/synthetic/associator --json > /dev/null
  $LAB dropout --out $RUNS/synthetic/dropout --json > /dev/null
  $LAB collision --out $RUNS/synthetic/collision --json > /dev/null
}
real() {
  $LAB reconstruct "${TEST[@]}" --out $RUNS/bandai/reconstruct --json > /dev/null
  $LAB reconstruct "$K" --out $RUNS/kinect/reconstruct --json > /dev/null
  $LAB reconstruct "${TEST[@]}" --models mocap.recency --out $RUNS/bandai/reconstruct_recency --json > /dev/null
  $LAB reconstruct "$K" --models mocap.recency --out $RUNS/kinect/reconstruct_recency --json > /dev/null
  $LAB dropout --data "$K/drawlines.csv" --validation "$K/wavehand.csv" --out $RUNS/kinect/dropout_drawlines --json > /dev/null
  $LAB dropout --data "$K/wavehand.csv" --validation "$K/drawlines.csv" --out $RUNS/kinect/dropout_wavehand --json > /dev/null
  $LAB collision --data "$K" --out $RUNS/kinect/collision --json > /dev/null
  $LAB dropout --data "${TEST[@]}" --validation "${VAL[@]}" --out $RUNS/bandai/dropout --json > /dev/null
  $LAB collision --data "${TEST[@]}" --out $RUNS/bandai/collision --json > /dev/null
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
