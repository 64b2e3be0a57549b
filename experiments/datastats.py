"""Statistics that show whether synthetic motion looks human: compared with real mocap clips."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from shared.data.clip import Clip
from shared.features import limb_lengths, to_torso_frame
from shared.metrics import jerk_index
from shared.skeleton import INDEX


@dataclass
class MotionStats:
    """Pooled statistics of a set of clips."""

    name: str
    clips: int
    minutes: float
    forearm_over_upper_arm: float
    upper_arm_over_shoulder_width: float
    wrist_speed_m_s: dict[str, float]  # percentiles of both wrists' speed
    hand_above_shoulder_frac: float
    jerk_index: float  # eq. (31) on the unstandardized limb vectors
    wrist_speeds: np.ndarray  # pooled samples, for the histogram

    def row(self) -> dict[str, Any]:
        """The JSON-able part."""
        return {k: v for k, v in self.__dict__.items() if k != "wrist_speeds"}


def motion_stats(name: str, clips: list[Clip]) -> MotionStats:
    """Pool the statistics over clips (all at one rate)."""
    ratios, widths, speeds, above, jerks = [], [], [], [], []
    for c in clips:
        lengths = limb_lengths(c.joints)
        ratios.append(np.mean(lengths[[1, 4]] / lengths[[0, 3]]))
        local = to_torso_frame(c.joints)
        width = np.median(np.linalg.norm(local[:, INDEX["ShoulderRight"]] - local[:, INDEX["ShoulderLeft"]], axis=-1))
        widths.append(np.mean(lengths[[0, 3]]) / width)
        wrists = local[:, [INDEX["WristLeft"], INDEX["WristRight"]]]
        speeds.append((np.linalg.norm(np.diff(wrists, axis=0), axis=-1) * c.fps).ravel())
        above.append((local[:, [INDEX["HandLeft"], INDEX["HandRight"]], 1] > 0).any(axis=1))
        jerks.append(jerk_index(c.features()))
    pooled = np.concatenate(speeds)
    frames = sum(c.frames for c in clips)
    return MotionStats(
        name=name,
        clips=len(clips),
        minutes=round(frames / clips[0].fps / 60, 2),
        forearm_over_upper_arm=round(float(np.median(ratios)), 3),
        upper_arm_over_shoulder_width=round(float(np.median(widths)), 3),
        wrist_speed_m_s={f"p{q}": round(float(np.percentile(pooled, q)), 3) for q in (10, 50, 90, 99)},
        hand_above_shoulder_frac=round(float(np.mean(np.concatenate(above))), 3),
        jerk_index=round(float(np.mean(jerks)), 4),
        wrist_speeds=pooled,
    )


def speed_histogram(stats: list[MotionStats], path: Path) -> Path:
    """Overlaid wrist-speed densities."""
    fig, ax = plt.subplots(figsize=(5, 3))
    bins = list(np.linspace(0, 3.0, 61))
    for s in stats:
        ax.hist(np.clip(s.wrist_speeds, 0, 3.0), bins=bins, density=True, histtype="step", lw=1.5, label=s.name)
    ax.set_xlabel("wrist speed [m/s]")
    ax.set_ylabel("density")
    ax.set_yscale("log")
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def markdown_table(stats: list[MotionStats]) -> str:
    """The comparison as a Markdown table."""
    head = ("| set | clips | minutes | forearm / upper arm | upper arm / shoulder width "
            "| wrist speed p10 / p50 / p90 / p99 [m/s] | hand above shoulder | jerk index |\n"
            "|---|---|---|---|---|---|---|---|\n")
    rows = []
    for s in stats:
        w = s.wrist_speed_m_s
        rows.append(f"| {s.name} | {s.clips} | {s.minutes} | {s.forearm_over_upper_arm} | "
                    f"{s.upper_arm_over_shoulder_width} | {w['p10']} / {w['p50']} / {w['p90']} / {w['p99']} | "
                    f"{100 * s.hand_above_shoulder_frac:.0f}% | {s.jerk_index} |")
    return head + "\n".join(rows) + "\n"
