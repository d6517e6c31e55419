"""Cost of one evaluation of the continuous closed-loop vector field, call by call.

On the Sec. 6.2 robot of Romero et al. 2018 (inclined cart-pendulum, paper gains, a state
near q(0) = (20 deg, -0.6 m)), each figure the minimum over ``--repeats`` interleaved rounds
of ``timeit`` in this one run:

- **fused**: the engine's vector field (``ClosedLoop.continuous_rhs``) on the plain plant =
  the model, i.e. ``PIDPBC.model_field``: ``pin.crba``, ``pin.computeCoriolisMatrix``,
  ``pin.computeGeneralizedGravity`` and one compiled call for tau, y_d and qdd;
- **unfused**: the same engine with the fused field switched off (the torque law's closure,
  then ``pin.aba`` on the permuted vectors, as before the fused field);
- **bare**: the vector field of ``benchmarks/bench_engine.py``'s bare ``solve_ivp`` loop
  (the same three calls, the torque kernel, ``pin.aba``, one ``np.concatenate``; the state
  kept in Pinocchio's order, so no permutation);
- **Pinocchio**: the three calls alone (the floor of the fused field), and with ``pin.aba``.

Timed in CPU time (``time.process_time``): every call is single-threaded, and CPU time does
not count the time other processes take the core, which on a shared machine distorts
wall-clock ratios.

Printed: each cost [us] and the ratios fused / bare, fused / Pinocchio (3 calls), unfused /
bare. The two engine fields give the same numbers to rounding (tests/test_fused_field.py).

Usage::

    python benchmarks/bench_field.py [--repeats 7] [--number 20000]
"""

from __future__ import annotations

import argparse
import inspect
import math
import sys
import time
import timeit
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

import pidpbc_pin as pp
from pidpbc_pin.simulation import closed_loop, options
from pidpbc_pin.simulation.engine import simulate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_engine import Q0, bare_rhs  # noqa: E402


def _engine_field(ctrl: pp.PIDPBC, fused: bool) -> Callable[[float, np.ndarray], np.ndarray]:
    kw = {
        k: p.default
        for k, p in inspect.signature(simulate).parameters.items()
        if k not in ("ctrl", "q0", "v0", "t_final", "setpoints") and p.kind is not p.VAR_KEYWORD
    }
    if not fused:
        ctrl = ctrl.with_form("integrator")  # a copy whose fused field is switched off
        ctrl.__dict__["_field"] = None
    loop = closed_loop.ClosedLoop(options.make_options(ctrl, Q0, None, 1.0, (), kw))
    assert loop.fused == fused
    return loop.continuous_rhs()


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=7, help="interleaved rounds (min kept)")
    ap.add_argument("--number", type=int, default=20000, help="calls per timing")
    args = ap.parse_args(argv)
    ctrl = pp.SEC_6_2.controller()
    if ctrl.model_field() is None:
        print("Numba is not installed: no fused field; skipped")
        return 0
    robot = ctrl.robot
    model, data, n = robot.model, robot.data, robot.n
    x = np.concatenate([Q0, [0.4, -0.3], ctrl.initial_integrator(Q0)])
    inv = robot.tangent_index
    xp = x.copy()  # the bare loop's state, in Pinocchio's order
    xp[:n], xp[n : 2 * n] = x[:n][inv], x[n : 2 * n][inv]
    qp, vp, f = xp[:n], xp[n : 2 * n], np.zeros(n)
    fused, unfused, bare = _engine_field(ctrl, True), _engine_field(ctrl, False), bare_rhs(ctrl)

    def three() -> None:
        pin.crba(model, data, qp)
        pin.computeCoriolisMatrix(model, data, qp, vp)
        pin.computeGeneralizedGravity(model, data, qp)

    def four() -> None:
        three()
        pin.aba(model, data, qp, vp, f)

    calls = {
        "fused": lambda: fused(0.0, x),
        "unfused": lambda: unfused(0.0, x),
        "bare": lambda: bare(0.0, xp),
        "pinocchio 3": three,
        "pinocchio 4": four,
    }
    a, b = fused(0.0, x), unfused(0.0, x)
    c = bare(0.0, xp)
    assert np.allclose(a, b, rtol=1e-12, atol=1e-12)
    assert np.allclose(a[n : 2 * n], c[n : 2 * n][robot.velocity_index], rtol=1e-12, atol=1e-12)
    best = dict.fromkeys(calls, math.inf)
    for _ in range(args.repeats):
        for key, fn in calls.items():
            dt = timeit.timeit(fn, number=args.number, timer=time.process_time)
            best[key] = min(best[key], dt / args.number)
    print(f"pidpbc_pin {pp.__version__}, pinocchio {pin.__version__}, numpy {np.__version__}")
    print("one evaluation of the closed-loop vector field [us of CPU time]:")
    print("   " + "   ".join(f"{k} {v * 1e6:.2f}" for k, v in best.items()))
    print(
        f"   fused / bare = {best['fused'] / best['bare']:.2f}   "
        f"fused / Pinocchio (crba, Coriolis, gravity) = {best['fused'] / best['pinocchio 3']:.2f}"
        f"   unfused / bare = {best['unfused'] / best['bare']:.2f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
