"""Drake's closed loop on the same URDF as the baseline for ``pp.simulate``.

Needs the ``bench`` extra (``pip install pidpbc_pin[bench]``, which ``make bench`` does).
For each model (default: the Sec. 6.2 inclined cart-pendulum and the cart-pole):

- **Drake**: the bundled URDF text parsed into a continuous ``MultibodyPlant`` (no
  SceneGraph: no geometry queries), gravity set to the Pinocchio model's; the plant checked
  against Pinocchio (``robot.forward_dynamics``) at random states and forces; an LQR
  (``pydrake.systems.controllers.LinearQuadraticRegulator`` on the plant's linearisation at
  q* = 0, v = 0 with the holding force u0 that makes it an equilibrium; Q = diag(10 I, I),
  R = I) closing the loop; 10 s from q(0) = (20 deg, -0.6 m) simulated with Drake's
  ``Simulator`` and its RK5 integrator (``runge_kutta5``) at each target accuracy of a sweep.
- **pidpbc_pin**: ``pp.simulate`` (DOP853) at each (rtol, atol = rtol / 100) of a sweep, of
  (a) the PID-PBC with the paper's gains (k_e = 5, k_a = 50, k_u = -500, K_P = 1, K_I = 2,
  K_D = 0.1), reported only where it converges from the same q(0), and (b) ``pp.LQR`` with
  the same Q and R (a controller of the engine's protocol; its K and holding torque are
  checked against Drake's), so that the two engines integrate the same closed loop. Both
  are timed against Drake's LQR loop. ``pp.LQR`` runs on its fused vector field
  (``LQR.model_field``: one compiled call after crba, the Coriolis matrix and gravity); beside
  it, in interleaved rounds, (c) the same LQR as it ran before that field
  (``LQRWithoutField``: ``control`` with its argument checks, the NumPy law
  tau* - K @ (x - x*), then ``pin.aba``), for the before/after ratio of one run.

Every run is scored against a tight-tolerance run of its own engine and controller (RK5 at
accuracy 1e-12, DOP853 at rtol 1e-12): the achieved error is the largest state difference
(q [rad, m], qdot [rad/s, m/s]) at t = 0, 1, ..., 10 s. Both engines use the same 11
output times and the same maximum step (``--max-step``; default 10 s, i.e. none: the step
sizes follow from the accuracy alone). Printed per run: achieved error, vector-field
evaluations, cost per evaluation (integration wall time over evaluations), integration
wall time, and the whole call's wall and CPU time (each the minimum over ``--repeats``);
then, at matched accuracy (against the cheapest Drake run at least as accurate as each
pidpbc_pin run), the whole-run ratio pp.simulate / Drake, in CPU time: both runs are
single-threaded, and CPU time does not count the time other processes take the core from
them, which on a shared machine distorts wall-clock ratios of runs 10x apart in length.

Usage::

    python benchmarks/bench_drake.py [--models cart_pendulum_incline cart_pole] [--repeats 3]
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

import pidpbc_pin as pp

PAPER_GAINS = pp.SEC_6_2.gains
T_FINAL = pp.SEC_6_2.t_final
T_OUT = np.linspace(0.0, T_FINAL, 11)
DRAKE_ACCURACIES = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11)
PP_RTOLS = (1e-5, 1e-6, 1e-7, 1e-8, 1e-9)
TIGHT = 1e-12


@dataclass
class Run:
    label: str
    tol: float
    x: np.ndarray  # (len(T_OUT), 2n) in the paper's order (q_u, q_a, qdot_u, qdot_a)
    nfev: int
    integration: float  # [s]
    whole: float  # wall time of the whole call [s]
    cpu: float  # CPU time of the whole call [s]
    error: float = math.nan


class LQRWithoutField(pp.LQR):
    """``pp.LQR`` as the engine ran it before ``LQR.model_field``: the checked ``control``
    (no ``control_unchecked``), the law in NumPy, the plant's acceleration by ``pin.aba``
    (overriding ``torque`` also turns the fused field off)."""

    control_unchecked = None

    def torque(self, q, v):
        return self.tau_star - self.K @ self.error(q, v)


class DrakeLoop:
    """The LQR closed loop of one bundled model on Drake's MultibodyPlant."""

    def __init__(self, robot: pp.Robot, Q: np.ndarray, R: np.ndarray) -> None:
        from pydrake.multibody.parsing import Parser
        from pydrake.multibody.plant import MultibodyPlant
        from pydrake.systems.controllers import LinearQuadraticRegulator
        from pydrake.systems.framework import DiagramBuilder

        builder = DiagramBuilder()
        plant = builder.AddSystem(MultibodyPlant(0.0))
        Parser(plant).AddModelsFromString(robot.urdf_xml, "urdf")
        plant.mutable_gravity_field().set_gravity_vector(np.array(robot.model.gravity.linear))
        plant.Finalize()
        self.plant, self.robot = plant, robot
        n = robot.n
        joints = [plant.GetJointByName(name) for name in robot.coordinate_names]
        self.iq = np.array([j.position_start() for j in joints])
        self.iv = np.array([j.velocity_start() for j in joints])
        if plant.num_positions() != n or plant.num_actuators() != robot.m:
            raise SystemExit(
                f"{robot.name}: Drake sees {plant.num_positions()} positions and "
                f"{plant.num_actuators()} actuators; expected {n} and {robot.m}"
            )
        self.B = plant.MakeActuationMatrix()  # (nv, m), Drake's velocity order
        ctx = plant.CreateDefaultContext()
        self._set(ctx, np.zeros(n), np.zeros(n))
        tau_g = plant.CalcGravityGeneralizedForces(ctx)
        self.u0 = np.linalg.lstsq(self.B, -tau_g, rcond=None)[0]
        residual = np.abs(self.B @ self.u0 + tau_g).max()
        if residual > 1e-9:
            raise SystemExit(f"{robot.name}: q = 0 is no equilibrium (residual {residual:.2e})")
        plant.get_actuation_input_port().FixValue(ctx, self.u0)
        lqr = LinearQuadraticRegulator(
            plant, ctx, Q, R, input_port_index=plant.get_actuation_input_port().get_index()
        )
        # the LQR system's output is u = u0 + D (x - x0), D = -K; K is kept in the paper's
        # order (u = u0 - K (x - x0)) to compare with pp.LQR's
        K_drake = -np.asarray(lqr.D())
        self.K = np.hstack([K_drake[:, self.iq], K_drake[:, plant.num_positions() + self.iv]])
        controller = builder.AddSystem(lqr)
        builder.Connect(plant.get_state_output_port(), controller.get_input_port())
        builder.Connect(controller.get_output_port(), plant.get_actuation_input_port())
        self.diagram = builder.Build()

    def _set(self, ctx, q: np.ndarray, v: np.ndarray) -> None:
        qd, vd = np.zeros(self.plant.num_positions()), np.zeros(self.plant.num_velocities())
        qd[self.iq], vd[self.iv] = q, v
        self.plant.SetPositions(ctx, qd)
        self.plant.SetVelocities(ctx, vd)

    def check_against_pinocchio(self, samples: int = 20, seed: int = 0) -> float:
        """Largest |qdd_Drake - qdd_Pinocchio| [rad/s^2, m/s^2] at random states and forces."""
        plant, robot = self.plant, self.robot
        ctx = plant.CreateDefaultContext()
        derivs = plant.AllocateTimeDerivatives()
        rng = np.random.default_rng(seed)
        worst = 0.0
        nq = plant.num_positions()
        for _ in range(samples):
            q, v = rng.uniform(-1.0, 1.0, robot.n), rng.standard_normal(robot.n)
            u = rng.standard_normal(robot.m)
            self._set(ctx, q, v)
            plant.get_actuation_input_port().FixValue(ctx, u)
            plant.CalcTimeDerivatives(ctx, derivs)
            vdot = derivs.get_vector().CopyToVector()[nq:][self.iv]
            worst = max(worst, float(np.abs(vdot - robot.forward_dynamics(q, v, u)).max()))
        return worst

    def run(self, q0: np.ndarray, accuracy: float, max_step: float) -> Run:
        from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

        t0, c0 = time.perf_counter(), time.process_time()
        sim = Simulator(self.diagram)
        integrator = ResetIntegratorFromFlags(sim, "runge_kutta5", max_step)
        integrator.set_target_accuracy(accuracy)
        # without it the first trial step is the maximum step, which can overflow to NaN
        integrator.request_initial_step_size_target(1e-4)
        root = sim.get_mutable_context()
        ctx = self.plant.GetMyMutableContextFromRoot(root)
        self._set(ctx, q0, np.zeros(self.robot.n))
        sim.Initialize()
        nq = self.plant.num_positions()
        x = np.empty((len(T_OUT), 2 * self.robot.n))
        t1 = time.perf_counter()
        for k, t in enumerate(T_OUT):
            if t > 0.0:
                sim.AdvanceTo(t)
            state = self.plant.GetPositionsAndVelocities(ctx)
            x[k] = np.concatenate([state[self.iq], state[nq + self.iv]])
        t2, c2 = time.perf_counter(), time.process_time()
        return Run(
            "Drake RK5, LQR",
            accuracy,
            x,
            integrator.get_num_derivative_evaluations(),
            t2 - t1,
            t2 - t0,
            c2 - c0,
        )


def _pp_run(
    label: str, ctrl, q0: np.ndarray, rtol: float, det_threshold: float, max_step: float
) -> Run:
    t0, c0 = time.perf_counter(), time.process_time()
    traj = pp.simulate(
        ctrl,
        q0,
        t_final=T_FINAL,
        solver=pp.Solver(
            t_eval=T_OUT, rtol=rtol, atol=rtol / 100, max_step=max_step, det_threshold=det_threshold
        ),
    )
    whole, cpu = time.perf_counter() - t0, time.process_time() - c0
    if traj.status != "success":
        raise RuntimeError(f"{label}: status {traj.status}")
    return Run(label, rtol, np.hstack([traj.q, traj.v]), traj.nfev, traj.wall_time, whole, cpu)


def _best(fn, repeats: int) -> Run:
    runs = [fn() for _ in range(repeats)]
    best = min(runs, key=lambda r: r.cpu)
    best.integration = min(r.integration for r in runs)
    best.whole = min(r.whole for r in runs)
    return best


def _sweep(fn, tols, reference: Run, repeats: int) -> list[Run]:
    rows = []
    for tol in tols:
        run = _best(lambda tol=tol: fn(tol), repeats)
        run.error = float(np.abs(run.x - reference.x).max())
        rows.append(run)
    return rows


def _sweep_interleaved(fns, tols, references, repeats: int) -> list[list[Run]]:
    """:func:`_sweep` of several runs at once, one call of each in turn per round (so that
    the load of a shared machine falls on all of them alike); the minimum kept of each."""
    rows: list[list[Run]] = [[] for _ in fns]
    for tol in tols:
        rounds = [[fn(tol) for fn in fns] for _ in range(repeats)]
        for k, reference in enumerate(references):
            runs = [r[k] for r in rounds]
            best = min(runs, key=lambda r: r.cpu)
            best.integration = min(r.integration for r in runs)
            best.whole = min(r.whole for r in runs)
            best.error = float(np.abs(best.x - reference.x).max())
            rows[k].append(best)
    return rows


def _print(rows: list[Run], reference: Run) -> None:
    for r in rows:
        print(
            f"   {r.label:<26} tol {r.tol:7.0e}  error {r.error:9.2e}  nfev {r.nfev:7d}  "
            f"{r.integration / r.nfev * 1e6:6.2f} us/eval  integration {r.integration:7.4f} s"
            f"  whole {r.whole:7.4f} s, CPU {r.cpu:7.4f} s"
        )
    print(f"   ({reference.label} reference at tol {reference.tol:.0e}: nfev {reference.nfev})")


def _drake_cost_at(drake: list[Run], error: float) -> tuple[float, str]:
    """Whole-run CPU time of Drake's cheapest run at least as accurate as ``error``.

    Drake's achieved error is not monotone in its target accuracy (the 0.1 s maximum step
    bounds the error at loose targets), hence the cheapest qualifying run rather than an
    interpolation.
    """
    ok = [r.cpu for r in drake if r.error <= error]
    if ok:
        return min(ok), ""
    best = min(drake, key=lambda r: r.error)
    return best.cpu, f" (no Drake run that accurate: against its best, {best.error:.1e})"


def bench_model(name: str, repeats: int, max_step: float) -> None:
    robot = pp.load_model(name)
    n = robot.n
    Q = np.diag([10.0] * n + [1.0] * n)
    R = np.eye(robot.m)
    q0 = np.array(pp.SEC_6_2.q0)
    loop = DrakeLoop(robot, Q, R)
    print(
        f"== {name}: q = {robot.coordinate_names}, q(0) = (20 deg, -0.6 m), q* = 0, "
        f"{T_FINAL:g} s, max step {max_step:g} s"
    )
    print(
        f"   Drake plant against Pinocchio: max |qdd difference| = "
        f"{loop.check_against_pinocchio():.2e} on 20 random states and forces"
    )
    print(
        f"   LQR (Q = diag(10 I, I), R = I): K = {np.array2string(loop.K, precision=3)}, "
        f"u0 = {np.array2string(loop.u0, precision=4)} N"
    )

    d_ref = loop.run(q0, TIGHT, max_step)
    drake = _sweep(lambda acc: loop.run(q0, acc, max_step), DRAKE_ACCURACIES, d_ref, repeats)
    print("   Drake's Simulator, RK5 (target accuracy = tol):")
    _print(drake, d_ref)

    ctrls = _pp_controllers(name, loop, Q, R, q0, max_step)
    _bench_pp(ctrls, drake, q0, repeats, max_step)
    print()


def _pp_controllers(name: str, loop: DrakeLoop, Q, R, q0: np.ndarray, max_step: float) -> list:
    """(label, controller, det threshold) of the pp.simulate runs: the PID-PBC where it
    converges from q0, pp.LQR (checked against Drake's) and LQRWithoutField."""
    robot = loop.robot
    n = robot.n
    lqr = pp.LQR(robot, np.zeros(n), Q=Q, R=R)
    dK = float(np.abs(lqr.K - loop.K).max())
    print(
        f"   pp.LQR with the same Q, R: max |K - K_Drake| = {dK:.2e}, max |tau* - u0| = "
        f"{np.abs(lqr.tau_star - loop.u0).max():.2e} N"
    )
    if dK > 1e-6 * max(1.0, float(np.abs(loop.K).max())):
        raise SystemExit(f"{name}: pp.LQR and Drake's LQR differ (max |dK| = {dK:.3g})")
    if lqr.model_field() is None:
        raise SystemExit(f"{name}: pp.LQR has no fused field (is Numba installed?)")
    before = LQRWithoutField(robot, np.zeros(n), Q=Q, R=R)
    # a protocol controller without a stop margin: no det K event to watch
    ctrls = [("pp.simulate, pp.LQR", lqr, 0.0), ("pp.simulate, LQRWithoutField", before, 0.0)]
    pid = pp.PIDPBC(robot, PAPER_GAINS, np.zeros(n))
    try:
        p_ref = _pp_run("pp.simulate, PID-PBC", pid, q0, 1e-9, 1e-3, max_step)
        final = float(np.abs(p_ref.x[-1]).max())
        if final > 1e-3:
            raise RuntimeError(f"|x(10 s)| = {final:.3g}, not converged")
        ctrls.insert(0, ("pp.simulate, PID-PBC", pid, 1e-3))
    except (RuntimeError, pp.PidPbcError) as exc:
        print(
            f"   PID-PBC with the paper's gains (tuned for the Sec. 6.2 robot) not timed on "
            f"{name}: {exc}"
        )
    return ctrls


def _bench_pp(ctrls: list, drake: list[Run], q0: np.ndarray, repeats: int, max_step: float):
    """The pp.simulate sweeps (the two LQR ones interleaved) and their ratios to Drake."""
    refs = [_pp_run(label, ctrl, q0, TIGHT, thr, max_step) for label, ctrl, thr in ctrls]
    fns = [
        lambda rtol, c=ctrl, lb=label, thr=thr: _pp_run(lb, c, q0, rtol, thr, max_step)
        for label, ctrl, thr in ctrls
    ]
    k = len(ctrls) - 2  # the PID-PBC's sweep first, where it runs
    sweeps = [_sweep(fn, PP_RTOLS, ref, repeats) for fn, ref in zip(fns[:k], refs[:k], strict=True)]
    sweeps += _sweep_interleaved(fns[k:], PP_RTOLS, refs[k:], repeats)
    for (label, _ctrl, _thr), ref, rows in zip(ctrls, refs, sweeps, strict=True):
        print(f"   {label} (DOP853, rtol = tol, atol = tol / 100):")
        _print(rows, ref)
        print(f"   {label} against Drake at matched accuracy:")
        for r in rows:
            d_wall, note = _drake_cost_at(drake, r.error)
            print(
                f"     rtol {r.tol:7.0e}  error {r.error:9.2e}: whole run CPU {r.cpu:7.4f} s "
                f"vs Drake {d_wall:7.4f} s, ratio {r.cpu / d_wall:5.2f}{note}"
            )
        per_pp = min(r.integration / r.nfev for r in rows)
        per_d = min(r.integration / r.nfev for r in drake)
        cpu_pp = min(r.cpu / r.nfev for r in rows)
        cpu_d = min(r.cpu / r.nfev for r in drake)
        print(
            f"   cost per vector-field evaluation (whole-call CPU time / nfev): {label} "
            f"{cpu_pp * 1e6:.2f} us, Drake {cpu_d * 1e6:.2f} us, ratio {cpu_pp / cpu_d:.2f}; "
            f"in integration wall time {per_pp * 1e6:.2f} vs {per_d * 1e6:.2f} us, ratio "
            f"{per_pp / per_d:.2f}"
        )
    _print_before_after(sweeps[-2], sweeps[-1])


def _print_before_after(after: list[Run], before: list[Run]) -> None:
    """The fused field's gain on the same LQR loop (the two sweeps ran interleaved)."""
    same = max(float(np.abs(a.x - b.x).max()) for a, b in zip(after, before, strict=True))
    nfev = all(a.nfev == b.nfev for a, b in zip(after, before, strict=True))
    cpu_a = min(r.cpu / r.nfev for r in after)
    cpu_b = min(r.cpu / r.nfev for r in before)
    int_a = min(r.integration / r.nfev for r in after)
    int_b = min(r.integration / r.nfev for r in before)
    whole = [b.cpu / a.cpu for a, b in zip(after, before, strict=True)]
    print(
        f"   pp.LQR fused field against LQRWithoutField (the same closed loop, rounded "
        f"otherwise: max |x difference| = {same:.1e}, {'same' if nfev else 'other'} nfev): "
        f"per evaluation "
        f"{cpu_a * 1e6:.2f} vs {cpu_b * 1e6:.2f} us CPU, ratio {cpu_a / cpu_b:.2f}; "
        f"{int_a * 1e6:.2f} vs {int_b * 1e6:.2f} us integration wall time, ratio "
        f"{int_a / int_b:.2f}; whole runs {min(whole):.2f}-{max(whole):.2f}x faster"
    )


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", nargs="+", default=["cart_pendulum_incline", "cart_pole"])
    ap.add_argument("--repeats", type=int, default=5, help="repeats of each run (min kept)")
    ap.add_argument(
        "--max-step", type=float, default=T_FINAL, help="largest step of both integrators [s]"
    )
    args = ap.parse_args(argv)
    try:
        import pydrake  # noqa: F401
    except ImportError:
        print("Drake is not installed: pip install 'pidpbc_pin[bench]' (or make bench)")
        return 1
    from importlib.metadata import version

    print(f"pidpbc_pin {pp.__version__}, drake {version('drake')}, numpy {np.__version__}")
    for name in args.models:
        bench_model(name, args.repeats, args.max_step)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
