"""Cost of one tick of the control-loop stepper ``ctrl.discrete(dt).step(q, v)``.

On the inclined cart-pendulum (2 DOF) of Sec. 6.2 of Romero et al. 2018 with the paper's
gains, and on the overhead crane (4 DOF, 2 actuated), the script measures in one run, each as
the minimum over ``--repeats`` repeats of ``timeit`` (robust to other processes):

1. **step**: one ``stepper.step(q, v)`` (Tustin update of z1 and the torque of eq. bark) at a
   state of a transient; aim <= 10 us at 2 DOF;
2. **Pinocchio**: the calls a tick rests on, at the same state and on the stepper's own data:
   ``pin.crba``, ``pin.computeCoriolisMatrix``, ``pin.computeGeneralizedGravity``;
3. the ratio step / Pinocchio, and the same with a saturating ``torque_limits`` (the
   anti-windup evaluates the law up to three times a tick while saturated), in its two
   regimes: the applied integrator is the paper's (z1 = z1_pid: one more torque, at the
   previous z1) and it was held before (z1 != z1_pid: Tustin's update of the applied z1 and
   two more torques). Both are measured at rest, (q, 0), where y_d = 0 makes every tick the
   same (a saturated tick at a moving state drifts out of its regime within the repeats).

Usage::

    python benchmarks/bench_discrete.py [--repeats 7] [--number 5000]
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from _baseline import beside
from _timing import mean_call

import pidpbc_pin as pp

CASES = {
    pp.SEC_6_2.model: (
        pp.SEC_6_2.gains,
        np.array([0.35, -0.6]),
    ),
    "overhead_crane": (
        pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07),
        np.array([0.2, -0.1, 0.3, -0.2]),
    ),
}
DT = 0.01


def _measure(name: str, number: int, repeats: int) -> None:
    gains, q0 = CASES[name]
    robot = pp.load_model(name)
    ctrl = pp.PIDPBC(robot, gains, np.zeros(robot.n))
    traj = pp.simulate(
        ctrl, q0, t_final=0.5, solver=pp.Solver(n_out=51), feedback=pp.Feedback(control_period=DT)
    )
    q, v = traj.q[10].copy(), traj.v[10].copy()  # a state of the transient
    stepper = ctrl.discrete(DT)
    stepper.reset(q0)
    stepper.step(q, v)  # load the compiled kernels
    own = stepper.controller.robot
    model, data = own.model, own.data
    qp = own.configuration(q)
    pin_cost = (
        mean_call(lambda: pin.crba(model, data, qp), number, repeats)
        + mean_call(lambda: pin.computeCoriolisMatrix(model, data, qp, v), number, repeats)
        + mean_call(lambda: pin.computeGeneralizedGravity(model, data, qp), number, repeats)
    )
    t_step = mean_call(lambda: stepper.step(q, v), number, repeats)
    t_sync, t_held = _saturated(ctrl, q0, q, v, number, repeats)
    print(f"{name} (n = {robot.n}, m = {robot.m}):")
    print(f"  step                       {1e6 * t_step:8.2f} us")
    print(f"  Pinocchio calls of a tick  {1e6 * pin_cost:8.2f} us  (crba + Coriolis + gravity)")
    print(f"  step / Pinocchio           {t_step / pin_cost:8.2f}")
    beside("discrete", f"{1e6 * t_step:.2f} ({name})")
    for label, t_sat in (("z1 = z1_pid", t_sync), ("z1 held", t_held)):
        print(
            f"  step, saturated, {label:11s} {1e6 * t_sat:6.2f} us  "
            f"({t_sat / pin_cost:.2f} x Pinocchio)"
        )


def _saturated(
    ctrl: pp.PIDPBC, q0: np.ndarray, q: np.ndarray, v: np.ndarray, number: int, repeats: int
) -> tuple[float, float]:
    """Mean time of a saturated tick at rest (q, 0) [s]: (z1 = z1_pid, z1 held before)."""
    rest = np.zeros_like(v)
    probe = ctrl.discrete(DT)
    probe.reset(q0)
    bound = 0.5 * float(np.max(np.abs(probe.step(q, rest))))
    sync = ctrl.discrete(DT, torque_limits=bound)
    sync.reset(q0)
    held = ctrl.discrete(DT, torque_limits=bound)
    held.reset(q0)
    for _ in range(10_000):  # moving: until the anti-windup holds z1
        held.step(q, v)
        if held.frozen:
            break
    for st in (sync, held):
        st.step(q, rest)
        st.step(q, rest)  # y_d = 0 from here on: every tick the same
    assert sync.saturated and np.array_equal(sync.z1, sync.z1_pid)
    assert held.saturated and not np.array_equal(held.z1, held.z1_pid)
    times = [mean_call(lambda st=st: st.step(q, rest), number, repeats) for st in (sync, held)]
    assert sync.saturated and held.saturated and not np.array_equal(held.z1, held.z1_pid)
    return times[0], times[1]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=7, help="timeit repeats (min is kept)")
    ap.add_argument("--number", type=int, default=5000, help="calls per timeit repeat")
    args = ap.parse_args(argv)
    print(f"pidpbc_pin {pp.__version__}, pinocchio {pin.__version__}, numpy {np.__version__}")
    for name in CASES:
        _measure(name, args.number, args.repeats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
