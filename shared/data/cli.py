"""`plbm-data`: inspect, convert and synthesize data."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import tyro

from shared.data.corpus import save_corpus
from shared.data.load import expand_paths, load_clips
from shared.data.openface import load_openface
from shared.data.scenarios import SCENARIO_SETS
from shared.data.splits import SPLITS, Split, split_of
from shared.data.synth_gestures import gesture_corpus
from shared.face_features import face_features
from shared.process import cli_main


def inspect(paths: Annotated[list[Path], tyro.conf.Positional], json_out: Annotated[bool, tyro.conf.arg(name="json")]
            = False, units: str | None = None, fps: float | None = None) -> None:
    """Report what a recording holds: format, rate, frames, joints mapped, limb lengths.

    Args:
        paths: files or folders (BVH, MSRC-12 or Kinect v2 CSV, corpus npz, OpenFace CSV, a video of a person:
            mp4, avi, mov, mkv, tracked with MediaPipe).
        json_out: print JSON (one object per clip; one object if one clip).
        units: BVH units (m, cm, mm, in, cmu); detected from the skeleton's size when omitted.
        fps: resample to this rate first [Hz]; the file's own rate when omitted.
    """
    reports: list[dict[str, Any]] = []
    for path in expand_paths(list(paths)):
        if path.suffix.lower() == ".csv" and _is_openface(path):
            face = load_openface(path, fps=fps or 30.0)
            feats = face_features(face.landmarks)
            reports.append({"name": face.name, "format": "openface", "fps": face.fps, "frames": len(face.landmarks),
                            "duration_s": round(len(face.landmarks) / face.fps, 4),
                            "feature_std": round(float(feats.std(axis=0).mean()), 5)})
            continue
        reports.extend(c.summary() for c in load_clips([path], fps=fps, units=units))
    if json_out:
        print(json.dumps(reports[0] if len(reports) == 1 else reports, indent=2))
        return
    for r in reports:
        lengths = ", ".join(f"{k} {v:.3f}" for k, v in r.get("limb_lengths_m", {}).items())
        print(f"{r['name']}: {r['format']}, {r['fps']:g} fps, {r['frames']} frames ({r['duration_s']:.1f} s)")
        if lengths:
            print(f"  limbs [m]: {lengths}; hand above shoulder in {100 * r['hand_above_shoulder_frac']:.0f}% "
                  f"of frames; missing joints: {', '.join(r['joints_missing']) or 'none'}")
        if "tracked_frac" in r:
            print(f"  tracked in {100 * r['tracked_frac']:.0f}% of the frames (the face in "
                  f"{100 * r.get('face_frac', 0):.0f}%)")
        if r.get("never_tracked"):
            print(f"  never tracked (left out; the features do not need them): {', '.join(r['never_tracked'])}")
        if r.get("glitches"):
            print(f"  {r['glitches']} arm joint readings taken for a sensor's glitches (filled from their neighbours)")
        if r.get("cut_short_line"):
            print(f"  line {r['cut_short_line']} cut short (the capture stopped while it wrote): left out")


def _is_openface(path: Path) -> bool:
    with path.open(encoding="utf-8", errors="replace") as f:
        return "x_0" in [h.strip() for h in f.readline().split(",")]


def convert(paths: Annotated[list[Path], tyro.conf.Positional], out: Path, fps: float = 30.0,
            units: str | None = None) -> None:
    """Convert recordings to one canonical .npz (joints (N, 20, 3) in metres, take index, labels).

    Args:
        paths: files or folders (BVH, MSRC-12 CSV, videos of a person).
        out: the .npz file to write.
        fps: target rate [Hz].
        units: BVH units; detected when omitted.
    """
    clips = load_clips(list(paths), fps=fps, units=units)
    save_corpus(out, clips)
    print(json.dumps({"out": str(out), "clips": len(clips), "frames": int(sum(c.frames for c in clips)), "fps": fps}))


def synth(kind: Literal["gestures", "identity", "expression"] = "gestures", seed: int = 0, out: Path =
          Path("synthetic.npz"), n: int | None = None, fps: float = 30.0) -> None:
    """Write the built-in synthetic data: gesture clips, or the identity / expression three-channel sets.

    Args:
        kind: gestures (labelled styles), identity or expression (faces + gestures, paper §3.5).
        seed: random seed; the same seed gives the same file.
        out: the .npz file to write.
        n: number of clips (gestures: 24) or sequences (sets: 15).
        fps: frame rate [Hz].
    """
    if kind == "gestures":
        clips = gesture_corpus(seed=seed, n_clips=n or 24, fps=fps)
        save_corpus(out, clips)
        frames = sum(c.frames for c in clips)
        count = len(clips)
    else:
        scenes = SCENARIO_SETS[kind](seed=seed, n=n or 15, fps=fps)
        save_corpus(out, [], scenes)
        frames = sum(s.gesture.frames for s in scenes)
        count = len(scenes)
    print(json.dumps({"out": str(out), "kind": kind, "seed": seed, "sequences": count, "frames": int(frames)}))


def split(paths: Annotated[list[Path], tyro.conf.Positional], which: Split = "test",
          json_out: Annotated[bool, tyro.conf.arg(name="json")] = False) -> None:
    """List the recordings of one split (train, validation or test; shared/data/splits.py), one path per line.

    For example `plbm-lab dropout --data $(plbm-data split ../shared/data/bandai --which test)`.

    Args:
        paths: files or folders.
        which: the split to list.
        json_out: print {split: [paths]} for every split instead.
    """
    files = expand_paths(list(paths))
    if json_out:
        print(json.dumps({k: [str(f) for f in files if split_of(f.stem) == k] for k in SPLITS}, indent=2))
        return
    for f in files:
        if split_of(f.stem) == which:
            print(f)


def main(argv: list[str] | None = None) -> int:
    """Entry point of `plbm-data`."""
    np.seterr(all="ignore")
    commands: dict[str, Any] = {"inspect": inspect, "convert": convert, "synth": synth, "split": split}
    return cli_main("plbm-data", lambda: tyro.extras.subcommand_cli_from_dict(commands, args=argv, prog="plbm-data"))


if __name__ == "__main__":
    raise SystemExit(main())
