"""Cost of the PID-PBC torque law and of closed-loop simulation, for the Sec. 6.2 robot.

On the inclined cart-pendulum of Romero et al. 2018 with the paper's gains
(k_e = 5, k_a = 50, k_u = -500, K_P = 1, K_I = 2, K_D = 0.1), the script measures, all in
one run and each as the minimum over ``--repeats`` repeats of ``timeit`` (robust to other
processes on the machine):

1. **torque / Pinocchio**: one ``ctrl.torque(q, v, z1)`` (eqs. bark, bark0, bfS) over the
   summed cost of the Pinocchio calls it rests on at the same state: ``pin.crba``,
   ``pin.computeCoriolisMatrix``, ``pin.computeGeneralizedGravity`` and ``pin.aba`` (the
   forward dynamics the simulator calls next). Aim: <= 4.
2. **closed loop / zero torque**: the wall time of a 10 s closed-loop run of the Sec. 6.2
   scenario (q(0) = (20 deg, -0.6 m), q_a* = 0 then -0.3 m at 5 s) over the same run with
   a controller whose torque is zero (the bare Pinocchio dynamics through the same
   simulator and integrator). Aim: <= 2. Reported for the integration alone
   (``Trajectory.wall_time``) and for the whole ``simulate`` call, which also evaluates the
   recorded states at ``--n-out`` samples, and the reading of the signals (tau, u, y_d, K,
   H_d, U, qdd; evaluated on first access, timed apart); the per-evaluation
   ratio of the vector field is printed too, since the two runs take different steps.
3. **real-time factor**: simulated time over wall time, for both measures of 2.

Usage::

    python benchmarks/bench_controller.py [--repeats 7] [--number 2000] [--n-out 1001]
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from _baseline import beside
from _timing import best_run, mean_call

import pidpbc_pin as pp

SCENARIO = pp.SEC_6_2
GAINS = SCENARIO.gains
Q0 = np.array(SCENARIO.q0)
SETPOINTS = [(t, np.array(q)) for t, q in SCENARIO.setpoints]
T_FINAL = SCENARIO.t_final
SIGNALS = ("tau", "u", "y_d", "K", "det_K", "H_d", "U", "qdd")
#: aims: torque / Pinocchio sum (1.), closed loop / zero torque, integration alone (2.)
AIM_TORQUE, AIM_CLOSED_LOOP = 4.0, 2.0
#: relative det K threshold of the run with the stop event on
DET_EVENT = 1e-3


class ZeroTorque(pp.PIDPBC):
    """The same controller object with tau = 0 and y_d = 0 (z1 stays constant)."""

    def evaluate(self, q, v, z1, z2=None):
        zero = np.zeros(self.robot.m)
        return zero, zero, float("nan")

    def torque(self, q, v, z1, z2=None):
        return np.zeros(self.robot.m)

    def with_setpoint(self, q_star):
        return ZeroTorque(self.robot, self.gains, q_star, _report=self.report)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=7, help="timeit repeats (min is kept)")
    ap.add_argument("--number", type=int, default=2000, help="calls per timeit repeat")
    ap.add_argument("--run-repeats", type=int, default=3, help="repeats of each 10 s run")
    ap.add_argument("--n-out", type=int, default=1001, help="recorded samples per run")
    args = ap.parse_args(argv)

    robot = SCENARIO.robot()
    ctrl = SCENARIO.controller(robot)
    ref = pp.simulate(ctrl, Q0, t_final=T_FINAL, setpoints=SETPOINTS, solver=pp.Solver(n_out=101))
    k = 3  # a state in the transient (t = 0.3 s), not a rest point
    q, v, z1 = ref.q[k].copy(), ref.v[k].copy(), ref.z1[k].copy()
    model, data = robot.model, robot.data
    qp = robot.configuration(q)
    tau_full = np.zeros(robot.n)
    tau_full[robot.s :] = ctrl.torque(q, v, z1)

    print(f"pidpbc_pin {pp.__version__}, pinocchio {pin.__version__}, numpy {np.__version__}")
    print(f"state q = {np.array2string(q, precision=4)}, v = {np.array2string(v, precision=4)}")
    print()

    # ---------------------------------------------------------------- 1. torque vs Pinocchio
    ctrl.torque(q, v, z1)  # compile / warm up
    costs = {
        "pin.crba": mean_call(lambda: pin.crba(model, data, qp), args.number, args.repeats),
        "pin.computeCoriolisMatrix": mean_call(
            lambda: pin.computeCoriolisMatrix(model, data, qp, v), args.number, args.repeats
        ),
        "pin.computeGeneralizedGravity": mean_call(
            lambda: pin.computeGeneralizedGravity(model, data, qp), args.number, args.repeats
        ),
        "pin.aba": mean_call(
            lambda: pin.aba(model, data, qp, v, tau_full), args.number, args.repeats
        ),
    }
    pin_sum = sum(costs.values())
    t_torque = mean_call(lambda: ctrl.torque(q, v, z1), args.number, args.repeats)
    t_eval = mean_call(lambda: ctrl.evaluate(q, v, z1), args.number, args.repeats)
    t_fd = mean_call(
        lambda: robot.forward_dynamics(q, v, tau_full[robot.s :]), args.number, args.repeats
    )
    print("1. one torque evaluation against the Pinocchio calls it needs (same state)")
    for name, c in costs.items():
        print(f"   {name:<32} {c * 1e6:8.2f} us")
    print(f"   {'sum of the Pinocchio calls':<32} {pin_sum * 1e6:8.2f} us")
    print(f"   {'ctrl.torque(q, v, z1)':<32} {t_torque * 1e6:8.2f} us")
    print(f"   {'ctrl.evaluate(q, v, z1)':<32} {t_eval * 1e6:8.2f} us   (tau, y_d, det K)")
    print(f"   {'robot.forward_dynamics':<32} {t_fd * 1e6:8.2f} us")
    print(f"   ratio torque / Pinocchio sum = {t_torque / pin_sum:.2f}   (aim <= {AIM_TORQUE:g})")
    beside("torque", f"{t_torque / pin_sum:.2f}")
    print(f"   ratio evaluate / Pinocchio sum = {t_eval / pin_sum:.2f}")
    print()

    # ---------------------------------------------------------------- 2. closed loop vs zero
    zero = ZeroTorque(robot, GAINS, ctrl.q_star, _report=ctrl.report)

    def run(c, det_threshold):
        return pp.simulate(
            c,
            Q0,
            t_final=T_FINAL,
            setpoints=SETPOINTS,
            solver=pp.Solver(n_out=args.n_out, det_threshold=det_threshold),
        )

    # The zero-torque pendulum falls through det K = 0 (|q_u - psi| = 41 deg); the event
    # that watches it is switched off in both runs so that they do the same work per step.
    rows = []
    for label, c, thr in (
        ("closed loop", ctrl, 0.0),
        ("zero torque", zero, 0.0),
        ("closed loop, det K event on", ctrl, DET_EVENT),
    ):
        wall, traj = best_run(lambda c=c, thr=thr: run(c, thr), args.run_repeats)
        integ = min(run(c, thr).wall_time for _ in range(args.run_repeats))
        rows.append((label, wall, integ, traj))
        print(
            f"   {label:<30} status {traj.status:<8} nfev {traj.nfev:6d}  integration "
            f"{integ:7.3f} s  whole simulate() {wall:7.3f} s  "
            f"({integ / traj.nfev * 1e6:6.1f} us per vector-field evaluation)"
        )
    (_, w_cl, i_cl, tr_cl), (_, w_z, i_z, tr_z), _ = rows
    print("2. 10 s closed-loop run over the same run with zero torque")
    print(f"   integration alone: ratio {i_cl / i_z:.2f}   (aim <= {AIM_CLOSED_LOOP:g})")
    print(f"   whole simulate() with {args.n_out} recorded samples: ratio {w_cl / w_z:.2f}")
    per_cl, per_z = i_cl / tr_cl.nfev, i_z / tr_z.nfev
    print(
        f"   per vector-field evaluation: ratio {per_cl / per_z:.2f} "
        f"(steps differ: nfev {tr_cl.nfev} vs {tr_z.nfev})"
    )
    # the signals are deferred to their first access: time the reading of them all
    read = math.inf
    for _ in range(args.run_repeats):
        fresh = run(ctrl, 0.0)
        t0 = time.perf_counter()
        for name in SIGNALS:
            getattr(fresh, name)
        read = min(read, time.perf_counter() - t0)
    print(
        f"   recording the states at {args.n_out} samples (whole call - integration): "
        f"{w_cl - i_cl:.4f} s"
    )
    print(
        f"   reading the signals {', '.join(SIGNALS)} at {args.n_out} samples: "
        f"{read:.4f} s ({read / args.n_out * 1e6:.1f} us per sample); whole call and "
        f"reading over the integration alone: ratio {(w_cl + read) / i_cl:.2f}"
    )
    print()
    print("3. real-time factor of the closed loop (simulated / wall time)")
    print(f"   integration alone: {T_FINAL / i_cl:.1f}x   whole simulate(): {T_FINAL / w_cl:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
