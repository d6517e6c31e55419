"""Argument checks shared by the viewers: real numbers and small vectors, refused by name.

Each raises :class:`~pidpbc_pin.errors.ConfigurationError` naming the argument, the value
given and what is accepted, instead of the ``TypeError``/``OverflowError``/``ValueError``
that NumPy or the standard library would raise deep inside.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import ConfigurationError

__all__ = ["number", "vector"]


def number(
    name: str, value: Any, *, low: float = -math.inf, high: float = math.inf,
    open_low: bool = False,
) -> float:
    """A finite real number in [low, high] (or (low, high] with ``open_low``); not a bool."""
    interval = f"{'(' if open_low else '['}{low:g}, {high:g}]"
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise ConfigurationError(
            f"{name} must be a real number in {interval}, got {type(value).__name__} {value!r:.60}"
        )
    try:
        x = float(value)
    except OverflowError as exc:
        raise ConfigurationError(f"{name} = {value!r:.40} overflows a float64") from exc
    if not math.isfinite(x) or x < low or x > high or (open_low and x == low):
        raise ConfigurationError(f"{name} must be a finite number in {interval}, got {value!r}")
    return x


def vector(name: str, value: Any, size: int | None = None, *, ndim: int = 1) -> np.ndarray:
    """A finite float64 array with ``ndim`` dimensions (last one ``size`` if given)."""
    what = f"{size} finite numbers" if ndim == 1 and size else f"a {ndim}-d array of numbers"
    if isinstance(value, (str, bytes, bool, np.bool_)) or value is None:
        raise ConfigurationError(f"{name} must be {what}, got {type(value).__name__} {value!r:.60}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ConfigurationError(f"{name} must be {what}, got {value!r:.60}") from exc
    if arr.ndim != ndim or (size is not None and arr.shape[-1] != size):
        raise ConfigurationError(f"{name} has shape {arr.shape}; expected {what}")
    if not np.all(np.isfinite(arr)):
        raise ConfigurationError(f"{name} has non-finite entries (NaN or inf)")
    return arr
