"""Timing helpers shared by the benchmark scripts: every figure is a minimum over repeats,
which is robust to the other processes of a shared machine."""

from __future__ import annotations

import math
import time
import timeit
from collections.abc import Callable
from typing import TypeVar

R = TypeVar("R")


def mean_call(fn: Callable[[], object], number: int, repeats: int) -> float:
    """Minimum over ``repeats`` of the mean time of one call of ``fn`` over ``number`` [s]."""
    return min(timeit.repeat(fn, number=number, repeat=repeats)) / number


def best_run(fn: Callable[[], R], repeats: int) -> tuple[float, R]:
    """(shortest wall time of ``repeats`` calls of ``fn`` [s], the result of that call)."""
    best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = fn()
        wall = time.perf_counter() - t0
        if wall < best:
            best, out = wall, res
    return best, out  # type: ignore[return-value]
