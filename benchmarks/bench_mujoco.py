"""Cost of the MuJoCo engine (pidpbc_pin.simulation.mujoco), as ratios measured in one run.

For the inclined cart-pendulum of Sec. 6.2 (paper's gains, q(0) = (20 deg, -0.6 m)) and the
overhead crane, at a 1 kHz control rate (T = 1 ms, one RK4 physics step per tick), over
``--t-final`` seconds, each wall time the minimum over ``--repeats`` runs:

1. **simulate_mujoco / mj_step**: one tick of :func:`simulate_mujoco` (the loop's wall time,
   ``Trajectory.wall_time``, and the whole call with its recorded signals, over the number
   of ticks) against one ``mujoco.mj_step`` alone (a Python loop of ``mj_step`` with a
   constant applied force, the floor any MuJoCo loop driven from Python pays);
2. **Pinocchio engine / MuJoCo loop**: ``pp.simulate(ctrl, q0, control_period=1e-3)``
   (the Pinocchio engine's sampled-data mode, scipy DOP853 between ticks) against a bare
   MuJoCo 1 kHz loop under the same torque law (per tick: y_d, the trapezoidal update of
   z1, the torque, ``mj_step``; y_d and tau from ``ctrl.evaluate``). The issue's aim is
   <= 2.
3. **MuJoCo loop / mj_step**: what the torque law adds to a MuJoCo tick.

Usage::

    python benchmarks/bench_mujoco.py [--t-final 10] [--repeats 3] [--pin-repeats 1]
"""

from __future__ import annotations

import argparse
import math
import time
import timeit
from collections.abc import Callable, Sequence

import numpy as np

import pidpbc_pin as pp

try:
    import mujoco

    from pidpbc_pin.simulation.mujoco import MujocoPlant, simulate_mujoco
except ImportError:  # pragma: no cover - reported by main()
    mujoco = None

T = 1e-3
CASES = {
    "cart_pendulum_incline": (pp.Gains(ke=5.0, ka=50.0, ku=-500.0, KP=1.0, KI=2.0, KD=0.1),
                              [math.radians(20.0), -0.6]),
    "overhead_crane": (pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07),
                       [0.3, -0.2, -0.5, 0.4]),
}


class Protocol:
    """The engine's controller protocol on a PIDPBC (until PIDPBC implements it)."""

    def __init__(self, ctrl: pp.PIDPBC) -> None:
        self.ctrl, self.robot, self.q_star = ctrl, ctrl.robot, ctrl.q_star
        self.state_size = ctrl.robot.m

    def initial_state(self, q0, v0):
        return self.ctrl.initial_integrator(q0)

    def control(self, q, v, xi):
        tau, yd, _ = self.ctrl.evaluate(q, v, xi)
        return tau, yd

    def __getattr__(self, name):
        return getattr(self.ctrl, name)


def _best(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = fn()
        wall = time.perf_counter() - t0
        if wall < best:
            best, out = wall, res
    return best, out


def mj_step_loop(plant: MujocoPlant, ticks: int) -> None:
    """ticks calls of mj_step with a constant applied force: the floor of a MuJoCo loop."""
    m, d = plant.model, plant.data
    plant.reset(np.full(plant.robot.n, 0.1))
    plant.set_torque(np.full(plant.robot.m, 0.1))
    for _ in range(ticks):
        mujoco.mj_step(m, d)


def mujoco_law_loop(plant: MujocoPlant, ctrl: pp.PIDPBC, q0: np.ndarray, ticks: int) -> None:
    """A bare 1 kHz MuJoCo loop under the PID-PBC: y_d, trapezoidal z1, torque, mj_step.

    y_d and tau come from ``ctrl.evaluate`` (one pass over the dynamics, compiled kernel),
    the cheapest exact way: y_d at the new state, then tau at the updated z1.
    """
    m, d = plant.model, plant.data
    qi, di, act = plant.qpos_index, plant.dof_index, plant._act
    plant.reset(q0)
    z1 = ctrl.initial_integrator(q0)
    y_prev = None
    for _ in range(ticks):
        q, v = d.qpos[qi], d.qvel[di]
        _, y, _ = ctrl.evaluate(q, v, z1)
        if y_prev is not None:
            z1 = z1 + 0.5 * T * (y_prev + y)
        d.qfrc_applied[act] = ctrl.evaluate(q, v, z1)[0]
        y_prev = y
        mujoco.mj_step(m, d)


def bench(name: str, t_final: float, repeats: int, pin_repeats: int) -> dict[str, float]:
    gains, q0 = CASES[name]
    q0 = np.asarray(q0, dtype=float)
    robot = pp.load_model(name)
    ctrl = pp.PIDPBC(robot, gains, np.zeros(robot.n))
    plant = MujocoPlant(robot, timestep=T)
    ticks = round(t_final / T)
    step, _ = _best(lambda: mj_step_loop(plant, ticks), repeats)
    law, _ = _best(lambda: mujoco_law_loop(plant, ctrl, q0, ticks), repeats)
    call, traj = _best(lambda: simulate_mujoco(Protocol(ctrl), q0, t_final=t_final,
                                               control_period=T, plant=plant, n_out=1001),
                       repeats)
    loop = traj.wall_time  # type: ignore[union-attr]
    pin_wall, ref = _best(lambda: pp.simulate(ctrl, q0, t_final=t_final, control_period=T,
                                              n_out=2), pin_repeats)
    assert traj.success and ref.success  # type: ignore[union-attr]
    q, v = q0, np.full(robot.n, 0.1)
    z1 = ctrl.initial_integrator(q0)
    one = min(timeit.repeat(lambda: ctrl.evaluate(q, v, z1), number=2000, repeat=5)) / 2000
    us = 1e6 / ticks
    print(f"\n{name} (n = {robot.n}), {t_final:g} s at 1 kHz, {ticks} ticks, RK4 h = T")
    print(f"  one ctrl.evaluate (tau and y_d)    {one * 1e6:8.2f} us")
    print(f"  mj_step alone                      {step * us:8.2f} us/tick")
    print(f"  MuJoCo loop under the torque law   {law * us:8.2f} us/tick")
    print(f"  simulate_mujoco, loop              {loop * us:8.2f} us/tick")
    print(f"  simulate_mujoco, whole call        {call * us:8.2f} us/tick (n_out = 1001)")
    print(f"  Pinocchio engine, control_period   {pin_wall * us:8.2f} us/tick")
    ratios = {
        "simulate_mujoco loop / mj_step": loop / step,
        "simulate_mujoco call / mj_step": call / step,
        "MuJoCo law loop / mj_step": law / step,
        "simulate_mujoco loop / MuJoCo law loop": loop / law,
        "Pinocchio sampled-data / MuJoCo law loop (aim <= 2)": pin_wall / law,
    }
    for k, r in ratios.items():
        print(f"  ratio {k:52s} {r:7.2f}")
    return ratios


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--t-final", type=float, default=10.0, help="simulated time [s]")
    ap.add_argument("--repeats", type=int, default=3, help="repeats of the MuJoCo runs")
    ap.add_argument("--pin-repeats", type=int, default=1,
                    help="repeats of the Pinocchio engine run (the slow one)")
    ap.add_argument("--robot", choices=sorted(CASES), action="append",
                    help="robot(s) to run (default: all)")
    args = ap.parse_args(argv)
    if mujoco is None:
        print("bench_mujoco: mujoco is not installed (pip install pidpbc_pin[mujoco]); skipped")
        return 0
    print(f"mujoco {mujoco.__version__}, pidpbc_pin {pp.__version__}")
    for name in args.robot or list(CASES):
        bench(name, args.t_final, args.repeats, args.pin_repeats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
