"""The associator (§3.4, eq. 17-24): a multi-channel ARAM that learns co-occurring styles online and recalls a
missing channel (the operator's gesture) from the others (the operator's and the audience's faces)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shared.errors import ConfigError
from shared.models.checkpoint import CheckpointError, load_npz, save_npz

KIND = "plbm-associator"
VERSION = 1
CHANNELS: tuple[str, ...] = ("face_operator", "face_audience", "gesture")


@dataclass(frozen=True)
class AssociatorConfig:
    """Vigilance per channel (rho, in the closeness index of eq. 18) and the pruning threshold tau."""

    channels: tuple[str, ...] = CHANNELS
    sizes: tuple[int, ...] = (16, 16, 30)  # elements per channel
    vigilance: tuple[float, ...] = (0.75, 0.75, 0.65)
    prune_hits: int = 15  # tau of eq. (22): nodes seen fewer times (half a second of frames) do not recall
    max_nodes: int = 50_000  # past this, learning only recodes (memory stays bounded)

    def __post_init__(self) -> None:
        if not (len(self.channels) == len(self.sizes) == len(self.vigilance)):
            raise ConfigError("associator channels, sizes and vigilance must have one entry per channel")
        if any(not 0.0 < r < 1.0 for r in self.vigilance):
            raise ConfigError(f"vigilance must lie in (0, 1), got {self.vigilance}")


@dataclass(frozen=True)
class Recall:
    """The result of a recall: the recalled vector, the winning node, its activation, and how many nodes competed."""

    vector: np.ndarray
    node: int
    activation: float
    candidates: int


class Associator:
    """Nodes with one weight vector per channel and a hit count phi each; grown by fast learning (eq. 20)."""

    def __init__(self, cfg: AssociatorConfig = AssociatorConfig()) -> None:
        self.cfg = cfg
        self._offsets = np.concatenate([[0], np.cumsum(cfg.sizes)])
        self._w = np.zeros((64, int(self._offsets[-1])), dtype=np.float32)  # capacity grows by doubling
        self._hits = np.zeros(64, dtype=np.int64)
        self.n = 0
        self.created = 0  # nodes ever created (the "initial" size before pruning)

    # ------------------------------------------------------------------------------------------------------------
    def _index(self, channel: str) -> int:
        try:
            return self.cfg.channels.index(channel)
        except ValueError as exc:
            raise ConfigError(f"unknown channel {channel!r}; channels: {self.cfg.channels}") from exc

    def _block(self, k: int) -> slice:
        return slice(int(self._offsets[k]), int(self._offsets[k + 1]))

    def closeness_all(self, x: np.ndarray) -> np.ndarray:
        """Eq. (18) for every channel at once: (K, N), one pass over the weights."""
        d = self._w[: self.n] - x.astype(np.float32)  # (N, sum M_k)
        sums = np.stack([np.einsum("ij,ij->i", d[:, self._block(k)], d[:, self._block(k)])
                         for k in range(len(self.cfg.sizes))])  # (K, N)
        return np.exp(-np.sqrt(sums / np.asarray(self.cfg.sizes, dtype=np.float32)[:, None]))

    @property
    def hits(self) -> np.ndarray:
        """phi of every node (N,)."""
        return self._hits[: self.n]

    def weights(self, channel: str) -> np.ndarray:
        """Every node's weights for one channel (N, M_k)."""
        return self._w[: self.n, self._block(self._index(channel))].astype(np.float64)

    def pruned_count(self) -> int:
        """Nodes that survive pruning by hit count (eq. 22)."""
        return int(np.count_nonzero(self.hits >= self.cfg.prune_hits))

    # ------------------------------------------------------------------------------------------------------------
    def learn(self, inputs: list[np.ndarray] | tuple[np.ndarray, ...]) -> tuple[int, bool]:
        """One step of eq. (17)-(21) with every channel present. Returns (node, created)."""
        x = self._assemble(inputs)
        if self.n:
            y = self.closeness_all(x)  # (K, N)
            resonant = np.all(y >= np.asarray(self.cfg.vigilance)[:, None], axis=0)
            if resonant.any() or self.n >= self.cfg.max_nodes:
                score = np.prod(y, axis=0)  # eq. (19)
                if resonant.any():
                    score = np.where(resonant, score, -1.0)
                j = int(np.argmax(score))
                eta = 1.0 / (self._hits[j] + 1.0)  # eq. (21)
                self._w[j] = (1.0 - eta) * self._w[j] + eta * x
                self._hits[j] += 1
                return j, False
        if self.n == len(self._w):
            self._w = np.concatenate([self._w, np.zeros_like(self._w)])
            self._hits = np.concatenate([self._hits, np.zeros_like(self._hits)])
        self._w[self.n] = x  # eq. (20): fast learning
        self._hits[self.n] = 1
        self.n += 1
        self.created += 1
        return self.n - 1, True

    def recall(self, observed: dict[str, np.ndarray], missing: str = "gesture", prune: bool = True,
               sharpness: float | None = None, min_hits: int | None = None) -> Recall | None:
        """Eq. (22)-(24): the missing channel of the best node for the observed channels; None with no nodes.

        With `prune`, nodes seen fewer than `min_hits` times (None: tau, `prune_hits`) do not compete (unless no node
        has been seen that often).
        `sharpness` None is the paper's recall, the best node's channel alone; a number beta blends the competing
        nodes' channels, each weighted by (its activation / the best one's) ** beta, so nodes that match the faces
        nearly as well as the best have their say (beta -> inf: the best node alone). `node` and `activation` are
        the best node's either way. Learning state is not changed.
        """
        if self.n == 0:
            return None
        score = np.ones(self.n, dtype=np.float32)
        for channel, value in observed.items():
            k = self._index(channel)
            x = self._check(value, k).astype(np.float32)
            d = self._w[: self.n, self._block(k)] - x  # a view of the weights, no copy of them
            score *= np.exp(-np.sqrt(np.einsum("ij,ij->i", d, d) / self.cfg.sizes[k]))  # eq. (18), (23)
        candidates = self.n
        if prune:
            keep = self.hits >= (self.cfg.prune_hits if min_hits is None else min_hits)
            if keep.any():  # unless no node has been seen that often
                score = np.where(keep, score, -1.0)
                candidates = int(keep.sum())
        j = int(np.argmax(score))
        m = self._index(missing)
        if sharpness is None or score[j] <= 0.0:
            return Recall(self._w[j, self._block(m)].astype(np.float64), j, float(score[j]), candidates)
        if not (np.isfinite(sharpness) and sharpness > 0):
            raise ConfigError(f"the recall's sharpness must be a positive number, got {sharpness}")
        weight = (np.maximum(score, 0.0).astype(np.float64) / float(score[j])) ** sharpness  # the best node: 1
        vector = weight @ self._w[: self.n, self._block(m)].astype(np.float64) / weight.sum()
        return Recall(vector, j, float(score[j]), candidates)

    def prune(self) -> int:
        """Drop the nodes seen fewer than tau times for good; returns how many remain."""
        keep = self.hits >= self.cfg.prune_hits
        kept = int(keep.sum())
        self._w[:kept] = self._w[: self.n][keep]
        self._hits[:kept] = self._hits[: self.n][keep]
        self.n = kept
        return kept

    def _check(self, value: np.ndarray, k: int) -> np.ndarray:
        v = np.asarray(value, dtype=np.float64).ravel()
        if v.shape != (self.cfg.sizes[k],):
            raise ConfigError(f"channel {self.cfg.channels[k]!r} takes {self.cfg.sizes[k]} values, got {v.shape}")
        if not np.isfinite(v).all():
            raise ConfigError(f"channel {self.cfg.channels[k]!r} holds NaN or Inf")
        return v

    def _assemble(self, inputs: list[np.ndarray] | tuple[np.ndarray, ...]) -> np.ndarray:
        if len(inputs) != len(self.cfg.sizes):
            raise ConfigError(f"learn takes {len(self.cfg.sizes)} channels, got {len(inputs)}")
        return np.concatenate([self._check(v, k) for k, v in enumerate(inputs)])  # eq. (17)

    # ------------------------------------------------------------------------------------------------------------
    def stats(self) -> dict[str, Any]:
        """Nodes created, alive, surviving pruning, and the reduction the paper reports (55.6%)."""
        after = self.pruned_count()
        return {"nodes_created": self.created, "nodes": self.n, "nodes_after_pruning": after,
                "pruned_fraction": round(1.0 - after / self.n, 4) if self.n else 0.0}

    def save(self, path: str | Path) -> Path:
        """Write atomically: a kill mid-write leaves the previous file intact."""
        header = {"kind": KIND, "version": VERSION, "config": asdict(self.cfg), "n": self.n, "created": self.created}
        return save_npz(path, header, {"weights": self._w[: self.n], "hits": self._hits[: self.n]})

    @classmethod
    def load(cls, path: str | Path) -> Associator:
        """Read a file written by `save`."""
        header, arrays = load_npz(path, KIND)
        if header.get("version") != VERSION:
            raise CheckpointError(f"{path}: associator version {header.get('version')}, expected {VERSION}")
        cfg = AssociatorConfig(**{k: tuple(v) if isinstance(v, list) else v  # type: ignore[arg-type]
                                  for k, v in header["config"].items()})
        a = cls(cfg)
        n = int(header["n"])
        w, hits = arrays["weights"], arrays["hits"]
        if w.shape != (n, int(a._offsets[-1])) or hits.shape != (n,):
            raise CheckpointError(f"{path}: weights {w.shape} and hits {hits.shape} do not match {n} nodes")
        a._w = np.concatenate([w.astype(np.float32), np.zeros((max(64, n), w.shape[1]), dtype=np.float32)])
        a._hits = np.concatenate([hits, np.zeros(max(64, n), dtype=np.int64)])
        a.n, a.created = n, int(header.get("created", n))
        return a
