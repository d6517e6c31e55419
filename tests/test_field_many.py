"""The fused fields at many states (``field.many``) and the dense output that uses them.

``PIDPBC.model_field()`` and ``LQR.model_field()`` carry ``field.many(X)``: the field at the
rows of X, each Pinocchio function mapped over the rows and the kernel run over them in
one compiled call. The engine's fused vector field has ``rhs.many(ts, X)`` on top of it, and
``Dop853`` evaluates the three extra stages of the dense output of every step it holds
with it, at the flush. Checked here: ``many`` against the field called row after row (to
``RTOL``, the same flags, the same det K left for the stop condition) on every model the
fields serve, for the PID-PBC and the LQR; whole recorded runs with the stages made
together against runs that make them in each step (the same steps, nfev, states and
samples, bit for bit), the extra stages made only at the flushes. The rows the field flags
(redone by the engine's checked field) and a field without ``many`` are checked in
tests/test_fused_field.py.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin.simulation import closed_loop
from pidpbc_pin.simulation.dop853 import Dop853

#: |many - field|_inf / max(|field|_inf, 1): the same compiled law row after row (the law's
#: numbers against the oracle and pin.aba are tested in test_law.py)
RTOL = 1e-12
#: the bundled models without springs or continuous joints (where the fields serve)
FUSED = ["cart_pendulum_incline", "cart_pole", "overhead_crane", "spherical_pendulum_puck"]
CRANE_GAINS = pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07)


def _pidpbc(name):
    if name == "cart_pendulum_incline":
        return pp.SEC_6_2.controller()
    robot = pp.load_model(name)
    # the crane's gains on every model: the field's arithmetic is tested, not stability
    # (on the pendulums they fail A7: the GainWarning is expected, and kept quiet)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pp.GainWarning)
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
        scale = max(float(np.abs(dx).max()), 1.0)
        assert float(np.abs(dx - out[j]).max()) <= RTOL * scale, (kind, name, j)
        assert good == ok[j], (kind, name, j)
    assert ok.all()
    if kind == "pidpbc":  # det K of the last row is left for the stop condition
        n, m = ctrl.robot.n, ctrl.robot.m
        field.many(X)
        q, v, z = X[-1, :n].copy(), X[-1, n : 2 * n].copy(), X[-1, 2 * n :].copy()
        assert ctrl.stop_margin(q, v, z) == ctrl.evaluate(q, v, z)[2]
        assert X.shape[1] == 2 * n + m


def _run(ctrl, q0, setpoints):
    return pp.simulate(
        ctrl,
        q0,
        t_final=4.0,
        setpoints=setpoints,
        solver=pp.Solver(n_out=801, rtol=1e-9, atol=1e-11),
    )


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
    original_held, original_each = Dop853._extra_held, Dop853._extra_stages

    def count_held(self, P, S):
        held[0] += len(P)
        original_held(self, P, S)

    def count_each(self):
        each[0] += 1
        original_each(self)

    monkeypatch.setattr(Dop853, "_extra_held", count_held)
    monkeypatch.setattr(Dop853, "_extra_stages", count_each)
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
