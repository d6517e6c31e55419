"""The fused fields at many states (``field.many``) and the dense output that uses them.

``PIDPBC.model_field()`` and ``LQR.model_field()`` carry ``field.many(X)``: the field at the
rows of X, each Pinocchio function mapped over the rows and the kernel run over them in
one compiled call. The engine's fused vector field has ``rhs.many(ts, X)`` on top of it, and
``LeanDOP853`` evaluates the three extra stages of the dense output of every step it holds
with it, at the flush. Checked here: ``many`` against the field called row after row (the
same bits, the same flags, the same det K left for the stop condition) on every model the
fields serve; rows the field flags (a singular gain, a non-finite state) redone by the
engine's checked field, which names the cause, each evaluation counted once; a field
without ``many`` evaluated row by row; whole recorded runs with the stages made together
against runs that make them in each step (the same steps, nfev, states and samples, bit
for bit), the extra stages made only at the flushes.
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import _kernels
from pidpbc_pin.errors import GainError
from pidpbc_pin.simulation import closed_loop, options
from pidpbc_pin.simulation.dop853 import LeanDOP853
from pidpbc_pin.simulation.engine import simulate

pytestmark = pytest.mark.skipif(
    _kernels.closed_loop_field_many_compiled is None, reason="Numba is not installed"
)

#: the bundled models without springs or continuous joints (where the fields serve)
FUSED = ["cart_pendulum_incline", "cart_pole", "overhead_crane", "spherical_pendulum_puck"]
CRANE_GAINS = pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07)


def _pidpbc(name):
    if name == "cart_pendulum_incline":
        return pp.SEC_6_2.controller()
    robot = pp.load_model(name)
    return pp.PIDPBC(robot, CRANE_GAINS, np.zeros(robot.n), check_class=False)


def _lqr(name):
    robot = pp.load_model(name)
    q_star = np.zeros(robot.n)
    q_star[robot.s :] = 0.2
    return pp.LQR(robot, q_star)


CONTROLLERS = [(kind, name) for kind in ("pidpbc", "lqr") for name in FUSED]


def _controller(kind, name):
    return _pidpbc(name) if kind == "pidpbc" else _lqr(name)


def _states(ctrl, rows, seed):
    """Random closed-loop states (rows, 2n + state size) near the set point."""
    rng = np.random.default_rng(seed)
    n, k = ctrl.robot.n, ctrl.state_size
    X = np.empty((rows, 2 * n + k))
    X[:, :n] = ctrl.q_star + rng.uniform(-0.4, 0.4, (rows, n))
    X[:, n : 2 * n] = rng.normal(0.0, 0.5, (rows, n))
    X[:, 2 * n :] = rng.normal(0.0, 0.2, (rows, k))
    return X


def _loop(ctrl, q0, **changes):
    kw = {
        k: p.default
        for k, p in inspect.signature(simulate).parameters.items()
        if k not in ("ctrl", "q0", "v0", "t_final", "setpoints")
    }
    kw.update(changes)
    return closed_loop.ClosedLoop(options.make_options(ctrl, q0, None, 2.0, (), kw))


def _singular_pendulum_angle(ctrl):
    """A root in q_u of det K(q_u) of the inclined cart-pendulum."""
    from scipy.optimize import brentq

    def det(qu):
        return ctrl.det_gain(np.array([qu, 0.0]))

    grid = np.linspace(-math.pi, math.pi, 721)
    vals = [det(qu) for qu in grid]
    i = next(j for j in range(len(grid) - 1) if vals[j] * vals[j + 1] < 0)
    return brentq(det, grid[i], grid[i + 1], xtol=1e-15)


@pytest.mark.parametrize(("kind", "name"), CONTROLLERS)
def test_many_is_the_field_row_after_row(kind, name):
    ctrl = _controller(kind, name)
    field = ctrl.model_field()
    assert field is not None and callable(field.many)
    X = _states(ctrl, 37, seed=len(name))
    out, ok = field.many(X)
    assert out.shape == X.shape and ok.shape == (37,) and ok.dtype == np.bool_
    for j, x in enumerate(X):
        dx, good = field(x)
        assert dx.tobytes() == out[j].tobytes(), (kind, name, j)
        assert good == ok[j], (kind, name, j)
    assert ok.all()
    if kind == "pidpbc":  # det K of the last row is left for the stop condition
        n, m = ctrl.robot.n, ctrl.robot.m
        field.many(X)
        q, v, z = X[-1, :n].copy(), X[-1, n : 2 * n].copy(), X[-1, 2 * n :].copy()
        assert ctrl.stop_margin(q, v, z) == ctrl.evaluate(q, v, z)[2]
        assert X.shape[1] == 2 * n + m


def test_many_flags_the_rows_the_field_flags():
    ctrl = _pidpbc("cart_pendulum_incline")
    field = ctrl.model_field()
    X = _states(ctrl, 6, seed=3)
    X[2, 0] = _singular_pendulum_angle(ctrl)
    X[4, 3] = np.nan
    out, ok = field.many(X)
    assert ok.tolist() == [True, True, False, True, False, True]
    for j, x in enumerate(X):
        dx, good = field(x)
        assert good == ok[j] and np.array_equal(dx, out[j], equal_nan=True), j


def test_the_engine_redoes_the_flagged_rows_by_its_checked_field():
    ctrl = _pidpbc("cart_pendulum_incline")
    loop = _loop(ctrl, np.array([0.35, -0.6]))
    assert loop.fused
    rhs = loop.continuous_rhs()
    X = np.array([loop.initial_state() for _ in range(5)])
    X[:, 0] += np.linspace(-0.1, 0.1, 5)
    X[3, 0] = _singular_pendulum_angle(ctrl)
    ts = np.linspace(0.0, 0.4, 5)
    got = rhs.many(ts, X)
    assert loop.monitor.nfev == 5  # four by the field, one by the checked field
    assert np.all(np.isnan(got[3])) and loop.monitor.bad_status == "singular_gain"
    assert "K(q_u) is singular" in loop.monitor.bad_what
    for j in (0, 1, 2, 4):
        assert np.array_equal(got[j], loop.rhs(float(ts[j]), X[j])), j


class _FieldWithoutMany(pp.PIDPBC):
    """The paper's controller whose fused field refuses q_a > 0 and has no ``many``."""

    def model_field(self):
        inner = super().model_field()

        def field(x):
            if x[1] > 0.0:
                raise GainError("this field is not defined for q_a > 0")
            return inner(x)

        return field


def test_a_field_without_many_is_evaluated_row_by_row():
    base = _pidpbc("cart_pendulum_incline")
    ctrl = _FieldWithoutMany(base.robot, base.gains, base.q_star)
    loop = _loop(ctrl, np.array([0.35, -0.6]))
    rhs = loop.continuous_rhs()
    X = np.array([loop.initial_state() for _ in range(4)])
    X[:, 1] = [-0.3, 0.2, -0.1, 0.4]  # two rows the field refuses: the checked field
    got = rhs.many(np.zeros(4), X)
    for j in range(4):
        assert np.array_equal(got[j], loop.rhs(0.0, X[j])), j
    assert np.all(np.isfinite(got))


def _run(ctrl, q0, setpoints):
    return pp.simulate(ctrl, q0, t_final=4.0, setpoints=setpoints, n_out=801, rtol=1e-9, atol=1e-11)


@pytest.mark.parametrize(("kind", "name"), CONTROLLERS)
def test_a_run_with_the_stages_made_together_is_the_run_making_them_each_step(
    kind, name, monkeypatch
):
    ctrl = _controller(kind, name)
    n = ctrl.robot.n
    q0 = ctrl.q_star + 0.15
    if name == "cart_pendulum_incline":
        q0 = np.array([0.35, -0.6])
    target = ctrl.q_star.copy()
    target[ctrl.robot.s :] -= 0.1
    setpoints = [(2.0, target)]
    held, each = [0], [0]
    original_held, original_each = LeanDOP853._extra_held, LeanDOP853._extra_stages

    def count_held(self, P, S):
        held[0] += len(P)
        original_held(self, P, S)

    def count_each(self):
        each[0] += 1
        original_each(self)

    monkeypatch.setattr(LeanDOP853, "_extra_held", count_held)
    monkeypatch.setattr(LeanDOP853, "_extra_stages", count_each)
    together = _run(ctrl, q0, setpoints)
    assert held[0] > 0 and each[0] == 0, (held, each)  # at the flushes only
    steps_held = held[0]
    plain = closed_loop.ClosedLoop.continuous_rhs
    # the same vector field without `many`: the stages in each step
    monkeypatch.setattr(
        closed_loop.ClosedLoop,
        "continuous_rhs",
        lambda self: (lambda f: lambda t, x: f(t, x))(plain(self)),
    )
    apart = _run(ctrl, q0, setpoints)
    assert each[0] == steps_held, (each, steps_held)  # the same steps hold samples
    assert together.success and apart.success
    assert together.nfev == apart.nfev, (together.nfev, apart.nfev)
    for key in ("t", "q", "v", "xi"):
        a, b = getattr(together, key), getattr(apart, key)
        assert a.tobytes() == b.tobytes(), (kind, name, key)
    assert together.q.shape == (802, n)  # 801 samples, the switch at 2 s on both sides
