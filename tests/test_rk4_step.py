"""The sampled-data plant's RK4 step (``simulation.sampled.rk4_step``, the compiled arithmetic
of ``pidpbc_pin._kernels_numba``) against a textbook RK4 written here, to ``RTOL``.

The step takes the state in the field's order (a permutation of the caller's) and gives the
end back in the caller's: checked on a linear field x' = F x in a cyclic order of three
coordinates (not its own inverse, as the bundled models' swaps are), with an auxiliary state,
on the closed loop's own vector field against its NumPy RK4, and end to end: a sampled run of
a chain in a cyclic coordinate order on pin.aba against the run on the checked vector field
(before, the compiled step scattered its end back by the wrong permutation there: 0.48 rad
off after 0.5 s).
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin.simulation import closed_loop, options, sampled
from pidpbc_pin.simulation.engine import simulate

#: |step - oracle|_inf / max(|oracle|_inf, 1)
RTOL = 1e-13


def _oracle(f, t, x, h):
    """Classical RK4, x' = f(t, x)."""
    k1 = f(t, x)
    k2 = f(t + h / 2, x + h / 2 * k1)
    k3 = f(t + h / 2, x + h / 2 * k2)
    k4 = f(t + h, x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _close(a, b):
    return float(np.abs(a - b).max()) <= RTOL * max(float(np.abs(b).max()), 1.0)


@pytest.mark.parametrize("inv", [[0, 1, 2], [1, 2, 0], [2, 0, 1], [1, 0, 2]])
def test_step_in_a_permuted_order_is_the_textbook_step(inv):
    n, dim = 3, 7  # (q, v, one auxiliary state)
    rng = np.random.default_rng(4)
    K = rng.normal(size=(n, n))
    inv = np.array(inv)

    def f(t, x):  # paper's order: q' = v, v' = -K q - v + sin t, aux' = |v|^2
        q, v = x[:n], x[n : 2 * n]
        return np.concatenate([v, -K @ q - v + math.sin(t), [v @ v]])

    perm = np.concatenate([inv, n + inv, [2 * n]])

    def accel(t, x, q, w, out):  # the same field, the state in the permuted order
        xp = np.empty(dim)
        xp[perm] = x
        out[:] = f(t, xp)[n:][perm[n:] - n]

    step = sampled.rk4_step(n, perm, accel)
    for _ in range(5):
        x = rng.normal(size=dim)
        for h in (1e-3, 0.05):
            got, big = step(0.3, x, h)
            want = _oracle(f, 0.3, x, h)
            assert _close(got, want), got - want
            assert big == float(np.abs(got[: 2 * n]).max())


def test_step_of_the_closed_loop_is_the_textbook_step_on_its_vector_field():
    robot = pp.load_model("overhead_crane")
    gains = pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07)
    ctrl = pp.PIDPBC(robot, gains, np.zeros(4))
    kw = {
        k: p.default
        for k, p in inspect.signature(simulate).parameters.items()
        if k not in ("ctrl", "q0", "v0", "t_final", "setpoints")
        and p.kind is not inspect.Parameter.VAR_KEYWORD
    }
    kw.update(
        feedback=pp.Feedback(control_period=1e-3),
        solver=pp.Solver(record_dissipation=True),
        physics=pp.Physics(damping=True),
    )
    q0 = np.array([0.3, -0.2, -0.5, 0.4])
    loop = closed_loop.ClosedLoop(options.make_options(ctrl, q0, None, 1.0, (), kw))
    stepper = sampled._FixedStep(loop, None)
    assert stepper.fast is None  # the dissipation record takes the general field
    loop.held_tau = np.array([0.5, -1.0])
    x = loop.initial_state()
    x[: 2 * loop.n] += np.random.default_rng(2).normal(0.0, 0.1, 2 * loop.n)
    got, big = stepper.step(0.0, x, 1e-3)
    assert _close(got, _oracle(loop.rhs, 0.0, x, 1e-3))
    assert big == float(np.abs(got[: 2 * loop.n]).max())


_CHAIN = """<robot name="chain3"><link name="base"/>{links}{joints}</robot>"""
_LINK = (
    '<link name="{0}"><inertial><origin xyz="0 0 -0.25"/><mass value="1"/>'
    '<inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.01"/></inertial></link>'
)
_JOINT = (
    '<joint name="{0}" type="revolute"><parent link="{1}"/><child link="{2}"/>'
    '<origin xyz="0 0 {3}"/><axis xyz="0 1 0"/></joint>'
)


class _PD:
    """A PD law on the actuated coordinates: a controller of the engine's protocol."""

    state_size = 0

    def __init__(self, robot):
        self.robot, self.q_star = robot, np.zeros(robot.n)

    def initial_state(self, q0, v0):
        return np.zeros(0)

    def control(self, q, v, xi):
        s = self.robot.s
        return -4.0 * q[s:] - 1.0 * v[s:], np.zeros(0)


def test_sampled_run_in_a_cyclic_coordinate_order_is_the_general_run():
    """A chain whose unactuated joint comes last in the URDF: q = (j3, j1, j2), a cyclic
    order of Pinocchio's (j1, j2, j3). The run on pin.aba in Pinocchio's order equals the
    run on the checked vector field (a disturbance function of zeros takes that path)."""
    links = "".join(_LINK.format(f"l{i}") for i in (1, 2, 3))
    joints = _JOINT.format("j1", "base", "l1", 0) + _JOINT.format("j2", "l1", "l2", -0.5)
    joints += _JOINT.format("j3", "l2", "l3", -0.5)
    robot = pp.Robot.from_urdf(_CHAIN.format(links=links, joints=joints), actuated=["j1", "j2"])
    assert list(robot.velocity_index) == [2, 0, 1]
    ctrl, q0 = _PD(robot), np.array([0.3, -0.2, 0.1])
    kw = {
        "t_final": 0.5,
        "solver": pp.Solver(n_out=11),
        "feedback": pp.Feedback(control_period=1e-3),
    }
    fast = pp.simulate(ctrl, q0, **kw)
    general = pp.simulate(ctrl, q0, physics=pp.Physics(disturbance=lambda t: np.zeros(2)), **kw)
    assert fast.success and general.success
    assert np.abs(fast.q - general.q).max() <= 1e-12 * max(np.abs(general.q).max(), 1.0)
    assert np.abs(fast.v - general.v).max() <= 1e-12 * max(np.abs(general.v).max(), 1.0)
