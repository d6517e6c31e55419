"""The PID-PBC in a robot's control loop: measure, compute, hold, one tick at a time.

``ctrl.discrete(dt)`` is the controller of Romero, Donaire, Ortega (2018) as a stateful
stepper: at each tick of a period dt the loop reads (q, qdot) from the robot, calls
``stepper.step(q, v)`` and applies the torque until the next tick. Here the "robot" is a
plant simulated step by step, as a hardware loop would see it:

- ``pinocchio`` (default): the robot's own dynamics (``robot.forward_dynamics``, i.e.
  ``pin.aba``), integrated with a fixed-step fourth-order Runge-Kutta rule, 10 steps per tick;
- ``mujoco``: the same URDF in MuJoCo (``pidpbc_pin.simulation.mujoco.MujocoPlant``, the
  ``mujoco`` extra), stepped by MuJoCo itself.

The scenario is Sec. 6.2 of the paper, on the inclined cart-pendulum with its gains:
q(0) = (20 deg, -0.6 m), q_a* = 0 m, then -0.3 m from 5 s on, at 100 Hz with the cart's
force limited to +-6 N (the anti-windup of the stepper acts while it saturates).

Usage::

    python examples/hardware_loop.py [--plant pinocchio|mujoco] [--t-final 10]
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

import pidpbc_pin as pp

DT = 0.01  #: control period [s]
SUBSTEPS = 10  #: plant steps per control period
TORQUE_LIMIT = 6.0  #: cart force limit [N]
GAINS = pp.SEC_6_2.gains  # Sec. 6.2


class PinocchioPlant:
    """The robot's Pinocchio dynamics, integrated with a fixed step h [s] (classic RK4)."""

    def __init__(self, robot: Any, h: float) -> None:
        self.robot, self.h = robot, h
        self.q, self.v = np.zeros(robot.n), np.zeros(robot.n)

    def reset(self, q: Any, v: Any = None) -> None:
        self.q = np.array(q, dtype=float)
        self.v = np.zeros(self.robot.n) if v is None else np.array(v, dtype=float)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.q.copy(), self.v.copy()

    def step(self, tau: np.ndarray, dt: float) -> None:
        """Advance dt [s] with tau held (zero-order hold)."""
        fd = self.robot.forward_dynamics
        h, q, v = self.h, self.q, self.v
        for _ in range(round(dt / h)):
            a1 = fd(q, v, tau)
            a2 = fd(q + 0.5 * h * v, v + 0.5 * h * a1, tau)
            a3 = fd(q + 0.5 * h * (v + 0.5 * h * a1), v + 0.5 * h * a2, tau)
            a4 = fd(q + h * (v + 0.5 * h * a2), v + h * a3, tau)
            q = q + h * v + h * h / 6.0 * (a1 + a2 + a3)
            v = v + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
        self.q, self.v = q, v


def make_plant(name: str, robot: Any) -> Any:
    if name == "pinocchio":
        return PinocchioPlant(robot, DT / SUBSTEPS)
    try:
        from pidpbc_pin.simulation.mujoco import MujocoPlant
    except ImportError as exc:
        raise SystemExit(
            f"the MuJoCo plant is not available ({exc}); pip install 'pidpbc_pin[mujoco]'"
        ) from exc
    return MujocoPlant(robot, DT / SUBSTEPS)


def run(plant_name: str = "pinocchio", t_final: float = 10.0) -> dict[str, Any]:
    """The loop; returns the final error, the peak torque and the stepper's median cost per
    tick (the first tick also loads the compiled kernels)."""
    robot = pp.load_model("cart_pendulum_incline")
    ctrl = pp.PIDPBC(robot, GAINS, [0.0, 0.0])
    stepper = ctrl.discrete(DT, torque_limits=TORQUE_LIMIT)
    plant = make_plant(plant_name, robot)
    q0 = np.array([math.radians(20.0), -0.6])
    plant.reset(q0)
    stepper.reset(q0)
    peak, saturated, busy = 0.0, 0, []
    for k in range(round(t_final / DT)):
        if k == round(5.0 / DT):
            stepper.set_q_star([0.0, -0.3])  # outside the timed part of the tick
        q, v = plant.state()  # measure
        t0 = time.perf_counter()
        tau = stepper.step(q, v)  # compute
        busy.append(time.perf_counter() - t0)
        plant.step(tau, DT)  # hold until the next tick
        peak = max(peak, float(np.max(np.abs(tau))))
        saturated += stepper.saturated
    q, _ = plant.state()
    return {
        "error": q - stepper.q_star,
        "peak": peak,
        "saturated": saturated,
        "ticks": stepper.ticks,
        "us_per_tick": 1e6 * float(np.median(busy)),
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--plant", choices=("pinocchio", "mujoco"), default="pinocchio")
    ap.add_argument("--t-final", type=float, default=10.0, help="duration [s] (10)")
    args = ap.parse_args(argv)
    res = run(args.plant, args.t_final)
    print(
        f"plant {args.plant}: {res['ticks']} ticks of {DT * 1e3:g} ms; "
        f"final error (pendulum, cart) = {np.array2string(res['error'], precision=3)}; "
        f"peak |tau| = {res['peak']:.3f} N (limit {TORQUE_LIMIT:g} N, "
        f"{res['saturated']} ticks saturated); "
        f"stepper {res['us_per_tick']:.1f} us a tick (median)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
