"""`plbm-lab`: the demo launcher, the paper's experiments, benchmarks and data reports."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from shared.errors import PlbmError

JsonFlag = Annotated[bool, tyro.conf.arg(name="json")]


def datastats(data: list[Path] | None = None, out: Path = Path("docs"), seed: int = 0, json_out: JsonFlag = False
              ) -> None:
    """Compare the synthetic corpus with real clips: limb ratios, wrist speeds, hands above the shoulder, jerk.

    Args:
        data: real clips (files or folders); e.g. ../shared/data/bandai.
        out: folder for the PNG stick figures and histogram.
        seed: seed of the synthetic corpus.
        json_out: print the statistics as JSON.
    """
    from experiments.datastats import markdown_table, motion_stats, speed_histogram
    from experiments.stickfigure import style_sheet
    from shared.data.load import load_clips
    from shared.data.synth_gestures import STYLES, GestureSynth, Segment, Subject, gesture_corpus

    stats = [motion_stats("synthetic", gesture_corpus(seed=seed)),
             motion_stats("synthetic, no sensor noise", gesture_corpus(seed=seed, noisy=False))]
    if data:
        stats.append(motion_stats("real: " + ", ".join(p.name for p in data), load_clips(list(data), fps=30.0)))
    rng = np.random.default_rng(seed)
    synth = GestureSynth()
    style_sheet({s: synth.clip([Segment(s, 4.0)], Subject(), rng).joints for s in STYLES},
                out / "synthetic_styles.png", "synthetic styles: front and side views, 6 poses over 4 s")
    speed_histogram(stats, out / "wrist_speed.png")
    if json_out:
        print(json.dumps([s.row() for s in stats], indent=2))
    else:
        print(markdown_table(stats))


def main(argv: list[str] | None = None) -> int:
    """Entry point of `plbm-lab`."""
    np.seterr(all="ignore")
    commands = {"datastats": datastats}
    try:
        tyro.extras.subcommand_cli_from_dict(commands, args=argv, prog="plbm-lab")
    except PlbmError as exc:
        print(f"plbm-lab: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
