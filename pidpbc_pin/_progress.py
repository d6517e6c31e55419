"""Progress bars of the long calls (tqdm) and the timing records of the library's loggers.

:func:`tune_gains <pidpbc_pin.tune_gains>`, :func:`region_of_attraction
<pidpbc_pin.region_of_attraction>`, :func:`basin_map <pidpbc_pin.basin_map>`,
:func:`compare <pidpbc_pin.compare>` and :func:`simulate_many <pidpbc_pin.simulate_many>`
take ``progress=``: ``True`` draws a tqdm bar on stderr while the call runs (``tqdm.auto``:
a widget in Jupyter), ``False`` (the default) draws none. The ``pidpbc`` command turns it
on when stderr is a terminal.

The bar of a call is the *current* bar while the call runs (a :class:`contextvars.ContextVar`,
so threads do not share it): the work inside ticks it with :func:`advance` without being
handed it. A call made inside another without ``progress=True`` (the region that
``tune_gains`` computes for its result) makes "no bar" current, so its steps are not counted
on the outer bar in the wrong unit.

Every call that opens a bar also logs its start (DEBUG) and its end with the wall time (INFO)
on the logger of its module (``logging.getLogger("pidpbc_pin.analysis.tuning")``...): the
library logs, it never prints.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import time
from collections.abc import Callable, Iterator
from contextvars import ContextVar
from typing import ParamSpec, Protocol, TypeVar

from . import validation

__all__ = ["Bar", "advance", "bar", "make_bar", "note", "reports_progress"]

P = ParamSpec("P")
R = TypeVar("R")


class Bar(Protocol):
    """What the library uses of a ``tqdm`` bar."""

    def update(self, n: float = 1) -> object: ...

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> object: ...

    def close(self) -> None: ...


_CURRENT: ContextVar[Bar | None] = ContextVar("pidpbc_pin_progress", default=None)


def make_bar(desc: str, total: int | None, unit: str) -> Bar:
    """A tqdm bar on stderr (``tqdm.auto``: a notebook widget where one can be drawn)."""
    from tqdm.auto import tqdm  # a dependency, loaded when a bar is first asked for

    return tqdm(total=total, desc=desc, unit=unit, leave=True, dynamic_ncols=True)


@contextlib.contextmanager
def bar(show: object, desc: str, total: int | None = None, unit: str = "it") -> Iterator[None]:
    """Make a bar current for the block when ``show`` is true (``False``: none, and the
    calls inside tick nothing), close it on the way out, error or not.

    Raises:
        ConfigurationError: ``show`` is not True or False.
    """
    current = make_bar(desc, total, unit) if validation.flag("progress", show) else None
    token = _CURRENT.set(current)
    try:
        yield
    finally:
        _CURRENT.reset(token)
        if current is not None:
            current.close()


def advance(n: int = 1) -> None:
    """Count ``n`` steps on the current bar, if any."""
    if (current := _CURRENT.get()) is not None:
        current.update(n)


def note(text: str) -> None:
    """Show ``text`` (the stage a call is in) after the current bar's counts, if any."""
    if (current := _CURRENT.get()) is not None:
        current.set_postfix_str(text, refresh=False)


def reports_progress(
    desc: str, unit: str, total: int | None = None
) -> Callable[[Callable[P, R]], Callable[P, R]]:
    """Decorate a function with a keyword-only ``progress: bool = False``: the call runs
    with a bar (``desc``, counting ``unit``) when ``progress=True``, and its start and end
    are logged on its module's logger."""

    def decorate(fn: Callable[P, R]) -> Callable[P, R]:
        log = logging.getLogger(fn.__module__)

        @functools.wraps(fn)
        def call(*args: P.args, **kwargs: P.kwargs) -> R:
            t0 = time.perf_counter()
            log.debug("%s: started", desc)
            with bar(kwargs.get("progress", False), desc, total, unit):
                out = fn(*args, **kwargs)
            log.info("%s: done in %.2f s", desc, time.perf_counter() - t0)
            return out

        return call

    return decorate
