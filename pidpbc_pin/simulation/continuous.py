"""The continuous controller: the closed loop integrated by the package's DOP853.

Between set-point changes the closed-loop state :math:`x = (q, \\dot q, \\xi[, w])` is
integrated by :class:`~pidpbc_pin.simulation.dop853.Dop853` (default; or a scipy
``OdeSolver`` named by ``method``) stepping on its own, with the stop events located by
Brent's method on the solver's dense output of the step where they change sign, as
``solve_ivp`` does; output samples are read from the dense output of the step covering
them. The dense output (three more evaluations of the vector field a step for DOP853) is
built only for the steps that need it; :class:`~pidpbc_pin.simulation.dop853.Dop853`
keeps the steps with samples and writes their rows in one pass (at the end of a segment,
or every 128 steps), with the extra evaluations of all those steps made together where the
field allows it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, cast

import numpy as np

from .._lazy import LazyModule, lazy_type
from .closed_loop import ClosedLoop, Monitor, Stop, budget_spent
from .options import Options

#: the package's DOP853, imported (with Numba) when a run first needs it
_dop853 = LazyModule("pidpbc_pin.simulation.dop853")

# scipy.integrate is imported when a run starts, not with the engine
if TYPE_CHECKING:
    from scipy.integrate import DenseOutput, OdeSolver
else:
    DenseOutput = lazy_type("scipy.integrate", "DenseOutput")
    OdeSolver = lazy_type("scipy.integrate", "OdeSolver")


__all__ = ["PACE_FACTOR", "PACE_STEPS", "integrate", "pace_stop", "run_continuous", "solver_class"]

_EPS = np.finfo(float).eps

#: Steps between two checks of the pace (see :func:`pace_stop`).
PACE_STEPS = 1000
#: A run stops at a pace check when reaching t_final at the pace of the last
#: :data:`PACE_STEPS` steps needs more than this many times the steps left in the budget.
PACE_FACTOR = 100.0


def pace_stop(
    t_then: float, t_now: float, steps: int, t_final: float, left: float, max_steps: object
) -> str | None:
    """The message of a run that cannot meet its step budget, or None.

    ``steps`` accepted steps took the run from ``t_then`` to ``t_now`` [s]; at that mean
    step :math:`\\bar h = (t_{now} - t_{then}) / steps` the rest of the run needs
    :math:`(t_{final} - t_{now}) / \\bar h` steps. When that exceeds :data:`PACE_FACTOR`
    times the steps ``left`` of the budget, the budget would be exhausted long before
    ``t_final`` unless the step grew a hundredfold: the run stops now (status
    ``"integration_failed"``) instead of spending the whole budget (10**6 steps, minutes)
    to say the same. A stiff closed loop (huge gains: steps of 1e-100 s) or a runaway whose
    steps shrink as it grows is caught after :data:`PACE_STEPS` steps; a fast transient
    would have to keep its steps that small for :data:`PACE_STEPS` steps in a row.
    ``max_steps=None`` (no budget) disables the check.
    """
    mean = (t_now - t_then) / steps
    needed = math.inf if not mean > 0 else (t_final - t_now) / mean
    if needed <= PACE_FACTOR * left:
        return None
    return (
        f"the step budget max_steps = {max_steps} cannot be met: the last {steps} steps "
        f"advanced {t_now - t_then:.3g} s (mean step {mean:.3g} s), so reaching t_final = "
        f"{t_final:.6g} s needs about {needed:.3g} more steps, over {PACE_FACTOR:g} times the "
        f"{left:.0f} left (a stiff closed loop, e.g. huge gains, or a runaway; "
        "max_steps=None lifts the budget)"
    )


def solver_class(method: str) -> type[OdeSolver]:
    """The solver class of ``method``: the package's
    :class:`~pidpbc_pin.simulation.dop853.Dop853` for "DOP853" (scipy's public class where
    Numba cannot be imported), else scipy's public ``OdeSolver`` of that name (imported
    here: scipy.integrate is lazy)."""
    import scipy.integrate as si

    if method == "DOP853":
        try:
            return cast("type[OdeSolver]", _dop853.Dop853)
        except (ImportError, OSError):  # numba missing or broken: scipy's class serves
            return si.DOP853
    return cast("type[OdeSolver]", getattr(si, method))


def _samples_at_stop(
    sol: DenseOutput, t_out: np.ndarray, k: int, t_stop: float, out: np.ndarray
) -> int:
    """The samples of the stopping step up to ``t_stop`` from its interpolant ``sol``
    (one call for every sample, element-wise the same numbers as one call a sample)."""
    k_end = int(np.searchsorted(t_out, t_stop, side="right"))
    if k_end > k:
        out[k:k_end] = np.asarray(sol(t_out[k:k_end]), dtype=float).T
    return k_end


def _event_root(
    ev: Callable[[float, np.ndarray], float], sol: DenseOutput, t_old: float, t_new: float
) -> float:
    from scipy.optimize import brentq

    return float(brentq(lambda tt: ev(tt, sol(tt)), t_old, t_new, xtol=4 * _EPS, rtol=4 * _EPS))


def _step_stop(
    solver: OdeSolver, events: Sequence[Callable[[float, np.ndarray], float]], g_old: list[float]
) -> tuple[list[float], float | None, int, DenseOutput | None]:
    """The events at the end of the accepted step: (their values, the first root of a sign
    change (+ to -) in the step, by Brent's method on the step's interpolant as
    ``solve_ivp`` does, or ``None``, which event, the step's interpolant or None)."""
    t_old, t_new = solver.t_old, solver.t
    g_new = [ev(t_new, solver.y) for ev in events]
    sol, t_stop, which = None, None, -1
    for i, (ga, gb) in enumerate(zip(g_old, g_new, strict=True)):
        if ga > 0 and gb <= 0:
            sol = solver.dense_output() if sol is None else sol
            root = t_new if gb == 0 else _event_root(events[i], sol, t_old, t_new)
            if t_stop is None or root < t_stop:
                t_stop, which = root, i
    return g_new, t_stop, which, sol


def integrate(
    fun: Callable[[float, np.ndarray], np.ndarray],
    t0: float,
    x0: np.ndarray,
    t1: float,
    t_out: np.ndarray,
    out: np.ndarray,
    events: Sequence[Callable[[float, np.ndarray], float]],
    opts: Options,
    first_step: float | None,
    progress: Callable[[float], None] | None,
    monitor: Monitor,
) -> tuple[Stop | None, float, np.ndarray, float | None, int]:
    """Integrate x' = fun(t, x) from t0 to t1 with the OdeSolver of ``opts.method``
    (:func:`solver_class`) at its tolerances, sampling at t_out; each accepted step spends
    one of the run's ``monitor.steps_left``.

    ``t_out`` (increasing) lies strictly inside (t0, t1); the state at ``t_out[j]`` is
    written to ``out[j]`` (``out`` has ``len(t_out)`` rows of x0's size) from the dense
    output of the accepted step covering it, built only for the steps that hold a sample
    (or a stop). Event functions are positive inside the admissible region; a sign change
    (+ to -) between two accepted steps is located by Brent's method on the solver's dense
    output, as ``solve_ivp`` does, and stops the run.

    Returns (stop or None, t reached, x reached, last step size, samples written): the rows
    ``out[:samples written]`` are filled.
    """
    if t1 <= t0:
        return None, t0, x0, first_step, 0
    fs = None if first_step is None else min(first_step, t1 - t0)
    kw = {"rtol": opts.rtol, "atol": opts.atol}
    if opts.method != "LSODA":
        kw["max_step"] = opts.max_step
    if not np.all(np.isfinite(fun(t0, x0))):
        # non-finite at a point of the solution itself: nothing to retry
        x_bad = np.array(x0, dtype=float)
        return Stop(monitor.bad_status, t0, x_bad, monitor.bad_what), t0, x0, None, 0
    solver = solver_class(opts.method)(fun, t0, x0, t1, first_step=fs, **kw)
    # the samples of a step into their rows: Dop853 holds the steps with samples and writes
    # their rows in one pass, at its flush; another solver from the step's interpolant
    fill = getattr(solver, "sample_later", None) or (
        lambda ts, k, t_hi, rows: _samples_at_stop(solver.dense_output(), ts, k, t_hi, rows)
    )
    g_old = [ev(t0, x0) for ev in events]
    k_out, times = 0, [*t_out.tolist(), math.inf]  # times[k_out]: the next sample time
    t_pace, pace = t0, PACE_STEPS  # the time of the last pace check, steps until the next
    try:
        while True:
            pace -= 1
            if pace == 0 and math.isfinite(monitor.steps_left):
                left = monitor.steps_left
                detail = pace_stop(t_pace, solver.t, PACE_STEPS, opts.t_final, left, opts.max_steps)
                if detail is not None:
                    stop = Stop("integration_failed", solver.t, solver.y.copy(), detail)
                    return stop, solver.t, stop.x, None, k_out
                t_pace, pace = solver.t, PACE_STEPS
            if monitor.steps_left <= 0:
                stop = budget_spent(opts.max_steps, solver.t, solver.y)
                return stop, solver.t, stop.x, None, k_out
            monitor.steps_left -= 1
            msg = solver.step()
            t_old, t_new, y_new = solver.t_old, solver.t, solver.y
            if solver.status == "failed":
                m, y = monitor, np.array(y_new, dtype=float)
                if m.recent(y.size) and m.bad_x is not None:
                    stop = Stop(m.bad_status, m.bad_t, m.bad_x, m.bad_what, t_new, y)
                    return stop, t_new, y, None, k_out
                return Stop("integration_failed", t_new, y, str(msg)), t_new, y, None, k_out
            if not math.isfinite(y_new.dot(y_new)) and not np.all(np.isfinite(y_new)):
                y_bad = np.array(y_new, dtype=float)
                stop = Stop("nan", t_new, y_bad, "the integrated state", t_old)
                return stop, t_old, y_new, None, k_out
            g_old, t_stop, which, sol = _step_stop(solver, events, g_old)
            if t_stop is not None:  # then the step's interpolant is made
                dense = cast("DenseOutput", sol)
                k_out = _samples_at_stop(dense, t_out, k_out, t_stop, out)
                x_stop = np.asarray(dense(t_stop), dtype=float)
                status = monitor.stop_status if which == 0 else "diverged"
                return Stop(status, t_stop, x_stop, ""), t_stop, x_stop, None, k_out
            if times[k_out] <= t_new:
                # the dense output costs 3 more evaluations (DOP853): only for steps with samples
                k_out = fill(t_out, k_out, t_new, out)
            if progress is not None:
                progress(t_new)
            if solver.status == "finished":
                return None, t_new, y_new.copy(), getattr(solver, "h_abs", None), k_out
    finally:
        getattr(solver, "flush_samples", lambda: None)()


def run_continuous(
    loop: ClosedLoop, report: Callable[[float], None] | None
) -> tuple[Stop | None, np.ndarray]:
    """Integrate the continuous closed loop over every set-point segment; returns
    (stop or None, final state)."""
    o, x, grid = loop.opts, loop.initial_state(), loop.opts.grid
    events, rhs = loop.events(), loop.continuous_rhs()
    step: float | None = None
    for seg in range(len(o.controllers)):
        ta, tb = o.bounds[seg], o.bounds[seg + 1]
        if seg > 0:
            loop.switch(seg, x)  # the left limit at ta ended the previous segment
        inner = grid[(grid > ta) & (grid < tb)]
        loop.record(ta, x)
        rows = loop.records.reserve(inner.size)  # the samples go straight into the records
        stop, _, x, step, k = integrate(
            rhs, ta, x, tb, inner, rows, events, o, step, report, loop.monitor
        )
        loop.records.commit(inner[:k], loop.seg)
        if stop is not None:
            return stop, x
        loop.record(tb, x)
    return None, x
