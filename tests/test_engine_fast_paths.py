"""The engine's fast paths give the numbers of its general paths, to ``RTOL``.

The continuous vector field (``ClosedLoop.continuous_rhs``) against ``ClosedLoop.rhs``, the
sampled-data RK4 step under the held force against the step over the general vector field,
and the block recording of the samples of a step against recording a subset of them (the
PID-PBC's sampled tick against the oracle: test_law.py). On the
inclined cart-pendulum (a permuted coordinate order) and the overhead crane, with the
Sec. 6.2 gains of Romero et al. 2018 on the former.
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin.simulation import closed_loop, options, sampled
from pidpbc_pin.simulation.engine import simulate

PAPER_GAINS = pp.Gains(ke=5.0, ka=50.0, ku=-500.0, KP=1.0, KI=2.0, KD=0.1)
CRANE_GAINS = pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07)
Q0 = np.array([math.radians(20.0), -0.6])
#: |fast - general|_inf / max(|general|_inf, 1): the same Pinocchio calls, the arithmetic
#: written twice (compiled, NumPy)
RTOL = 1e-12


def _close(a, b):
    return float(np.abs(a - b).max()) <= RTOL * max(float(np.abs(b).max()), 1.0)


def _loop(ctrl, q0, **changes):
    """A ClosedLoop with simulate's defaults and ``changes``."""
    kw = {
        k: p.default
        for k, p in inspect.signature(simulate).parameters.items()
        if k not in ("ctrl", "q0", "v0", "t_final", "setpoints", "deprecated")
    }
    kw.update(changes)
    return closed_loop.ClosedLoop(options.make_options(ctrl, q0, None, 1.0, (), kw))


@pytest.fixture(scope="module", params=["cart_pendulum_incline", "overhead_crane"])
def case(request):
    robot = pp.load_model(request.param)
    if request.param == "cart_pendulum_incline":
        return pp.PIDPBC(robot, PAPER_GAINS, np.zeros(2)), Q0
    return pp.PIDPBC(robot, CRANE_GAINS, np.zeros(4)), np.array([0.3, -0.2, -0.5, 0.4])


def _states(loop, rng, count=20):
    x0 = loop.initial_state()
    n = loop.n
    out = []
    for _ in range(count):
        x = x0.copy()
        x[: 2 * n] += rng.normal(0.0, 0.1, 2 * n)
        out.append(x)
    return out


def test_continuous_vector_field_is_the_general_one(case):
    ctrl, q0 = case
    loop = _loop(ctrl, q0)
    fast = loop.continuous_rhs()
    assert fast != loop.rhs  # the closure applies here
    for x in _states(loop, np.random.default_rng(0)):
        a, b = fast(0.0, x), loop.rhs(0.0, x)
        assert _close(a, b), (ctrl.robot.name, a - b)
    assert loop.monitor.nfev == 40


def test_continuous_vector_field_names_a_non_finite_state_as_the_general_one(case):
    ctrl, q0 = case
    loop = _loop(ctrl, q0)
    x = loop.initial_state()
    x[0] = np.nan
    out = loop.continuous_rhs()(0.0, x)
    assert np.all(np.isnan(out))
    assert loop.monitor.bad_what == "the integrator's trial state"
    assert loop.monitor.nfev == 1  # counted once, by the general vector field


@pytest.mark.parametrize("plant", [{}, {"physics": pp.Physics(disturbance=[0.3])}])
def test_sampled_step_is_the_general_step(case, plant):
    ctrl, q0 = case
    m = ctrl.robot.m
    if "physics" in plant:
        plant = {"physics": pp.Physics(disturbance=np.full(m, 0.3))}
    loop = _loop(ctrl, q0, feedback=pp.Feedback(control_period=1e-3), **plant)
    stepper = sampled._FixedStep(loop, None)
    tau = np.linspace(-2.0, 2.0, m)
    loop.held_tau = tau
    stepper.hold(tau)
    assert stepper.fast is not None
    for x in _states(loop, np.random.default_rng(1)):
        for h in (1e-3, 3.7e-4):
            (a, big), (b, _) = stepper.fast(0.0, x, h), stepper.general(0.0, x, h)
            assert _close(a, b), (ctrl.robot.name, a - b)
            assert big == float(np.abs(a[: 2 * loop.n]).max())


def test_sampled_step_keeps_the_general_path_with_damping_or_a_time_varying_disturbance(case):
    ctrl, q0 = case
    m = ctrl.robot.m
    loop = _loop(
        ctrl,
        q0,
        feedback=pp.Feedback(control_period=1e-3),
        physics=pp.Physics(disturbance=lambda t: np.full(m, t)),
    )
    stepper = sampled._FixedStep(loop, None)
    stepper.hold(np.zeros(m))
    assert stepper.fast is None


def test_samples_of_a_step_recorded_as_a_block_do_not_depend_on_the_others():
    robot = pp.load_model("cart_pendulum_incline")
    ctrl = pp.PIDPBC(robot, PAPER_GAINS, np.zeros(2))
    grid = np.linspace(0.0, 4.0, 801)
    full = pp.simulate(ctrl, Q0, t_final=4.0, solver=pp.Solver(t_eval=grid))
    some = pp.simulate(ctrl, Q0, t_final=4.0, solver=pp.Solver(t_eval=grid[::7]))
    rows = np.searchsorted(full.t, some.t)  # the run's end is recorded in both
    assert np.array_equal(full.t[rows], some.t) and len(some.t) > 100
    assert np.array_equal(full.q[rows], some.q) and np.array_equal(full.v[rows], some.v)
    assert np.array_equal(full.z1[rows], some.z1)
