"""Cost of the MuJoCo engine (pidpbc_pin.simulation.mujoco), as ratios measured in one run.

For the inclined cart-pendulum of Sec. 6.2 (paper's gains, q(0) = (20 deg, -0.6 m)) and the
overhead crane, at a 1 kHz control rate (T = 1 ms, one RK4 physics step per tick), over
``--t-final`` seconds, each wall time the minimum over ``--repeats`` runs (the variants
alternate within each repeat):

1. **simulate_mujoco / mj_step**: one tick of :func:`simulate_mujoco` (the loop's wall time,
   ``Trajectory.wall_time``, and the whole call, over the number of ticks; the recorded
   diagnostics H_d, U... are deferred to their first access, timed apart) against one
   ``mujoco.mj_step`` alone (a Python loop of ``mj_step`` with a constant applied force,
   the floor any MuJoCo loop driven from Python pays);
2. **Pinocchio engine / MuJoCo loop**: ``pp.simulate(ctrl, q0, control_period=1e-3)``
   (the Pinocchio engine's sampled-data mode, n_out = 2) against a bare MuJoCo 1 kHz loop
   under the same torque law and update (per tick: ``ctrl.sampled_update``, ``mj_step``).
   The issue's aim is <= 2. Also the two engines' loops against each other (n_out = 1001,
   ``Trajectory.wall_time``);
3. **MuJoCo loop / mj_step**: what the torque law adds to a MuJoCo tick;
4. **the loop's own cost**: simulate_mujoco against a bare loop under a PD law that costs
   almost nothing (what the engine's bookkeeping adds per tick: measurement, held state,
   stop checks, records).

Usage::

    python benchmarks/bench_mujoco.py [--t-final 10] [--repeats 3] [--robot NAME]
"""

from __future__ import annotations

import argparse
import math
import time
import timeit
from collections.abc import Callable, Sequence

import numpy as np
from _baseline import beside

import pidpbc_pin as pp

try:
    import mujoco

    from pidpbc_pin.simulation.mujoco import MujocoPlant, simulate_mujoco
except ImportError:  # pragma: no cover - reported by main()
    mujoco = None

T = 1e-3
#: aim of the Pinocchio sampled-data run over the bare MuJoCo loop under the same law (2.)
AIM_SAMPLED = 2.0
CASES = {
    pp.SEC_6_2.model: (
        pp.SEC_6_2.gains,
        list(pp.SEC_6_2.q0),
    ),
    "overhead_crane": (
        pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07),
        [0.3, -0.2, -0.5, 0.4],
    ),
}


def mj_step_loop(plant: MujocoPlant, ticks: int) -> None:
    """ticks calls of mj_step with a constant applied force: the floor of a MuJoCo loop."""
    m, d = plant.model, plant.data
    plant.reset(np.full(plant.robot.n, 0.1))
    plant.set_torque(np.full(plant.robot.m, 0.1))
    for _ in range(ticks):
        mujoco.mj_step(m, d)


def mujoco_law_loop(plant: MujocoPlant, ctrl: pp.PIDPBC, q0: np.ndarray, ticks: int) -> None:
    """A bare 1 kHz MuJoCo loop under the PID-PBC: per tick the controller's own
    ``sampled_update`` (Tustin on z1, the torque at the new z1), then ``mj_step``."""
    m, d = plant.model, plant.data
    qi, di, act = plant.qpos_index, plant.dof_index, plant.actuated_dof
    plant.reset(q0)
    xi = ctrl.initial_state(q0, np.zeros(plant.robot.n))
    memory = None
    for _ in range(ticks):
        tau, xi, memory = ctrl.sampled_update(d.qpos[qi], d.qvel[di], xi, T, memory)
        d.qfrc_applied[act] = tau
        mujoco.mj_step(m, d)


class PD:
    """A static PD law on the actuated coordinates: a controller that costs almost nothing,
    to measure what the loop itself adds per tick."""

    def __init__(self, robot: pp.Robot) -> None:
        self.robot, self.q_star, self.state_size = robot, np.zeros(robot.n), 0
        self._zero = np.zeros(0)

    def initial_state(self, q0, v0):
        return self._zero

    def control(self, q, v, xi):
        s = self.robot.s
        return -2.0 * q[s:] - 1.0 * v[s:], self._zero


def pd_loop(plant: MujocoPlant, pd: PD, q0: np.ndarray, ticks: int) -> None:
    """The bare MuJoCo loop under the PD law."""
    m, d = plant.model, plant.data
    qi, di, act = plant.qpos_index, plant.dof_index, plant.actuated_dof
    plant.reset(q0)
    for _ in range(ticks):
        d.qfrc_applied[act] = pd.control(d.qpos[qi], d.qvel[di], pd._zero)[0]
        mujoco.mj_step(m, d)


def _interleaved(
    runs: dict[str, Callable[[], object]], repeats: int
) -> dict[str, tuple[float, object]]:
    """Best wall time [s] and result of each run; the runs alternate within every repeat, so
    a change of the machine's load touches them all alike."""
    best: dict[str, tuple[float, object]] = {k: (math.inf, None) for k in runs}
    for _ in range(repeats):
        for k, fn in runs.items():
            t0 = time.perf_counter()
            res = fn()
            wall = time.perf_counter() - t0
            if wall < best[k][0]:
                best[k] = (wall, res)
    return best


def bench(name: str, t_final: float, repeats: int) -> dict[str, float]:
    gains, q0 = CASES[name]
    q0 = np.asarray(q0, dtype=float)
    robot = pp.load_model(name)
    ctrl = pp.PIDPBC(robot, gains, np.zeros(robot.n))
    pd = PD(robot)
    plant = MujocoPlant(robot, timestep=T)
    ticks = round(t_final / T)
    kw = {"t_final": t_final}
    sampled = pp.Feedback(control_period=T)
    best = _interleaved(
        {
            "step": lambda: mj_step_loop(plant, ticks),
            "law": lambda: mujoco_law_loop(plant, ctrl, q0, ticks),
            "mujoco": lambda: simulate_mujoco(
                ctrl, q0, control_period=T, solver=pp.Solver(n_out=1001), **kw
            ),
            "pinocchio": lambda: pp.simulate(
                ctrl, q0, solver=pp.Solver(n_out=2), feedback=sampled, **kw
            ),
            "pinocchio_1001": lambda: pp.simulate(
                ctrl, q0, solver=pp.Solver(n_out=1001), feedback=sampled, **kw
            ),
            "pd_bare": lambda: pd_loop(plant, pd, q0, ticks),
            "pd_mujoco": lambda: simulate_mujoco(
                pd, q0, control_period=T, solver=pp.Solver(n_out=1001), **kw
            ),
        },
        repeats,
    )
    wall = {k: v[0] for k, v in best.items()}
    traj, ref = best["mujoco"][1], best["pinocchio"][1]
    assert traj.success and ref.success  # type: ignore[union-attr]
    loop = traj.wall_time  # type: ignore[union-attr]
    t0 = time.perf_counter()
    _ = traj.H_d  # type: ignore[union-attr]  # the deferred diagnostics, on first access
    diag = time.perf_counter() - t0
    pin_loop = best["pinocchio_1001"][1].wall_time  # type: ignore[union-attr]
    pd_loop_wall = best["pd_mujoco"][1].wall_time  # type: ignore[union-attr]
    q, v = q0, np.full(robot.n, 0.1)
    z1 = ctrl.initial_integrator(q0)
    one = min(timeit.repeat(lambda: ctrl.evaluate(q, v, z1), number=2000, repeat=5)) / 2000
    upd = (
        min(timeit.repeat(lambda: ctrl.sampled_update(q, v, z1, T, z1), number=2000, repeat=5))
        / 2000
    )
    us = 1e6 / ticks
    print(f"\n{name} (n = {robot.n}), {t_final:g} s at 1 kHz, {ticks} ticks, RK4 h = T")
    rows = [
        ("one ctrl.evaluate (tau and y_d)", one * 1e6, "us"),
        ("one ctrl.sampled_update", upd * 1e6, "us"),
        ("mj_step alone", wall["step"] * us, "us/tick"),
        ("MuJoCo loop under the torque law", wall["law"] * us, "us/tick"),
        ("simulate_mujoco, loop", loop * us, "us/tick"),
        ("simulate_mujoco, whole call", wall["mujoco"] * us, "us/tick (n_out = 1001)"),
        ("its diagnostics on first access", diag * us, "us/tick (H_d, U... x 1001)"),
        ("Pinocchio engine, whole call", wall["pinocchio"] * us, "us/tick (n_out = 2)"),
        ("Pinocchio engine, loop", pin_loop * us, "us/tick (n_out = 1001)"),
        ("bare MuJoCo loop under a PD law", wall["pd_bare"] * us, "us/tick"),
        ("simulate_mujoco loop, PD law", pd_loop_wall * us, "us/tick"),
    ]
    for label, value, unit in rows:
        print(f"  {label:34s} {value:8.2f} {unit}")
    ratios = {
        "simulate_mujoco loop / mj_step": loop / wall["step"],
        "simulate_mujoco call / mj_step": wall["mujoco"] / wall["step"],
        "MuJoCo law loop / mj_step": wall["law"] / wall["step"],
        "simulate_mujoco loop / MuJoCo law loop": loop / wall["law"],
        "simulate_mujoco loop / bare loop, PD law": pd_loop_wall / wall["pd_bare"],
        "Pinocchio engine loop / simulate_mujoco loop": pin_loop / loop,
        f"Pinocchio sampled-data / MuJoCo law loop (aim <= {AIM_SAMPLED:g})": wall["pinocchio"]
        / wall["law"],
    }
    for k, r in ratios.items():
        print(f"  ratio {k:52s} {r:7.2f}")
    beside("sampled", f"{wall['pinocchio'] / wall['law']:.2f} ({name})")
    return ratios


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--t-final", type=float, default=10.0, help="simulated time [s]")
    ap.add_argument("--repeats", type=int, default=3, help="repeats of the MuJoCo runs")
    ap.add_argument(
        "--robot", choices=sorted(CASES), action="append", help="robot(s) to run (default: all)"
    )
    args = ap.parse_args(argv)
    if mujoco is None:
        print("bench_mujoco: mujoco is not installed (pip install pidpbc_pin[mujoco]); skipped")
        return 0
    print(f"mujoco {mujoco.__version__}, pidpbc_pin {pp.__version__}")
    for name in args.robot or list(CASES):
        bench(name, args.t_final, args.repeats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
