"""The integrator's own overhead: scipy's DOP853 against the package's ``Dop853``, in one run.

``Dop853`` (:mod:`pidpbc_pin.simulation.dop853`) is the package's own DOP853 (Hairer's
tableau and step control, the stage arithmetic compiled); scipy's public
``scipy.integrate.DOP853`` is the reference. Every figure below is a CPU time, the minimum
over ``--repeats`` interleaved rounds, so both classes see the same machine load:

1. **the engine**, the Sec. 6.2 run of ``bench_engine`` (inclined cart-pendulum, paper gains,
   set-point jump at 5 s, 10 s, rtol 1e-9, atol 1e-11) with scipy's class and with the
   package's: ``n_out=2``, ``n_out=1001`` (samples not read) and ``n_out=1001`` with every
   recorded signal read (bench_engine's item 1 ratio, read / 2 samples), and bench_engine's
   item 2 ratio (``n_out=2`` over a bare ``solve_ivp(method="DOP853")`` on the same
   Pinocchio calls); how far the runs of the two classes are apart (states, ``nfev``);
2. **bare loops**: the same bare closed loop under ``solve_ivp(method="DOP853")`` and
   stepped by ``Dop853`` directly (the same two segments and jump of z1);
3. **the integrator alone**: a 6-state linear ODE whose vector field is one small matrix
   product, stepped with and without the dense output of every step; the solver's cost a
   step beyond its vector-field evaluations.

Usage::

    python benchmarks/bench_dop853.py [--repeats 7]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

import pidpbc_pin as pp
from pidpbc_pin.simulation import continuous

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_engine import (  # noqa: E402
    ATOL,
    DIAGNOSTICS,
    Q0,
    RTOL,
    SCENARIO,
    SETPOINTS,
    T_FINAL,
    bare_rhs,
    bare_run,
)


def _timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    """(CPU time of fn() [s], its result): single-threaded runs, and CPU time does not count
    the time other processes take the core, which on a shared machine dominates wall time."""
    t0 = time.process_time()
    out = fn()
    return time.process_time() - t0, out


def _bare_own(ctrl: pp.PIDPBC) -> tuple[np.ndarray, int]:
    """bench_engine's bare run (its field, segments and jump of z1) stepped by ``Dop853``:
    (final (q, qdot) in the paper's order, nfev)."""
    from pidpbc_pin.simulation.dop853 import Dop853

    robot = ctrl.robot
    n, idx = robot.n, robot.velocity_index
    ((t_switch, q_switch),) = SETPOINTS
    c2 = ctrl.with_setpoint(q_switch)
    count = [0]
    x = np.zeros(2 * n + robot.m)
    x[idx] = Q0
    x[2 * n :] = ctrl.initial_integrator(Q0)
    for c, (ta, tb) in ((ctrl, (0.0, t_switch)), (c2, (t_switch, T_FINAL))):
        if ta > 0:
            x[2 * n :] = ctrl.state_jump(c2, x[2 * n :])
        s = Dop853(bare_rhs(c, count), ta, x, tb, rtol=RTOL, atol=ATOL)
        while s.status == "running":
            s.step()
        x = s.y.copy()
    return np.concatenate([x[:n][idx], x[n : 2 * n][idx]]), count[0]


def _bare(ctrl: pp.PIDPBC, own: bool) -> Callable[[], tuple[np.ndarray, int]]:
    """bench_engine's bare loop (the four Pinocchio calls and the kernel) under
    ``solve_ivp(DOP853)`` or stepped by ``Dop853``."""
    return (lambda: _bare_own(ctrl)) if own else (lambda: bare_run(ctrl, "DOP853"))


def _linear_ode(cls: Any, dense: bool) -> tuple[int, int]:
    """(accepted steps, nfev) of 200 s of a 6-state oscillator, rtol 1e-9, atol 1e-11."""
    W = np.kron(np.diag([1.0, 2.0, 3.0]), np.array([[0.0, 1.0], [-1.0, 0.0]]))
    s = cls(lambda t, y: W @ y, 0.0, np.ones(6), 200.0, rtol=1e-9, atol=1e-11)
    steps, ts = 0, np.linspace(0.0, 1.0, 6)
    while s.status == "running":
        s.step()
        steps += 1
        if dense:
            s.dense_output()(s.t_old + ts * (s.t - s.t_old))
    return steps, s.nfev


def _engine_runs(ctrl: pp.PIDPBC) -> dict[str, Callable[[], Any]]:
    def run(n_out: int) -> pp.Trajectory:
        return pp.simulate(
            ctrl,
            Q0,
            t_final=T_FINAL,
            setpoints=SETPOINTS,
            solver=pp.Solver(n_out=n_out, rtol=RTOL, atol=ATOL),
        )

    def run_and_read() -> pp.Trajectory:
        tr = run(1001)
        for name in DIAGNOSTICS:
            getattr(tr, name)
        return tr

    return {"2": lambda: run(2), "lazy": lambda: run(1001), "read": run_and_read}


def _round(ctrl: pp.PIDPBC, best: dict[tuple[str, bool], float], out: dict[Any, Any]) -> None:
    """One interleaved round: every measure once with scipy's class, once with Dop853."""
    from scipy.integrate import DOP853

    from pidpbc_pin.simulation.dop853 import Dop853

    runs = _engine_runs(ctrl)
    original = continuous.solver_class
    for lean in (False, True):
        cls = Dop853 if lean else DOP853
        if not lean:  # scipy's public class in the engine
            continuous.solver_class = lambda method: DOP853  # type: ignore[assignment]
        try:
            for key, fn in runs.items():
                dt, out[key, lean] = _timed(fn)
                best[key, lean] = min(best.get((key, lean), math.inf), dt)
        finally:
            continuous.solver_class = original
        dt, out["bare", lean] = _timed(_bare(ctrl, lean))
        best["bare", lean] = min(best.get(("bare", lean), math.inf), dt)
        for dense in (False, True):
            dt, out["ode", dense, lean] = _timed(lambda: _linear_ode(cls, dense))  # noqa: B023
            key = "ode_dense" if dense else "ode"
            best[key, lean] = min(best.get((key, lean), math.inf), dt)


def _report(best: dict[tuple[str, bool], float], out: dict[Any, Any]) -> None:
    ms = {k: v * 1e3 for k, v in best.items()}
    apart = max(
        float(np.abs(out[key, False].q - out[key, True].q).max()) for key in ("lazy", "read")
    )
    print("1. the engine (Sec. 6.2, 10 s), scipy's DOP853 -> Dop853")
    for key, label in (("2", "n_out=2"), ("lazy", "n_out=1001, not read"), ("read", "read")):
        print(
            f"   {label:22s} {ms[key, False]:7.1f} ms -> {ms[key, True]:7.1f} ms "
            f"({ms[key, True] / ms[key, False]:.2f}x)"
        )
    print(
        f"   runs apart by {apart:.2g} in q (1001 samples); nfev {out['2', False].nfev} -> "
        f"{out['2', True].nfev} (n_out=2)"
    )
    for lean in (False, True):
        name = "Dop853" if lean else "scipy DOP853"
        print(
            f"   {name:12s}: read / 2 samples = {ms['read', lean] / ms['2', lean]:.2f} "
            f"(aim <= 1.3); engine / bare solve_ivp(DOP853) = "
            f"{ms['2', lean] / ms['bare', False]:.2f} (aim <= 1.3)"
        )
    nb = out["bare", True][1]
    print("2. bare closed loop: solve_ivp(DOP853) -> stepped by Dop853")
    print(
        f"   scipy DOP853 {ms['bare', False]:7.1f} ms   Dop853 {ms['bare', True]:7.1f} ms "
        f"(nfev {out['bare', False][1]} -> {nb}; {ms['bare', True] / ms['bare', False]:.2f}x)"
    )
    print("3. the integrator alone (6-state linear ODE, 200 s), cost a step")
    for key, dense in (("ode", False), ("ode_dense", True)):
        steps, nfev = out["ode", dense, True]
        per = {lean: best[key, lean] / steps * 1e6 for lean in (False, True)}
        print(
            f"   {'with' if dense else 'without'} dense output: scipy {per[False]:6.1f} us, "
            f"Dop853 {per[True]:6.1f} us a step ({steps} steps, {nfev / steps:.1f} evaluations "
            f"a step; {per[False] / per[True]:.2f}x)"
        )


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=7, help="interleaved rounds (min kept)")
    args = ap.parse_args(argv)
    ctrl = SCENARIO.controller()
    print(f"pidpbc_pin {pp.__version__}, pinocchio {pin.__version__}, numpy {np.__version__}")
    best: dict[tuple[str, bool], float] = {}
    out: dict[Any, Any] = {}
    _round(ctrl, {}, {})  # warm up (Numba caches, imports)
    for _ in range(args.repeats):
        _round(ctrl, best, out)
    _report(best, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
