"""The stop margin det K(q_u) inside a step comes from the control law's own kernel.

The engine locates the stop event (det K(q_u) falling to ``det_threshold`` of its initial
value) by Brent's method on the dense output of the step where it changes sign; those
evaluations take det K from the law the simulation already built (one compiled kernel
call) rather than from :meth:`PIDPBC.det_gain` (NumPy, about ten times the cost). Both
must be the same number up to rounding, and the stops the same.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

import pidpbc_pin as pp

PAPER_GAINS = pp.SEC_6_2.gains
#: det K from the kernel against det K from NumPy (two evaluation orders of eq. (15) [bark0])
DET_RTOL = 1e-12


@pytest.fixture(scope="module")
def robot():
    return pp.load_model("cart_pendulum_incline")


@pytest.fixture(scope="module")
def ctrl(robot):
    c = pp.PIDPBC(robot, PAPER_GAINS, np.zeros(2), cancel_potential=False)
    pp.simulate(c, [0.2, -0.6], t_final=0.05, solver=pp.Solver(n_out=2))  # builds the law
    return c


def _states(rng, k):
    q = np.column_stack([rng.uniform(-0.35, 0.87, k), rng.uniform(-1, 1, k)])
    v = rng.normal(0.0, 2.0, (k, 2))
    z1 = rng.normal(0.0, 1.0, (k, 1))
    return q, v, z1


def test_law_margin_equals_det_gain(ctrl):
    rng = np.random.default_rng(3)
    for q, v, z1 in zip(*_states(rng, 64), strict=True):
        fast = ctrl._stop_margin_from_law(q, v, z1)
        assert fast is not None
        ref = ctrl.det_gain(q)
        assert abs(fast - ref) <= DET_RTOL * max(abs(ref), 1.0), (q, fast, ref)
        assert ctrl.stop_margin(q, v, z1) == fast  # and it is what the engine sees


def test_inside_a_step_det_gain_is_not_called(ctrl, monkeypatch):
    calls = []
    monkeypatch.setattr(pp.PIDPBC, "det_gain", lambda self, q: calls.append(q) or 1.0)
    q, v, z1 = (a[0] for a in _states(np.random.default_rng(4), 1))
    assert ctrl.stop_margin(q + 1e-3, v, z1) != 1.0 and not calls


def test_where_the_law_does_not_apply_det_gain_answers(robot, ctrl):
    q_sing = brentq(lambda x: ctrl.det_gain(np.array([x, 0.0])), -0.5, 0.0)
    qs = np.array([q_sing, 0.0])
    # singular K: the law raises, the margin is det K itself (about 0), no exception
    assert ctrl._stop_margin_from_law(qs, np.zeros(2), np.zeros(1)) is None
    assert abs(ctrl.stop_margin(qs, np.zeros(2), np.zeros(1))) < 1e-9
    # arguments the law does not take (lists, wrong sizes): det_gain checks them
    assert ctrl._stop_margin_from_law([0.1, 0.0], [0.0, 0.0], [0.0]) is None
    assert ctrl._stop_margin_from_law(np.zeros(2), np.zeros(2), np.zeros(2)) is None
    assert ctrl.stop_margin([0.1, 0.0], [0.0, 0.0], [0.0]) == ctrl.det_gain([0.1, 0.0])
    # the static form's law is the generic control(): det_gain
    static = ctrl.with_form("static")
    pp.simulate(static, [0.2, -0.6], t_final=0.05, solver=pp.Solver(n_out=2))
    assert static._stop_margin_from_law(np.array([0.1, 0.0]), np.zeros(2), np.zeros(0)) is None
    # a fresh controller (no law built yet)
    fresh = pp.PIDPBC(robot, PAPER_GAINS, np.zeros(2), cancel_potential=False)
    assert fresh._stop_margin_from_law(np.array([0.1, 0.0]), np.zeros(2), np.zeros(1)) is None


def test_singular_stops_where_det_K_is_the_threshold(robot):
    """Runs of the benchmark grid that stop as singular_gain stop at det K / det K(0) =
    1e-3 as before (the event located with the law's det K)."""
    c = pp.PIDPBC(robot, PAPER_GAINS.replace(ke=5.0), np.zeros(2), cancel_potential=False)
    c_ref = pp.PIDPBC(robot, PAPER_GAINS.replace(ke=5.0), np.zeros(2), cancel_potential=False)
    for q0 in ([0.6, 0.5], [-0.35, -1.0], [0.87, 1.0]):
        tr = pp.simulate(c, q0, t_final=3.0, solver=pp.Solver(n_out=2))
        assert tr.status == "singular_gain", tr.message
        ratio = abs(tr.det_K[-1] / tr.det_K[0])
        assert abs(ratio - 1e-3) <= 1e-9, (q0, ratio)
        # located with NumPy's det K instead: the same stop to rounding
        c_ref.__dict__["_stop_margin_from_law"] = lambda q, v, xi: None
        ref = pp.simulate(c_ref, q0, t_final=3.0, solver=pp.Solver(n_out=2))
        assert ref.status == tr.status and ref.nfev == tr.nfev
        assert abs(ref.t_end - tr.t_end) <= 1e-12 * max(1.0, tr.t_end), (ref.t_end, tr.t_end)
