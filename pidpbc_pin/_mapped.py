"""Pinocchio functions over many states at once: one function mapped over the rows.

A Python binding call costs a few tenths of a microsecond around the arithmetic of a small
robot; what this module trims is the bytecode between the calls. :func:`calls` runs
``fn(model, data, *row)`` over all rows in one C loop (``map``), and :func:`stack` joins the
per-row results (new float64 arrays from the binding) into one array by their bytes. The
signal reads (:mod:`pidpbc_pin._diagnostics`) and the fused field at many states
(:func:`pidpbc_pin._kernels.pinocchio_field`, the dense output's extra stages) use them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from itertools import repeat
from typing import Any

import numpy as np
import pinocchio as pin

__all__ = ["CRBA_LAST", "calls", "crba_calls", "stack"]


def stack(arrays: list[np.ndarray], shape: tuple[int, ...]) -> np.ndarray:
    """Pinocchio's per-row results (float64, C-contiguous) as one array of ``shape``.

    Their bytes joined into one buffer (one C loop over the buffers: about a quarter of the
    cost of ``np.concatenate`` for a thousand 2 x 2 matrices); ``np.concatenate`` for any
    other layout.
    """
    if not arrays:
        return np.zeros(shape)
    size = 8 * math.prod(shape)
    try:
        buffer = bytearray().join(arrays)  # type: ignore[arg-type]  # ndarrays are buffers
    except (BufferError, TypeError, ValueError):  # not C-contiguous
        buffer = None
    if buffer is None or len(buffer) != size or arrays[0].dtype != np.float64:
        return np.concatenate(arrays).reshape(shape)
    return np.frombuffer(buffer, dtype=np.float64).reshape(shape)


def calls(
    fn: Callable[..., Any], model: Any, data: Any, *columns: Any, last: tuple[Any, ...] = ()
) -> list[Any]:
    """``fn(model, data, *row, *last)`` at every row of ``columns`` (one argument each), in
    one C loop (``map``): no bytecode and no ``append`` a call."""
    N = len(columns[0])
    tail = [repeat(x, N) for x in last]
    return list(map(fn, repeat(model, N), repeat(data, N), *columns, *tail))


#: ``pin.crba``'s optional last argument, its default given explicitly: the binding then
#: skips its overload for the default (about 0.05 us a call of the 0.35 us at 2 DOF), the
#: same function and values.
CRBA_LAST: tuple[Any, ...] = (
    (pin.Convention.LOCAL,) if hasattr(pin, "Convention") else ()  # Pinocchio >= 3
)


def crba_calls(model: Any, data: Any, rows: Any) -> list[Any]:
    """``pin.crba(model, data, q)`` at every q of ``rows`` (:func:`calls`)."""
    return calls(pin.crba, model, data, rows, last=CRBA_LAST)
