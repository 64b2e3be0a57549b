"""Train, validation and test: one rule, by take name, that training, tuning and the experiments share.

Test takes hold *styles* the models never saw (every take of a held-out Bandai style, and every recording that is not
a Bandai take: the Kinect captures, a video) as well as takes; validation is a stable hash of the name over the rest.
Nothing is tuned on a test take, and nothing is trained on a validation or test take.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Iterable
from typing import Literal, TypeVar

Split = Literal["train", "validation", "test"]
SPLITS: tuple[Split, ...] = ("train", "validation", "test")

# Held out whole: no take of these Bandai styles is trained on or tuned on.
TEST_STYLES: tuple[str, ...] = ("old", "exhausted")
VALIDATION_EVERY = 5  # every k-th remaining take (by a hash of its name) is validation

_BANDAI = re.compile(r"^dataset-(\d+)_([^_]+)_([^_]+)_(\d+)$")


def bandai_parts(name: str) -> tuple[str, str, str] | None:
    """(dataset, gesture, style) of a Bandai take name (`dataset-2_wave-right-hand_normal_001`), else None."""
    m = _BANDAI.match(name)
    return None if m is None else (m.group(1), m.group(2), m.group(3))


def is_hashed_validation(name: str, every: int = VALIDATION_EVERY) -> bool:
    """A stable, name-based choice of one take in `every`: never by window."""
    return int(hashlib.sha1(name.encode()).hexdigest(), 16) % every == 0


def split_of(name: str, every: int = VALIDATION_EVERY) -> Split:
    """Which split a recorded take belongs to.

    Bandai takes of a `TEST_STYLES` style are test; the other Bandai takes are validation by hash, else train.
    Any other recording (a Kinect capture, a video, a file a user brings) is test: it was never trained on.
    """
    parts = bandai_parts(name)
    if parts is None:
        return "test"
    if parts[2] in TEST_STYLES:
        return "test"
    return "validation" if is_hashed_validation(name, every) else "train"


T = TypeVar("T")


def select(items: Iterable[T], split: Split, every: int = VALIDATION_EVERY) -> list[T]:
    """The items (anything with a `.name`, or names) that belong to `split`."""
    out = []
    for it in items:
        name = it if isinstance(it, str) else it.name  # type: ignore[attr-defined]
        if split_of(name, every) == split:
            out.append(it)
    return out
