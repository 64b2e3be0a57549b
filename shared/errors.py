"""The project's exception hierarchy: one base class, one subclass per kind of failure."""

from __future__ import annotations

from pathlib import Path


class PlbmError(Exception):
    """Base class of every error the project raises on purpose."""


class DataError(PlbmError):
    """A data file could not be read: it names the file and, where known, the line."""

    def __init__(self, message: str, path: str | Path | None = None, line: int | None = None) -> None:
        self.path = None if path is None else str(path)
        self.line = line
        where = ""
        if self.path is not None:
            where = f"{self.path}:{line}: " if line is not None else f"{self.path}: "
        super().__init__(f"{where}{message}")


class SkeletonError(PlbmError):
    """A skeleton lacks joints the features need, or has inconsistent shapes."""


class ConfigError(PlbmError):
    """A configuration value is out of range or inconsistent with another."""


def require_positive(flag: str, value: float | None, none_means: str | None = None) -> None:
    """A flag's value must be a positive finite number (or None, when `none_means` says what None does)."""
    if value is None and none_means is not None:
        return
    if value is None or not (value > 0 and value < float("inf")):
        alternative = f" (or None to {none_means})" if none_means is not None else ""
        raise ConfigError(f"{flag} must be positive{alternative}, got {value if value is None else format(value, 'g')}")
