"""The fused closed-loop vector field (``PIDPBC.model_field``) and its acceleration.

The fused field (:func:`pidpbc_pin.law.field`) computes qdd = M^-1 (G tau - C qdot - grad V)
from the M, C and grad V the torque law already holds, instead of a second pass over the
dynamics with ``pin.aba``; its numbers against the oracle and ``pin.aba`` are checked in
``test_law.py``. Checked here, the engine's use of it: its fast vector field against its
checked one (to ``ACC_RTOL``) with every controller of a set-point schedule; the checked
fallback where det K(q_u) vanishes or the controller's field raises; and the whole run
against the run over ``pin.aba``.
"""

from __future__ import annotations

import inspect
import math
import pickle
import warnings

import numpy as np
import pinocchio as pin
import pytest

import pidpbc_pin as pp
from pidpbc_pin import models
from pidpbc_pin.errors import GainError
from pidpbc_pin.simulation import closed_loop, options
from pidpbc_pin.simulation.engine import simulate

#: relative difference |qdd - qdd_aba|_inf / |qdd_aba|_inf allowed (measured: <= 9e-15)
ACC_RTOL = 1e-12
#: difference of two whole runs (DOP853, rtol 1e-9) that differ only in the rounding of
#: the acceleration (measured: 6e-15 to 5e-13 on the 2 s runs below, with the same nfev)
RUN_ATOL = 1e-10
CRANE_GAINS = pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07)
BUNDLED = sorted(models.MODELS)


def _pin_acceleration(robot, q, v, tau, springs=True):
    """qdd (paper's order) from pin.aba on the Pinocchio model, with or without the
    Robot's extra springs (the generalized force in Pinocchio's order)."""
    if springs:
        return robot.forward_dynamics(q, v, tau)
    force = np.zeros(robot.n)
    force[robot.s :] = tau
    qp = robot.configuration(q)
    vp, fp = robot.to_tangent(v), robot.to_tangent(force)
    return np.array(pin.aba(robot.model, robot.data, qp, vp, fp))[robot.velocity_index]


def _relative(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


def _controller(name):
    robot = pp.load_model(name)
    if name == "cart_pendulum_incline":
        return pp.SEC_6_2.controller()
    # the crane's gains on every model: the field's arithmetic is tested, not stability
    # (on the pendulums they fail A7: the GainWarning is expected, and kept quiet)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pp.GainWarning)
        return pp.PIDPBC(robot, CRANE_GAINS, np.zeros(robot.n), check_class=False)


def _loop(ctrl, q0, setpoints=(), **changes):
    kw = {
        k: p.default
        for k, p in inspect.signature(simulate).parameters.items()
        if k not in ("ctrl", "q0", "v0", "t_final", "setpoints", "deprecated")
    }
    kw.update(changes)
    return closed_loop.ClosedLoop(options.make_options(ctrl, q0, None, 2.0, setpoints, kw))


FUSED = [n for n in BUNDLED if _controller(n).model_field() is not None]


def test_the_fused_field_serves_where_the_model_is_plain():
    # springs and a continuous joint (nq != nv) keep the general path
    assert FUSED == [
        "cart_pendulum_incline",
        "cart_pole",
        "overhead_crane",
        "spherical_pendulum_puck",
    ]


@pytest.mark.parametrize("name", FUSED)
def test_fast_field_is_the_checked_one_with_every_controller_of_a_schedule(name):
    ctrl = _controller(name)
    n = ctrl.robot.n
    q0 = np.full(n, 0.1)
    loop = _loop(ctrl, q0, setpoints=[(1.0, np.zeros(n))])
    assert loop.fused
    fast = loop.continuous_rhs()
    rng = np.random.default_rng(13)
    for seg in (0, 1):
        if seg:
            loop.switch(1, loop.initial_state())
        for _ in range(20):
            x = loop.initial_state()
            x[: 2 * n] += rng.normal(0.0, 0.1, 2 * n)
            a, b = fast(0.0, x), loop.rhs(0.0, x)
            assert _relative(a, b) <= ACC_RTOL, (name, seg, a - b)
            # the checked field's acceleration is pin.aba's under the controller's torque
            tau = loop.ctrl.torque(x[:n], x[n : 2 * n], x[2 * n :])
            ref = _pin_acceleration(ctrl.robot, x[:n], x[n : 2 * n], tau)
            assert _relative(b[n : 2 * n], ref) <= ACC_RTOL, name
            # det K is left for the stop condition, as the torque law computes it
            detK = loop.ctrl.evaluate(x[:n], x[n : 2 * n], x[2 * n :])[2]
            assert loop.ctrl.stop_margin(x[:n], x[n : 2 * n], x[2 * n :]) == detK
    assert loop.monitor.nfev == 80


def _singular_state(ctrl):
    """A state on det K(q_u) = 0 (a root in q_u of the inclined cart-pendulum's det K)."""
    from scipy.optimize import brentq

    def det(qu):
        return ctrl.det_gain(np.array([qu, 0.0]))

    grid = np.linspace(-math.pi, math.pi, 721)
    vals = [det(qu) for qu in grid]
    i = next(k for k in range(len(grid) - 1) if vals[k] * vals[k + 1] < 0)
    return brentq(det, grid[i], grid[i + 1], xtol=1e-15)


def test_a_singular_gain_is_redone_and_named_by_the_checked_field():
    ctrl = _controller("cart_pendulum_incline")
    loop = _loop(ctrl, np.array([0.35, -0.6]))
    x = loop.initial_state()
    x[0] = _singular_state(ctrl)
    out, ok = ctrl.model_field()(x)
    assert not ok
    res = loop.continuous_rhs()(0.0, x)
    assert np.all(np.isnan(res))
    assert loop.monitor.bad_status == "singular_gain"
    assert "K(q_u) is singular" in loop.monitor.bad_what
    assert loop.monitor.nfev == 1  # counted once, by the checked field


class _RaisingField(pp.PIDPBC):
    """The paper's controller whose fused field refuses states with q_a > 0."""

    def model_field(self):
        inner = super().model_field()

        def field(x):
            if x[1] > 0.0:
                raise GainError("this field is not defined for q_a > 0")
            return inner(x)

        return field


def test_a_field_that_raises_is_redone_by_the_checked_field():
    base = _controller("cart_pendulum_incline")
    ctrl = _RaisingField(base.robot, base.gains, base.q_star)
    loop = _loop(ctrl, np.array([0.35, -0.6]))
    assert loop.fused
    fast = loop.continuous_rhs()
    x = loop.initial_state()
    x[1] = 0.2
    a = fast(0.0, x)
    assert np.array_equal(a, loop.rhs(0.0, x)) and np.all(np.isfinite(a))
    assert loop.monitor.nfev == 2  # the fallback and the direct call of the checked field


def test_plants_that_are_not_the_model_keep_pin_aba():
    ctrl = _controller("cart_pendulum_incline")
    robot = ctrl.robot
    q0 = np.array([0.35, -0.6])
    assert _loop(ctrl, q0, plant=pp.Robot.from_urdf(robot.urdf_xml, actuated=["cart"])).fused
    heavier = pp.load_model("cart_pendulum_incline", pendulum_mass=0.2)
    assert not _loop(ctrl, q0, plant=heavier).fused
    assert not _loop(ctrl, q0, physics=pp.Physics(disturbance=[0.1])).fused
    assert not _loop(ctrl, q0, torque_limits=[5.0]).fused
    assert not _loop(ctrl, q0, solver=pp.Solver(record_dissipation=True)).fused
    assert not _loop(ctrl.with_form("static"), q0).fused
    assert not _loop(ctrl, q0, feedback=pp.Feedback(control_period=1e-3)).fused


@pytest.mark.parametrize("name", FUSED)
def test_the_fused_run_is_the_pin_aba_run(name, monkeypatch):
    ctrl = _controller(name)
    n = ctrl.robot.n
    q0 = np.full(n, 0.1) if name != "cart_pendulum_incline" else np.array([0.35, -0.6])
    fused = pp.simulate(ctrl, q0, t_final=2.0, solver=pp.Solver(n_out=41))
    monkeypatch.setattr(type(ctrl), "model_field", lambda self: None)
    general = pp.simulate(ctrl, q0, t_final=2.0, solver=pp.Solver(n_out=41))
    assert fused.success and general.success
    for a, b in ((fused.q, general.q), (fused.v, general.v), (fused.z1, general.z1)):
        assert np.abs(a - b).max() <= RUN_ATOL, (name, np.abs(a - b).max())


def test_a_controller_pickles_after_a_fused_run():
    ctrl = _controller("cart_pendulum_incline")
    tr = pp.simulate(ctrl, np.array([0.35, -0.6]), t_final=0.5, solver=pp.Solver(n_out=2))
    assert tr.success and "_field" in ctrl.__dict__
    back = pickle.loads(pickle.dumps(ctrl))
    assert "_field" not in back.__dict__ and back.model_field() is not None
    again = pp.simulate(back, np.array([0.35, -0.6]), t_final=0.5, solver=pp.Solver(n_out=2))
    assert np.array_equal(again.q, tr.q)


# ---------------------------------------------------------------------- the field at many states
# (the dense output's extra stages take it: tests/test_field_many.py)


def test_many_flags_the_rows_the_field_flags():
    ctrl = _controller("cart_pendulum_incline")
    field = ctrl.model_field()
    loop = _loop(ctrl, np.array([0.35, -0.6]))
    X = np.array([loop.initial_state() for _ in range(6)])
    X[:, 0] += np.linspace(-0.2, 0.2, 6)
    X[2, 0] = _singular_state(ctrl)
    X[4, 3] = np.nan
    out, ok = field.many(X)
    assert ok.tolist() == [True, True, False, True, False, True]
    for j, x in enumerate(X):
        dx, good = field(x)
        assert good == ok[j] and np.array_equal(dx, out[j], equal_nan=True), j


def test_the_engine_redoes_the_rows_the_field_flags_by_its_checked_field():
    ctrl = _controller("cart_pendulum_incline")
    loop = _loop(ctrl, np.array([0.35, -0.6]))
    assert loop.fused
    rhs = loop.continuous_rhs()
    X = np.array([loop.initial_state() for _ in range(5)])
    X[:, 0] += np.linspace(-0.1, 0.1, 5)
    X[3, 0] = _singular_state(ctrl)
    ts = np.linspace(0.0, 0.4, 5)
    got = rhs.many(ts, X)
    assert loop.monitor.nfev == 5  # four by the field, one by the checked field
    assert np.all(np.isnan(got[3])) and loop.monitor.bad_status == "singular_gain"
    assert "K(q_u) is singular" in loop.monitor.bad_what
    for j in (0, 1, 2, 4):
        assert _relative(got[j], loop.rhs(float(ts[j]), X[j])) <= ACC_RTOL, j


def test_a_field_without_many_is_evaluated_row_by_row():
    base = _controller("cart_pendulum_incline")
    ctrl = _RaisingField(base.robot, base.gains, base.q_star)  # its field has no `many`
    loop = _loop(ctrl, np.array([0.35, -0.6]))
    rhs = loop.continuous_rhs()
    X = np.array([loop.initial_state() for _ in range(4)])
    X[:, 1] = [-0.3, 0.2, -0.1, 0.4]  # two rows the field refuses: the checked field
    got = rhs.many(np.zeros(4), X)
    for j in range(4):
        assert _relative(got[j], loop.rhs(0.0, X[j])) <= ACC_RTOL, j
    assert np.all(np.isfinite(got))
