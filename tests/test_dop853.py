"""LeanDOP853 takes scipy's DOP853 steps, bit for bit.

The error estimate of DOP853 is a difference of nearly equal stage sums: at rtol = 1e-9 a
change in the last bit of any stage moves it by about 1e-7 relative, and the step sizes and
states with it. So "the same steps as scipy" is checked as exact equality of every accepted
time, state, evaluation count and dense-output value, first on small ODEs (with rejected
steps, both directions, vector atol, max_step, a complex problem that keeps scipy's code),
then on closed loops of the engine with scipy's class swapped in (the Sec. 6.2 run of
Romero et al. 2018 with its set-point jump, the crane, a damped plant under a disturbance, the
LQR baseline, and the two stop events).
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
import scipy.integrate as si

import pidpbc_pin as pp
from pidpbc_pin.simulation import continuous
from pidpbc_pin.simulation.dop853 import LeanDOP853, LeanDop853DenseOutput

PAPER_GAINS = pp.Gains(ke=5.0, ka=50.0, ku=-500.0, KP=1.0, KI=2.0, KD=0.1)
CRANE_GAINS = pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07)
Q0 = np.array([math.radians(20.0), -0.6])
#: sample points inside a step at which both interpolants are compared
THETAS = np.array([0.0, 0.1, 1.0 / 3.0, 0.5, 0.77, 1.0])


def _forced_pendulum(t, y):
    """A damped, forced pendulum with a passive third state (nonlinear, time-varying)."""
    return np.array([y[1], -math.sin(y[0]) - 0.1 * y[1] + math.cos(1.3 * t), y[0] * y[1]])


def _van_der_pol(t, y):
    """Stiff-ish Van der Pol (mu = 8): fast phases force rejected steps; returns a list."""
    return [y[1], 8.0 * (1.0 - y[0] ** 2) * y[1] - y[0]]


def _walk(cls, fun, t0, y0, t1, **kw):
    """Every accepted step of ``cls``: times, states, step sizes, dense values, nfev."""
    s = cls(fun, t0, np.array(y0), t1, **kw)
    ts, ys, dense = [s.t], [s.y.copy()], []
    while s.status == "running":
        assert s.step() is None
        ts.append(s.t)
        ys.append(s.y.copy())
        sol = s.dense_output()
        tt = s.t_old + THETAS * (s.t - s.t_old)
        dense.append(sol(tt))
        dense.append(sol(tt[3])[:, None])  # the scalar call, (n,)
    return s, np.array(ts), np.array(ys), np.hstack(dense)


def _scalar_decay(t, y):
    """One state, the value returned as a Python float (scipy makes a 0-d array of it)."""
    return -0.5 * y[0] + math.sin(3.0 * t)


ODE_CASES = {
    "scalar_return": (_scalar_decay, 0.0, [1.0], 8.0, {"rtol": 1e-10, "atol": 1e-12}),
    "pendulum": (_forced_pendulum, 0.0, [1.0, 0.0, 0.5], 20.0, {"rtol": 1e-9, "atol": 1e-11}),
    "pendulum_backward": (_forced_pendulum, 5.0, [0.3, 1.0, 0.1], -5.0, {"rtol": 1e-7}),
    "van_der_pol_vector_atol": (
        _van_der_pol,
        0.0,
        [2.0, 0.0],
        30.0,
        {"rtol": 1e-8, "atol": np.array([1e-10, 1e-8])},
    ),
    "pendulum_max_step_first_step": (
        _forced_pendulum,
        0.0,
        [1.0, 0.0, 0.5],
        10.0,
        {"rtol": 1e-6, "atol": 1e-9, "max_step": 0.05, "first_step": 1e-3},
    ),
}


@pytest.mark.parametrize("case", sorted(ODE_CASES))
def test_lean_solver_takes_scipys_steps_bit_for_bit(case):
    fun, t0, y0, t1, kw = ODE_CASES[case]
    ref, t_ref, y_ref, d_ref = _walk(si.DOP853, fun, t0, y0, t1, **kw)
    lean, t_lean, y_lean, d_lean = _walk(LeanDOP853, fun, t0, y0, t1, **kw)
    assert t_lean.size == t_ref.size, case
    assert lean.nfev == ref.nfev and lean.njev == ref.njev and lean.nlu == ref.nlu, case
    np.testing.assert_array_equal(t_lean, t_ref, err_msg=case)
    np.testing.assert_array_equal(y_lean, y_ref, err_msg=case)
    np.testing.assert_array_equal(d_lean, d_ref, err_msg=case)
    assert lean.h_abs == ref.h_abs and lean.status == ref.status == "finished", case


def test_the_cases_reject_steps():
    """The comparison covers rejected steps: more evaluations than 12 a step plus the
    dense outputs and the start (1 at t0, 2 for the initial step size) would make."""
    fun, t0, y0, t1, kw = ODE_CASES["van_der_pol_vector_atol"]
    s, ts, _, _ = _walk(LeanDOP853, fun, t0, y0, t1, **kw)
    steps = ts.size - 1
    assert s.nfev > 12 * steps + 3 * steps + 3 + 12 * 10, (s.nfev, steps)


def test_dense_output_is_scipys_class_with_scipys_values():
    s = LeanDOP853(_forced_pendulum, 0.0, np.array([1.0, 0.0, 0.5]), 2.0, rtol=1e-9)
    s.step()
    sol = s.dense_output()
    assert isinstance(sol, LeanDop853DenseOutput)
    assert isinstance(sol, si._ivp.rk.Dop853DenseOutput)
    assert sol(0.5 * s.t).shape == (3,) and sol(np.array([0.1, 0.2])).shape == (3, 2)
    np.testing.assert_array_equal(sol(s.t), s.y)
    np.testing.assert_array_equal(sol(s.t_old), s.y_old)
    with pytest.raises(ValueError, match="1-D"):
        sol(np.zeros((2, 2)))


def test_dense_output_keeps_seventh_order():
    """Inside the steps of the harmonic oscillator (exact solution cos, -sin) the samples are
    as accurate as the steps' ends, and far better than the cubic Hermite interpolant of the
    same step ends: the three extra stages are there."""
    s = LeanDOP853(lambda t, y: np.array([y[1], -y[0]]), 0.0, np.array([1.0, 0.0]), 20.0,
                   rtol=1e-10, atol=1e-12)  # fmt: skip
    worst_mid, worst_end, worst_hermite = 0.0, 0.0, 0.0
    while s.status == "running":
        s.step()
        sol = s.dense_output()
        tm = 0.5 * (s.t_old + s.t)
        exact = np.array([math.cos(tm), -math.sin(tm)])
        worst_mid = max(worst_mid, float(np.abs(sol(tm) - exact).max()))
        worst_end = max(worst_end, float(np.abs(s.y - [math.cos(s.t), -math.sin(s.t)]).max()))
        h = s.t - s.t_old
        f0, f1 = np.array([s.y_old[1], -s.y_old[0]]), np.array([s.y[1], -s.y[0]])
        hermite = 0.5 * (s.y_old + s.y) + h / 8.0 * (f0 - f1)
        worst_hermite = max(worst_hermite, float(np.abs(hermite - exact).max()))
    assert worst_mid <= 2.0 * worst_end + 1e-11, (worst_mid, worst_end)
    assert worst_hermite > 1e3 * worst_mid, (worst_hermite, worst_mid)


def test_complex_problem_runs_scipys_code():
    fun = lambda t, y: np.array([1j * y[0], -0.5 * y[1]])  # noqa: E731
    kw = {"rtol": 1e-8, "atol": 1e-10}
    ref, t_ref, y_ref, d_ref = _walk(si.DOP853, fun, 0.0, [1.0 + 0j, 2.0 + 1j], 3.0, **kw)
    lean, t_lean, y_lean, d_lean = _walk(LeanDOP853, fun, 0.0, [1.0 + 0j, 2.0 + 1j], 3.0, **kw)
    assert not lean._lean and lean.nfev == ref.nfev
    np.testing.assert_array_equal(y_lean, y_ref)
    np.testing.assert_array_equal(d_lean, d_ref)


def test_too_small_step_fails_as_scipy_does():
    """A finite-time blow-up (y' = y^2 from 1, at t = 1): the same failure, time, message."""
    fun = lambda t, y: y * y  # noqa: E731
    out = []
    for cls in (si.DOP853, LeanDOP853):
        s = cls(fun, 0.0, np.array([1.0]), 2.0, rtol=1e-8, atol=1e-10)
        msg = None
        while s.status == "running":
            msg = s.step()
        out.append((s.status, s.t, msg, s.nfev))
    assert out[0] == out[1] and out[0][0] == "failed", out


def test_solver_class_picks_the_lean_class_for_dop853_only(monkeypatch):
    assert continuous.solver_class("DOP853") is LeanDOP853
    assert continuous.solver_class("RK45") is si.RK45
    monkeypatch.setattr(continuous, "_LEAN_DOP853", False)
    assert continuous.solver_class("DOP853") is si.DOP853


def test_scipys_class_serves_where_the_lean_module_cannot_be_imported(monkeypatch):
    """Without a working Numba (the import of the module fails) DOP853 is scipy's class."""
    monkeypatch.setitem(sys.modules, "pidpbc_pin.simulation.dop853", None)
    assert continuous.solver_class("DOP853") is si.DOP853


# ------------------------------------------------------------- closed loops of the engine
@pytest.fixture(scope="module")
def incline():
    return pp.load_model("cart_pendulum_incline")


def _closed_loops(robot):
    crane = pp.load_model("overhead_crane")
    damped = robot.urdf_xml.replace(  # the plant: the model with pendulum damping
        '<joint name="pendulum" type="revolute">',
        '<joint name="pendulum" type="revolute">\n    <dynamics damping="0.005"/>',
    )
    plant = pp.Robot.from_urdf(damped, actuated=["cart"])
    assert plant.damping_coefficients[0] == 0.005
    paper = pp.PIDPBC(robot, PAPER_GAINS, np.zeros(2))
    # deliberately bad gains for the runs that stop: PIDPBC(...) says so
    with pytest.warns(pp.GainWarning, match=r"q\* is not stabilised"):
        singular = pp.PIDPBC(robot, PAPER_GAINS.replace(ke=16.0), np.zeros(2))
    with pytest.warns(pp.GainWarning, match=r"q\* is not stabilised"):
        runaway = pp.PIDPBC(robot, PAPER_GAINS.replace(ka=-50.0), np.zeros(2))
    return {
        "sec_6_2_setpoint_jump": (paper, Q0, {"setpoints": [(5.0, [-0.3])], "n_out": 1001}),
        "crane": (
            pp.PIDPBC(crane, CRANE_GAINS, np.zeros(4)),
            np.array([0.3, -0.2, -0.5, 0.4]),
            {},
        ),
        "damped_plant_disturbance": (
            paper,
            Q0,
            {"plant": plant, "disturbance": np.array([0.01]), "t_final": 4.0},
        ),
        "lqr": (pp.LQR(robot, np.zeros(2)), np.array([0.2, -0.1]), {"t_final": 3.0}),
        "singular_gain_stop": (singular, Q0, {"t_final": 5.0}),
        "diverged_stop": (runaway, Q0, {"t_final": 20.0, "max_state_norm": 1e3}),
    }


CLOSED_LOOPS = (
    "sec_6_2_setpoint_jump",
    "crane",
    "damped_plant_disturbance",
    "lqr",
    "singular_gain_stop",
    "diverged_stop",
)
STATUS = {"singular_gain_stop": "singular_gain", "diverged_stop": "diverged"}


@pytest.mark.parametrize("case", CLOSED_LOOPS)
def test_engine_runs_are_scipys_bit_for_bit(case, incline, monkeypatch):
    ctrl, q0, kw = _closed_loops(incline)[case]
    kw = {"t_final": 10.0, "n_out": 201, "rtol": 1e-9, "atol": 1e-11, **kw}
    monkeypatch.setattr(continuous, "_LEAN_DOP853", False)
    ref = pp.simulate(ctrl, q0, **kw)
    monkeypatch.setattr(continuous, "_LEAN_DOP853", True)
    lean = pp.simulate(ctrl, q0, **kw)
    assert lean.status == ref.status == STATUS.get(case, "success"), (case, lean.message)
    assert lean.message == ref.message and lean.nfev == ref.nfev, case
    for name in ("t", "q", "v", "z1", "tau"):
        np.testing.assert_array_equal(getattr(lean, name), getattr(ref, name), err_msg=case)
    assert lean.t[-1] == ref.t[-1], case


def test_solve_ivp_with_the_lean_class_is_solve_ivp_with_scipys():
    """Through scipy's own driver (positional max_step, an event located on the dense
    output, the continuous solution): the same result object, number for number."""

    def crossing(t, y):
        return y[0] - 0.2

    kw = {"rtol": 1e-9, "atol": 1e-11, "events": crossing, "dense_output": True}
    ref = si.solve_ivp(_forced_pendulum, (0.0, 15.0), [1.0, 0.0, 0.5], method="DOP853", **kw)
    lean = si.solve_ivp(_forced_pendulum, (0.0, 15.0), [1.0, 0.0, 0.5], method=LeanDOP853, **kw)
    assert lean.nfev == ref.nfev and lean.status == ref.status == 0
    np.testing.assert_array_equal(lean.t, ref.t)
    np.testing.assert_array_equal(lean.y, ref.y)
    assert len(ref.t_events[0]) >= 3
    np.testing.assert_array_equal(lean.t_events[0], ref.t_events[0])
    tt = np.linspace(0.0, 15.0, 777)
    np.testing.assert_array_equal(lean.sol(tt), ref.sol(tt))
    s = LeanDOP853(_forced_pendulum, 0.0, np.ones(3), 1.0, 0.01)  # max_step, positionally
    s.step()
    assert s.t == 0.01
