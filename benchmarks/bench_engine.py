"""Cost of the simulation engine against bare loops over the same Pinocchio calls.

The Sec. 6.2 scenario of Romero et al. 2018 (inclined cart-pendulum, paper gains, q(0) =
(20 deg, -0.6 m), q_a* = 0 then -0.3 m at 5 s, 10 s), every figure a ratio of two timings
taken in this one run (minimum over ``--repeats``):

1. **diagnostics**: ``simulate(..., n_out=1001)`` over the same run with ``n_out=2`` (the
   recorded signals are evaluated on first access: aim <= 1.3); reading every recorded
   signal (tau, u, y_d, K, det_K, H_d, U, qdd) afterwards over the same 2-sample run (aim
   <= 0.3); and the call with that read together over it (1.3 would be the stricter aim,
   not met: its floor is printed). The call's excess is the recording of the states,
   mostly DOP853's dense output (three more evaluations of the vector field in every step
   that holds a sample), split by a timed solver into those evaluations (against the fused
   field alone, called in a row on the recorded states, and its Pinocchio calls), the
   holding and writing of the samples, and the rest; the read is timed a sample against its
   floor, a bare loop over the recorded states making the Pinocchio calls the signals need
   (``pin.crba``, ``pin.computeCoriolisMatrix``, ``pin.computeGeneralizedGravity``,
   ``pin.computePotentialEnergy`` for V_u(q_u)) and nothing else, and split into the pass
   of the first three calls, the compiled loop over the samples, V_u's potential energies,
   V_N at each segment's start, and the rest. The floor of the call and the read is the
   2-sample run plus the Pinocchio calls of the extra evaluations and of the read.
2. **closed loop / bare solve_ivp**: ``simulate(..., n_out=2)`` over
   ``scipy.integrate.solve_ivp(method="DOP853")`` whose vector field makes the same calls
   (``pin.crba``, ``pin.computeCoriolisMatrix``, ``pin.computeGeneralizedGravity`` in the
   torque kernel, ``pin.aba``) at the same rtol/atol, over the same two segments with the
   same jump of z1. Aim <= 1.3. The vector-field cost per evaluation is printed too.
3. **sampled data at 1 kHz**: ``simulate(..., control_period=1e-3)`` for 10 s: wall time,
   real-time factor, evaluations of the plant's vector field a tick (4: one RK4 step) and
   the cost of a tick (the torque law once, the plant integration, the bookkeeping).

Usage::

    python benchmarks/bench_engine.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pinocchio as pin
from _baseline import beside
from _timing import best_run

import pidpbc_pin as pp

SCENARIO = pp.SEC_6_2
Q0 = np.array(SCENARIO.q0)
SETPOINTS = [(t, np.array(q)) for t, q in SCENARIO.setpoints]
T_FINAL = SCENARIO.t_final
RTOL, ATOL = 1e-9, 1e-11
DIAGNOSTICS = ("tau", "u", "y_d", "K", "det_K", "H_d", "U", "qdd")
#: aims: the recorded call and the read of its diagnostics (1.), the engine over a bare
#: solve_ivp (2.)
AIM_DIAGNOSTICS, AIM_READ, AIM_ENGINE = 1.3, 0.3, 1.3


def bare_rhs(
    c: pp.PIDPBC, count: list[int] | None = None
) -> Callable[[float, np.ndarray], np.ndarray]:
    """The bare closed-loop vector field of ``c``: the torque kernel and ``pin.aba``, no engine.

    The state x = (q, qdot, z1) is kept in Pinocchio's joint order (the paper's order is a
    permutation of it), so the field does nothing but the four Pinocchio calls
    (``pin.crba``, ``pin.computeCoriolisMatrix``, ``pin.computeGeneralizedGravity``,
    ``pin.aba``), the compiled torque kernel and one ``np.concatenate``; ``count[0]`` (if
    given) counts the evaluations. The benchmarks' common reference (bench_field,
    bench_dop853 take it from here).
    """
    from pidpbc_pin import law

    law.load()
    kernel = law.torque
    robot = c.robot
    model, data, n, s = robot.model, robot.data, robot.n, robot.s
    idx = robot.velocity_index
    spring, gen = np.zeros(n), np.zeros(n)
    P = c.law_parameters
    counter = [0] if count is None else count

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        counter[0] += 1
        q, v, z1 = x[:n], x[n : 2 * n], x[2 * n :]
        Mu = pin.crba(model, data, q)
        C = pin.computeCoriolisMatrix(model, data, q, v)
        g = pin.computeGeneralizedGravity(model, data, q)
        tau, _, yd = kernel(Mu, C, g, spring, v[idx], z1, P)
        gen[idx[s:]] = tau
        qdd = pin.aba(model, data, q, v, gen)
        return np.concatenate([v, qdd, yd])

    return rhs


def bare_run(ctrl: pp.PIDPBC, method: object = "DOP853") -> tuple[np.ndarray, int]:
    """The Sec. 6.2 run by ``solve_ivp(method=...)`` over :func:`bare_rhs`, the same two
    segments and jump of z1 as ``simulate``: (final (q, qdot) in the paper's order, nfev)."""
    from scipy.integrate import solve_ivp

    robot = ctrl.robot
    n, idx = robot.n, robot.velocity_index
    ((t_switch, q_switch),) = SETPOINTS
    c2 = ctrl.with_setpoint(q_switch)
    count = [0]
    x0 = np.zeros(2 * n + robot.m)
    x0[idx] = Q0
    x0[2 * n :] = ctrl.initial_integrator(Q0)
    kw: dict[str, Any] = {"method": method, "rtol": RTOL, "atol": ATOL}
    a = solve_ivp(bare_rhs(ctrl, count), (0.0, t_switch), x0, **kw)
    x1 = a.y[:, -1].copy()
    x1[2 * n :] = ctrl.state_jump(c2, x1[2 * n :])
    b = solve_ivp(bare_rhs(c2, count), (t_switch, T_FINAL), x1, **kw)
    xf = b.y[:, -1]
    return np.concatenate([xf[:n][idx], xf[n : 2 * n][idx]]), count[0]


def _signal_floor(robot: pp.Robot, tr: pp.Trajectory) -> float:
    """The Pinocchio calls the recorded signals need, over the states of ``tr``: seconds."""
    model, data = robot.model, robot.data
    inv = robot.tangent_index
    Q = np.ascontiguousarray(tr.q if inv is None else tr.q[:, inv])
    V = np.ascontiguousarray(tr.v if inv is None else tr.v[:, inv])
    QU = Q.copy()
    QU[:, robot.velocity_index[robot.s :]] = 0.0  # (q_u, 0) for V_u
    crba, cor, grav = pin.crba, pin.computeCoriolisMatrix, pin.computeGeneralizedGravity
    energy = pin.computePotentialEnergy
    t0 = time.perf_counter()
    for q, v, qu in zip(Q, V, QU, strict=True):
        crba(model, data, q)
        cor(model, data, q, v)
        grav(model, data, q)
        energy(model, data, qu)
    return time.perf_counter() - t0


def _recording_split(run: Callable[[], pp.Trajectory], repeats: int) -> dict[str, float]:
    """Where the recording of the states goes, from runs with a timed Dop853 (minimum
    over ``repeats``): the extra stages of the dense output [s] (in the steps, or together
    at the flushes), the holding and writing of the samples [s] (``sample_later`` and
    ``flush_samples`` without those stages)."""
    from pidpbc_pin.simulation import continuous
    from pidpbc_pin.simulation.dop853 import Dop853

    acc = {"extra": 0.0, "sampling": 0.0}
    clock = time.perf_counter

    class Timed(Dop853):
        def _extra_stages(self) -> None:
            t0 = clock()
            super()._extra_stages()
            acc["extra"] += clock() - t0

        def _extra_held(self, P: np.ndarray, S: np.ndarray) -> None:
            t0 = clock()
            super()._extra_held(P, S)
            acc["extra"] += clock() - t0

        def sample_later(self, t_out: np.ndarray, k: int, t_hi: float, out: np.ndarray) -> int:
            t0 = clock()
            j = super().sample_later(t_out, k, t_hi, out)
            acc["sampling"] += clock() - t0
            return j

        def flush_samples(self) -> None:
            t0 = clock()
            super().flush_samples()
            acc["sampling"] += clock() - t0

    original = continuous.solver_class
    best = {"extra": math.inf, "hold": math.inf}
    continuous.solver_class = lambda method: Timed if method == "DOP853" else original(method)
    try:
        for _ in range(repeats):
            acc["extra"] = acc["sampling"] = 0.0
            run()
            best["extra"] = min(best["extra"], acc["extra"])
            best["hold"] = min(best["hold"], acc["sampling"] - acc["extra"])
    finally:
        continuous.solver_class = original
    return best


def _field_alone(ctrl: pp.PIDPBC, tr: pp.Trajectory, repeats: int) -> float:
    """The fused vector field ``ctrl.model_field()`` called in a row on the recorded states:
    seconds a call (minimum over ``repeats``)."""
    field = ctrl.model_field()
    X = np.ascontiguousarray(np.concatenate([tr.q, tr.v, tr.xi], axis=1))
    rows = list(X)
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for x in rows:
            field(x)
        best = min(best, (time.perf_counter() - t0) / len(rows))
    return best


def _field_pinocchio(robot: pp.Robot, tr: pp.Trajectory, repeats: int) -> float:
    """The Pinocchio calls of one evaluation of the fused field (``pin.crba``,
    ``pin.computeCoriolisMatrix``, ``pin.computeGeneralizedGravity``) over the recorded
    states: seconds a state (minimum over ``repeats``)."""
    model, data = robot.model, robot.data
    inv = robot.tangent_index
    Q = np.ascontiguousarray(tr.q if inv is None else tr.q[:, inv])
    V = np.ascontiguousarray(tr.v if inv is None else tr.v[:, inv])
    crba, cor, grav = pin.crba, pin.computeCoriolisMatrix, pin.computeGeneralizedGravity
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for q, v in zip(Q, V, strict=True):
            crba(model, data, q)
            cor(model, data, q, v)
            grav(model, data, q)
        best = min(best, (time.perf_counter() - t0) / len(Q))
    return best


def _read_parts(tr: pp.Trajectory, repeats: int) -> dict[str, float]:
    """Seconds of the parts of reading the signals of ``tr``, each on fresh signal batches of
    its segments (minimum over ``repeats``): the pass of Pinocchio calls (crba, Coriolis,
    gravity), the compiled loop over the samples, V_u's potential energies and V_N at each
    segment's start (its quadrature there)."""
    assert isinstance(tr.controller, pp.PIDPBC)
    best = dict.fromkeys(("pass", "loop", "V_u", "V_N"), math.inf)
    clock = time.perf_counter
    for _ in range(repeats):
        acc = dict.fromkeys(best, 0.0)
        for seg in tr.segments():
            batch = tr.controller.with_setpoint(seg.q_star[0]).signal_batch(seg.q, seg.v, seg.xi)
            steps = (
                ("pass", lambda b=batch: b._pinocchio_pass(True)),
                ("loop", lambda b=batch: b._kernel(True, at_law=True)),
                ("V_u", lambda b=batch: b._potential_parts),
                ("V_N", lambda b=batch: b._VN),
            )
            for key, step in steps:
                t0 = clock()
                step()
                acc[key] += clock() - t0
        best = {key: min(best[key], acc[key]) for key in best}
    return best


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=9, help="interleaved rounds (min kept)")
    args = ap.parse_args(argv)
    ctrl = SCENARIO.controller()
    robot = ctrl.robot

    def run(n_out: int, **kw: object) -> pp.Trajectory:
        return pp.simulate(
            ctrl,
            Q0,
            t_final=T_FINAL,
            setpoints=SETPOINTS,
            solver=pp.Solver(n_out=n_out, rtol=RTOL, atol=ATOL),
            **kw,
        )

    reads: list[float] = []  # the time of the reads alone, each round

    def run_and_read() -> pp.Trajectory:
        tr = run(1001)
        t0 = time.perf_counter()
        for name in DIAGNOSTICS:
            getattr(tr, name)
        reads.append(time.perf_counter() - t0)
        return tr

    run(2)  # warm up (Numba cache, imports)
    pp.simulate(
        ctrl, Q0, t_final=0.01, feedback=pp.Feedback(control_period=1e-3)
    )  # and the sampled-data kernels
    bare_run(ctrl)
    print(f"pidpbc_pin {pp.__version__}, pinocchio {pin.__version__}, numpy {np.__version__}")
    # interleaved rounds, the minimum of each kept: every measure sees the same machine load
    best = {"2": math.inf, "lazy": math.inf, "read": math.inf, "bare": math.inf}
    best["floor"] = math.inf
    parts = dict.fromkeys(("pass", "loop", "V_u", "V_N"), math.inf)
    for _ in range(args.repeats):
        for key, fn in (
            ("2", lambda: run(2)),
            ("lazy", lambda: run(1001)),
            ("read", run_and_read),
            ("bare", lambda: bare_run(ctrl)),
        ):
            dt, res = best_run(fn, 1)
            if dt < best[key]:
                best[key] = dt
                if key == "2":
                    tr2 = res
                if key == "bare":
                    x_bare, nfev_bare = res
                if key == "read":
                    tr1001 = res
        best["floor"] = min(best["floor"], _signal_floor(robot, tr1001))
        now = _read_parts(tr1001, 1)
        parts = {k: min(v, now[k]) for k, v in parts.items()}
    t2, t1001_lazy, t1001, tb = best["2"], best["lazy"], best["read"], best["bare"]
    print("1. diagnostics of the README's call (1001 samples) over the same run with 2")
    print(
        f"   n_out=2: {t2 * 1e3:8.1f} ms   n_out=1001 (not read): {t1001_lazy * 1e3:8.1f} ms"
        f"   n_out=1001, every signal read: {t1001 * 1e3:8.1f} ms"
    )
    print(
        f"   ratio n_out=1001 / 2 samples = {t1001_lazy / t2:.2f}   (aim <= {AIM_DIAGNOSTICS:g}); "
        f"the read alone / 2 samples = {min(reads) / t2:.2f}   (aim <= {AIM_READ:g}); "
        f"the call and the read / 2 samples = {t1001 / t2:.2f}"
    )
    split = _recording_split(lambda: run(1001), args.repeats)
    n_extra = tr1001.nfev - tr2.nfev  # the dense output's evaluations (3 a step with samples)
    field_us = _field_alone(ctrl, tr1001, args.repeats) * 1e6
    pin_us = _field_pinocchio(robot, tr1001, args.repeats) * 1e6
    rest = t1001_lazy - t2 - split["extra"] - split["hold"]
    print(
        f"   recording the states: {(t1001_lazy - t2) * 1e3:.1f} ms over n_out=2: {n_extra} "
        f"extra evaluations {split['extra'] * 1e3:.1f} ms ({split['extra'] / n_extra * 1e6:.1f}"
        f" us each; the fused field alone {field_us:.1f} us, its Pinocchio calls "
        f"{pin_us:.1f} us), holding and writing the samples {split['hold'] * 1e3:.2f} ms, "
        f"the rest {rest * 1e3:.2f} ms"
    )
    N = len(tr1001)
    read_us = min(reads) / N * 1e6
    floor_us = best["floor"] / N * 1e6
    print(
        f"   reading the signals: {read_us:.2f} us a sample ({N} samples); floor of its "
        f"Pinocchio calls {floor_us:.2f} us a sample ({read_us / floor_us:.2f}x)"
    )
    us = {k: v / N * 1e6 for k, v in parts.items()}
    print(
        f"   of which the pass of crba, Coriolis, gravity {us['pass']:.2f} us, the compiled loop "
        f"{us['loop']:.2f} us, V_u's potential energies {us['V_u']:.2f} us, V_N at each "
        f"segment's start {us['V_N']:.2f} us, the rest {read_us - sum(us.values()):.2f} us "
        "(NumPy, on a cold cache after the run)"
    )
    floor = t2 + (n_extra * pin_us + N * floor_us) * 1e-6
    print(
        f"   floor of the call and the read, the Pinocchio calls of their extra work over "
        f"n_out=2: {floor / t2:.2f}"
    )
    err = float(np.abs(x_bare - np.concatenate([tr2.q[-1], tr2.v[-1]])).max())
    print("2. closed loop, 2 samples, over a bare solve_ivp(DOP853) on the same calls")
    print(
        f"   engine {t2 * 1e3:8.1f} ms (nfev {tr2.nfev})   bare {tb * 1e3:8.1f} ms "
        f"(nfev {nfev_bare})   final states differ by {err:.2g}"
    )
    print(
        f"   ratio = {t2 / tb:.2f}   (aim <= {AIM_ENGINE:g}); per evaluation "
        f"{t2 / tr2.nfev * 1e6:.1f} us vs {tb / nfev_bare * 1e6:.1f} us"
    )
    beside("closed_loop", f"{t2 / tb:.2f}")

    ts, trs = best_run(
        lambda: run(2, feedback=pp.Feedback(control_period=1e-3)), max(1, args.repeats // 3)
    )
    print("3. sampled data at 1 kHz, 10 s")
    print(
        f"   {ts * 1e3:8.1f} ms, real-time factor {T_FINAL / ts:.1f}x, nfev {trs.nfev} "
        f"({trs.nfev / 1e4:.1f} evaluations a tick), {ts / 1e4 * 1e6:.1f} us a tick"
    )
    print(f"   ratio to the continuous run = {ts / t2:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
