"""Seeded loss models for frames at the application level (DESIGN §1): what netem and the in-process shim apply.

Every decision is a function of (seed, run, seq), so two runs with the same seed drop the same frames, whichever
process applies the model.
"""

from __future__ import annotations

import hashlib
import struct
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

from shared.errors import ConfigError


def uniform(seed: int, run: int, seq: int, salt: int = 0) -> float:
    """A uniform number in [0, 1) determined by its arguments alone."""
    digest = hashlib.blake2b(struct.pack("<QQQQ", seed & (2**64 - 1), run & (2**64 - 1), seq & (2**64 - 1), salt),
                             digest_size=8).digest()
    return int.from_bytes(digest, "little") / 2**64


@dataclass(frozen=True)
class Delivery:
    """What happens to one frame: dropped, or delivered after a delay, possibly twice."""

    drop: bool
    delay_ms: float = 0.0
    duplicate: bool = False


class LossModel(ABC):
    """Decides the fate of frame `seq` of client run `run`."""

    @abstractmethod
    def dropped(self, run: int, seq: int) -> bool:
        """Whether the frame is lost."""

    def decide(self, run: int, seq: int) -> Delivery:
        """The full decision (drop only, for the plain models)."""
        return Delivery(self.dropped(run, seq))


@dataclass
class NoLoss(LossModel):
    """Everything arrives."""

    def dropped(self, run: int, seq: int) -> bool:
        """Never."""
        return False


@dataclass
class Bernoulli(LossModel):
    """Each frame is lost with probability `loss_rate`, independently."""

    loss_rate: float
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss_rate <= 1.0:
            raise ConfigError(f"--loss-rate must lie in [0, 1], got {self.loss_rate}")

    def dropped(self, run: int, seq: int) -> bool:
        """u < p."""
        return uniform(self.seed, run, seq) < self.loss_rate


@dataclass
class GilbertElliott(LossModel):
    """Bursty loss: a good state (no loss) and a bad state (all lost) with a mean burst of `burst_len` frames.

    The stationary loss rate is `loss_rate`. The chain is walked in seq order per run from seeded draws, so the
    state of frame n is the same however the frames arrive.
    """

    loss_rate: float
    burst_len: float
    seed: int = 0
    _chains: dict[int, list[bool]] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss_rate < 1.0:
            raise ConfigError(f"--loss-rate must lie in [0, 1) for bursts, got {self.loss_rate}")
        if self.burst_len < 1.0:
            raise ConfigError(f"--burst-len must be at least 1 frame, got {self.burst_len}")

    @property
    def p_bad_to_good(self) -> float:
        """Leaving the bad state: 1 / mean burst length."""
        return 1.0 / self.burst_len

    @property
    def p_good_to_bad(self) -> float:
        """Entering it, so the bad state's share is `loss_rate`."""
        p = self.loss_rate
        return self.p_bad_to_good * p / (1.0 - p)

    def dropped(self, run: int, seq: int) -> bool:
        """The chain's state at seq."""
        chain = self._chains.setdefault(run, [uniform(self.seed, run, 0, 1) < self.loss_rate])
        if seq >= len(chain) + 1_000_000:  # a hostile seq jump: decide independently rather than walk a million
            return uniform(self.seed, run, seq, 1) < self.loss_rate
        while len(chain) <= seq:
            bad = chain[-1]
            u = uniform(self.seed, run, len(chain), 2)
            chain.append(u >= self.p_bad_to_good if bad else u < self.p_good_to_bad)
        if len(self._chains) > 64:  # keep memory bounded across many runs
            self._chains.pop(next(iter(self._chains)))
        return chain[seq]


@dataclass
class Impairments(LossModel):
    """A loss model plus fixed delay, jitter, duplication and reordering (netem's full set)."""

    loss: LossModel
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    duplicate_rate: float = 0.0
    reorder_rate: float = 0.0  # a reordered frame is held back by an extra 2 x (delay + jitter) + 5 ms
    seed: int = 0

    def dropped(self, run: int, seq: int) -> bool:
        """As the loss model says."""
        return self.loss.dropped(run, seq)

    def decide(self, run: int, seq: int) -> Delivery:
        """Drop, delay, duplicate, reorder."""
        if self.loss.dropped(run, seq):
            return Delivery(True)
        delay = self.delay_ms + self.jitter_ms * (2.0 * uniform(self.seed, run, seq, 3) - 1.0)
        if uniform(self.seed, run, seq, 4) < self.reorder_rate:
            delay += 2.0 * (self.delay_ms + self.jitter_ms) + 5.0
        return Delivery(False, max(delay, 0.0), uniform(self.seed, run, seq, 5) < self.duplicate_rate)


def make_loss(loss_rate: float = 0.0, burst_len: float | None = None, seed: int = 0, delay_ms: float = 0.0,
              jitter_ms: float = 0.0, duplicate_rate: float = 0.0, reorder_rate: float = 0.0) -> LossModel:
    """The model the flags describe: Bernoulli, or Gilbert-Elliott with `burst_len`, plus impairments."""
    base: LossModel
    if not 0.0 <= loss_rate <= 1.0:  # NaN too
        raise ConfigError(f"--loss-rate must lie in [0, 1], got {loss_rate}")
    if burst_len is not None and loss_rate > 0:
        base = GilbertElliott(loss_rate, burst_len, seed)
    elif loss_rate > 0:
        base = Bernoulli(loss_rate, seed)
    else:
        base = NoLoss()
    if delay_ms or jitter_ms or duplicate_rate or reorder_rate:
        for name, v in (("duplicate", duplicate_rate), ("reorder", reorder_rate)):
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"--{name}-rate must lie in [0, 1], got {v}")
        if delay_ms < 0 or jitter_ms < 0:
            raise ConfigError("--delay-ms and --jitter-ms must not be negative")
        return Impairments(base, delay_ms, jitter_ms, duplicate_rate, reorder_rate, seed)
    return base
