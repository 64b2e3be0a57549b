"""Stick-figure drawings of skeleton clips (matplotlib, Agg): the way we look at motion."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from shared.features import to_torso_frame
from shared.skeleton import INDEX

BONES: tuple[tuple[str, str], ...] = (
    ("HipCenter", "Spine"), ("Spine", "ShoulderCenter"), ("ShoulderCenter", "Head"),
    ("ShoulderLeft", "ShoulderRight"), ("ShoulderLeft", "ElbowLeft"), ("ElbowLeft", "WristLeft"),
    ("WristLeft", "HandLeft"), ("ShoulderRight", "ElbowRight"), ("ElbowRight", "WristRight"),
    ("WristRight", "HandRight"), ("HipCenter", "HipLeft"), ("HipCenter", "HipRight"),
)  # fmt: skip


def draw(ax: plt.Axes, local: np.ndarray, view: str = "front", frames: int = 6, title: str = "") -> None:
    """Draw torso-frame joints (T, 20, 3): a few ghosted poses and both wrist paths.

    view: "front" (x right, y up, seen from the front) or "side" (z forward to the right, y up).
    """
    axes = (0, 1) if view == "front" else (2, 1)
    sign = -1.0 if view == "front" else 1.0  # seen from the front the person's right is on our left
    picks = np.linspace(0, len(local) - 1, frames).astype(int)
    for k, i in enumerate(picks):
        alpha = 0.25 + 0.75 * (k + 1) / frames
        for a, b in BONES:
            p, q = local[i, INDEX[a]], local[i, INDEX[b]]
            color = "tab:red" if "Right" in a + b else "tab:blue" if "Left" in a + b else "0.3"
            ax.plot([sign * p[axes[0]], sign * q[axes[0]]], [p[axes[1]], q[axes[1]]], color=color, alpha=alpha, lw=1.5)
    for name, color in (("WristRight", "tab:red"), ("WristLeft", "tab:blue")):
        path = local[:, INDEX[name]]
        ax.plot(sign * path[:, axes[0]], path[:, axes[1]], color=color, lw=0.6, alpha=0.6, ls=":")
    ax.set_aspect("equal")
    ax.set_xlim(-0.8, 0.8)
    ax.set_ylim(-0.9, 0.7)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=9)


def style_sheet(clips: dict[str, np.ndarray], path: Path, title: str = "") -> Path:
    """A grid of front and side views, one column per named clip of world joints (T, 20, 3)."""
    names = list(clips)
    fig, grid = plt.subplots(2, len(names), figsize=(1.6 * len(names), 3.6), squeeze=False)
    for c, name in enumerate(names):
        local = to_torso_frame(clips[name])
        draw(grid[0, c], local, "front", title=name)
        draw(grid[1, c], local, "side")
    grid[0, 0].set_ylabel("front")
    grid[1, 0].set_ylabel("side")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
