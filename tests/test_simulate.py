"""Behaviour of pidpbc_pin.simulate: set-point changes, sampled data, stop events, Trajectory.

The closed loops are the inclined cart-pendulum of Sec. 6.2 of Romero et al. 2018 with the
paper's gains (k_e = 5, k_a = 50, k_u = -500, K_P = 1, K_I = 2, K_D = 0.1) unless a case
needs other gains to make something happen (a singular control law, a runaway).
"""

from __future__ import annotations

import csv
import math
import re

import numpy as np
import pytest
from option_groups import grouped
from scipy.optimize import brentq

import pidpbc_pin as pp
from pidpbc_pin.errors import ConfigurationError, SimulationError
from pidpbc_pin.models import CartPendulumInclineParams
from pidpbc_pin.simulation import Trajectory

PAPER_GAINS = pp.SEC_6_2.gains  # Sec. 6.2
Q0 = np.array([math.radians(20.0), -0.6])  # (pendulum [rad], cart [m]), Sec. 6.2
#: gains for the overhead crane that pass check_gains (A5, A7) on its default domain
CRANE_GAINS = pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07)

#: |z1 - z1_static| along an integrated run (rtol = 1e-9 on states of size ~30).
TOL_Z1_DRIFT = 1e-7
#: integrator form vs static form of the same closed loop, on q [rad], [m].
TOL_FORMS_Q = 1e-8
#: jump of z1 vs its closed form (sums of O(10) numbers).
TOL_JUMP = 1e-10
#: recorded H_d (V_N integrated at rtol = 1e-9) vs ctrl.lyapunov (V_N by quadrature).
TOL_HD_INTEGRATED = 1e-10


@pytest.fixture(scope="module")
def run_change(ctrl):
    """3 s run with q_a* changing from 0 to -0.3 m at t = 1.5 s (Sec. 6.2 compressed)."""
    return pp.simulate(ctrl, Q0, t_final=3.0, setpoints=[(1.5, [-0.3])], solver=pp.Solver(n_out=61))


def _v_n(q_u: float) -> float:
    """V_N of Sec. 6.2, m l / (M_c + m) sin(q_u - psi), up to a constant."""
    p = CartPendulumInclineParams()
    m, M, ell = p.pendulum_mass, p.cart_mass, p.length
    return m * ell / (M + m) * math.sin(q_u - p.incline)


# ---------------------------------------------------------------------------- set points
@pytest.mark.parametrize("q_new", [(0.0, -0.3), (math.pi, -0.3), (math.pi, 0.2)])
def test_integrator_jump_is_what_eq_z11_requires(ctrl, q_new):
    """dz1 = -k_a dq_a* - (k_a - k_u) dV_N(q_u*), with the paper's closed form of V_N."""
    g = PAPER_GAINS
    jump = ctrl.integrator_jump(np.array(q_new))
    expected = -g.ka * (q_new[1] - 0.0) - (g.ka - g.ku) * (_v_n(q_new[0]) - _v_n(0.0))
    assert jump.shape == (1,)
    assert abs(jump[0] - expected) <= TOL_JUMP * max(1.0, abs(expected)), (q_new, jump, expected)


def test_setpoint_change_applies_the_jump_in_the_run(ctrl, run_change):
    tr = run_change
    assert tr.success, tr.message
    k = int(np.flatnonzero(np.diff(tr.t) == 0.0)[0])  # left limit k, right limit k + 1
    assert tr.t[k] == 1.5
    jump = ctrl.integrator_jump(np.array([0.0, -0.3]))
    np.testing.assert_allclose(tr.z1[k + 1] - tr.z1[k], jump, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(tr.q[k], tr.q[k + 1])
    np.testing.assert_array_equal(tr.v[k], tr.v[k + 1])
    np.testing.assert_array_equal(tr.q_star[k], [0.0, 0.0])
    np.testing.assert_array_equal(tr.q_star[k + 1], [0.0, -0.3])
    assert tr.setpoint_times == (1.5,)
    # the integrator form keeps z1 = z1_static of the set point in force (eq. z11)
    c2 = ctrl.with_setpoint(np.array([0.0, -0.3]))
    for i in range(len(tr)):
        c = ctrl if i <= k else c2
        drift = abs(tr.z1[i, 0] - c.initial_integrator(tr.q[i])[0])
        assert drift <= TOL_Z1_DRIFT, (tr.t[i], drift)


def test_integrator_and_static_forms_give_the_same_trajectory(ctrl, run_change):
    static = pp.simulate(
        ctrl,
        Q0,
        t_final=3.0,
        setpoints=[(1.5, [-0.3])],
        solver=pp.Solver(n_out=61),
        feedback=pp.Feedback(form="static"),
    )
    assert static.success and static.form == "static"
    np.testing.assert_array_equal(static.t, run_change.t)
    err = np.abs(static.q - run_change.q).max()
    assert err <= TOL_FORMS_Q, err
    np.testing.assert_allclose(static.tau, run_change.tau, rtol=0, atol=1e-6)


def test_without_the_jump_the_old_equilibrium_stays(ctrl):
    """At rest at q* = 0 with z1 = 0, a controller for q_a* = -0.3 m does not move: kappa,
    not the integrator, sets the equilibrium; the jump (default z1(0)) does move it."""
    c_new = ctrl.with_setpoint(np.array([0.0, -0.3]))
    rest = np.zeros(2)
    stay = pp.simulate(
        c_new,
        rest,
        t_final=2.0,
        solver=pp.Solver(n_out=21),
        feedback=pp.Feedback(z1_0=ctrl.initial_integrator(rest)),
    )
    assert stay.success
    # only round-off moves it (the torque is the constant gravity compensation, u = 0)
    assert np.abs(stay.q).max() <= 1e-10 and np.abs(stay.u).max() <= 1e-9
    move = pp.simulate(c_new, rest, t_final=5.0, solver=pp.Solver(n_out=51))
    np.testing.assert_allclose(move.z1[0], ctrl.integrator_jump(np.array([0.0, -0.3])))
    assert abs(move.q[-1, 1] + 0.3) <= 5e-3, move.q[-1]


def test_setpoint_as_full_vector_equals_actuated_part(ctrl, run_change):
    full = pp.simulate(
        ctrl, Q0, t_final=3.0, setpoints=[(1.5, [0.0, -0.3])], solver=pp.Solver(n_out=61)
    )
    np.testing.assert_array_equal(full.q, run_change.q)


# ---------------------------------------------------------------------------- sampled data
@pytest.mark.slow
def test_sampled_data_converges_to_the_continuous_loop(ctrl):
    """Zero-order hold of tau over T: the deviation from the continuous closed loop halves
    with T (first order) and vanishes as T -> 0."""
    t_eval = np.linspace(0.0, 3.0, 31)
    ref = pp.simulate(
        ctrl, Q0, t_final=3.0, setpoints=[(1.5, [-0.3])], solver=pp.Solver(t_eval=t_eval)
    )
    errs = []
    for T in (4e-3, 2e-3, 1e-3):
        tr = pp.simulate(
            ctrl,
            Q0,
            t_final=3.0,
            setpoints=[(1.5, [-0.3])],
            solver=pp.Solver(t_eval=t_eval),
            feedback=pp.Feedback(control_period=T),
        )
        assert tr.success, tr.message
        assert tr.control_period == T
        np.testing.assert_array_equal(tr.t, ref.t)
        errs.append(float(np.abs(tr.q - ref.q).max()))
    ratios = [errs[1] / errs[0], errs[2] / errs[1]]
    assert all(0.4 <= r <= 0.6 for r in ratios), (errs, ratios)
    assert errs[-1] <= 2e-3, errs


@pytest.mark.slow
@pytest.mark.parametrize("case", ["static form", "filtered derivative"])
def test_sampled_data_converges_for_static_form_and_filter(robot, case):
    """The static form samples z1 of eq. z11 at the ticks; the filtered derivative updates
    z2 of eq. appdif by Tustin's rule: both converge to their continuous loops as O(T)."""
    if case == "static form":
        c = pp.PIDPBC(robot, PAPER_GAINS, np.zeros(2))
        q0, t_final, form = Q0, 1.5, "static"
    else:
        crane = pp.load_model("overhead_crane")
        c = pp.PIDPBC(
            crane, CRANE_GAINS, np.zeros(4), derivative="filtered", derivative_filter=(30.0, 30.0)
        )
        q0, t_final, form = np.array([0.3, -0.2, -0.5, 0.4]), 2.0, None
    t_eval = np.linspace(0.0, t_final, 16)
    ref = pp.simulate(
        c, q0, t_final=t_final, solver=pp.Solver(t_eval=t_eval), feedback=pp.Feedback(form=form)
    )
    errs = []
    for T in (2e-3, 1e-3):
        tr = pp.simulate(
            c,
            q0,
            t_final=t_final,
            solver=pp.Solver(t_eval=t_eval),
            feedback=pp.Feedback(control_period=T, form=form),
        )
        assert tr.success, tr.message
        errs.append(float(np.abs(tr.q - ref.q).max()))
    assert 0.4 <= errs[1] / errs[0] <= 0.6, (case, errs)
    assert errs[1] <= 2e-3, (case, errs)


def test_sampled_data_holds_the_torque_between_ticks(ctrl):
    T = 0.05
    t_eval = np.arange(0.0, 1.0 + 1e-12, 0.01)
    tr = pp.simulate(
        ctrl,
        Q0,
        t_final=1.0,
        solver=pp.Solver(t_eval=t_eval),
        feedback=pp.Feedback(control_period=T),
    )
    assert tr.success
    tick = np.floor(tr.t / T + 1e-9).astype(int)
    for k in np.unique(tick[:-1]):
        block = tr.tau[(tick == k)]
        assert np.ptp(block) == 0.0, (k, block.ravel())
    # torque at tick 0 is the continuous law at the initial state
    np.testing.assert_allclose(tr.tau[0], ctrl.torque(Q0, np.zeros(2), tr.z1[0]))


# ---------------------------------------------------------------------------- stops
_TIME = re.compile(r"t = \d+(\.\d+)? s")


def test_det_K_crossing_zero_stops_as_singular_gain(robot):
    """k_e = 16: K(q_u) = -2.8 at q(0) and +1.97 at q_u = 0 (bark0); the motion crosses
    det K = 0 and the run stops there, not later with garbage."""
    with pytest.warns(pp.GainWarning, match=r"q\* is not stabilised"):  # deliberately bad gains
        c = pp.PIDPBC(robot, PAPER_GAINS.replace(ke=16.0), np.zeros(2))
    assert c.det_gain(Q0) < 0 < c.det_gain(np.zeros(2))
    tr = pp.simulate(c, Q0, t_final=5.0, solver=pp.Solver(n_out=101))
    assert tr.status == "singular_gain" and not tr.success
    assert _TIME.search(tr.message) and "det K" in tr.message, tr.message
    assert tr.t_end < 5.0
    assert abs(abs(tr.det_K[-1] / tr.det_K[0]) - 1e-3) <= 1e-6, tr.det_K[-1]
    assert np.all(np.isfinite(tr.q)) and np.all(np.isfinite(tr.tau))
    # a higher threshold stops earlier
    early = pp.simulate(c, Q0, t_final=5.0, solver=pp.Solver(n_out=101, det_threshold=0.5))
    assert early.status == "singular_gain" and early.t_end < tr.t_end
    # Without the event the run goes through det K = 0, where the outcome depends on the
    # last bits of the arithmetic (BLAS kernels differ between CPUs): the controller's own
    # singularity check, the state bound or the step budget stops it. What is guaranteed:
    # it stops early, at or after the event's stop, with a named status and finite records.
    bare = pp.simulate(c, Q0, t_final=5.0, solver=pp.Solver(n_out=101, det_threshold=0.0))
    assert bare.status in ("singular_gain", "diverged", "integration_failed"), bare.message
    assert not bare.success and not bare.converged
    assert tr.t_end <= bare.t_end < 5.0
    assert np.all(np.isfinite(bare.q)) and np.all(np.isfinite(bare.v))


def test_nominal_gains_do_not_stop(ctrl):
    tr = pp.simulate(ctrl, Q0, t_final=1.0, solver=pp.Solver(n_out=11))
    assert tr.status == "success" and tr.message.startswith("reached t_final")


def test_runaway_stops_as_diverged(robot):
    """k_a = -50 spins the pendulum up: the run stops when |v| reaches the bound."""
    with pytest.warns(pp.GainWarning, match=r"q\* is not stabilised"):
        c = pp.PIDPBC(robot, PAPER_GAINS.replace(ka=-50.0), np.zeros(2))
    tr = pp.simulate(c, Q0, t_final=20.0, solver=pp.Solver(n_out=101, max_state_norm=1e3))
    assert tr.status == "diverged", tr.message
    assert _TIME.search(tr.message) and "1000" in tr.message
    peak = max(np.abs(tr.q[-1]).max(), np.abs(tr.v[-1]).max())
    assert abs(peak - 1e3) <= 1e-6 * 1e3, peak


def test_step_budget_stops_as_integration_failed(robot):
    with pytest.warns(pp.GainWarning, match=r"q\* is not stabilised"):
        c = pp.PIDPBC(robot, PAPER_GAINS.replace(ka=-50.0), np.zeros(2))
    tr = pp.simulate(
        c, Q0, t_final=20.0, solver=pp.Solver(n_out=101, max_state_norm=np.inf, max_steps=300)
    )
    assert tr.status == "integration_failed", tr.message
    assert "max_steps = 300" in tr.message and _TIME.search(tr.message)


class _WallController(pp.PIDPBC):
    """Adds a force of -1e15 N on the cart beyond q_a = -0.5 m: a discontinuity no step
    size can resolve (the 'wall')."""

    def evaluate(self, q, v, z1, z2=None):
        tau, yd, det = super().evaluate(q, v, z1, z2)
        return tau - (1e15 if q[1] > -0.5 else 0.0), yd, det


class _NaNController(pp.PIDPBC):
    """Returns NaN torque beyond q_a = -0.5 m."""

    def evaluate(self, q, v, z1, z2=None):
        tau, yd, det = super().evaluate(q, v, z1, z2)
        return tau * (np.nan if q[1] > -0.5 else 1.0), yd, det


def test_unresolvable_force_stops_as_integration_failed(robot):
    c = _WallController(robot, PAPER_GAINS, np.zeros(2))
    tr = pp.simulate(c, Q0, t_final=3.0, solver=pp.Solver(n_out=61))
    assert tr.status == "integration_failed", tr.message
    assert "step size" in tr.message and _TIME.search(tr.message)
    assert tr.q[-1, 1] <= -0.5 and abs(tr.q[-1, 1] + 0.5) <= 1e-6, tr.q[-1]


def test_nan_torque_stops_as_nan_with_a_clean_trajectory(robot):
    c = _NaNController(robot, PAPER_GAINS, np.zeros(2))
    tr = pp.simulate(c, Q0, t_final=3.0, solver=pp.Solver(n_out=61))
    assert tr.status == "nan", tr.message
    assert "torque" in tr.message and _TIME.search(tr.message)
    assert tr.t_end < 3.0
    for name in ("q", "v", "tau", "z1", "H_d", "U"):
        assert np.all(np.isfinite(getattr(tr, name))), name
    assert tr.q[-1, 1] <= -0.5


def test_nan_at_the_initial_state(robot):
    c = _NaNController(robot, PAPER_GAINS, np.zeros(2))
    tr = pp.simulate(c, np.array([0.2, -0.4]), t_final=1.0, solver=pp.Solver(n_out=11))
    assert tr.status == "nan" and "t = 0 s" in tr.message, tr.message


# ---------------------------------------------------------------------------- bad inputs
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"q0": [0.1]}, r"q0 has shape \(1,\); expected \(2,\)"),
        ({"q0": [0.1, np.nan]}, "q0 has non-finite entries .* cart"),
        ({"v0": [0.0, np.inf]}, "v0 has non-finite"),
        ({"t_final": 0.0}, "t_final must be finite and > 0"),
        ({"t_final": -1.0}, "t_final must be finite and > 0"),
        ({"t_final": np.nan}, "t_final"),
        ({"setpoints": [(3.0, [-0.3]), (2.0, [0.0])]}, "must increase"),
        ({"setpoints": [(3.0, [-0.3]), (3.0, [0.0])]}, "must increase"),
        ({"setpoints": [(10.0, [-0.3])]}, r"not inside \(0, t_final"),
        ({"setpoints": [(0.0, [-0.3])]}, r"not inside \(0, t_final"),
        ({"setpoints": [(1.0, [0.1, 0.2, 0.3])]}, "setpoints.0. q_star has shape"),
        ({"setpoints": [1.0]}, "must be a pair"),
        ({"z1_0": [0.0, 0.0]}, r"z1_0 has shape \(2,\); expected \(1,\)"),
        ({"z1_0": [0.0], "form": "static"}, "z1_0 cannot be given with form='static'"),
        ({"form": "dynamic"}, "form must be"),
        ({"method": "Euler"}, "unknown method 'Euler'"),
        ({"control_period": -0.01}, "control_period"),
        ({"control_period": 20.0}, "control_period"),
        ({"t_eval": [0.0, 11.0]}, r"t_eval must lie in \[0, t_final"),
        ({"t_eval": [0.0, 2.0, 1.0]}, "strictly increasing"),
        ({"rtol": 0.0}, "rtol"),
        ({"det_threshold": 1.5}, "det_threshold"),
        ({"max_steps": 0}, "max_steps"),
        ({"n_out": 1}, "n_out"),
    ],
)
def test_bad_inputs_raise_configuration_error(ctrl, kwargs, match):
    args = {"q0": Q0, "t_final": 10.0}
    args.update(kwargs)
    q0 = args.pop("q0")
    with pytest.raises(ConfigurationError, match=match):
        pp.simulate(ctrl, q0, **grouped(args))  # a bad field raises as its group is made


def test_unassignable_setpoint_raises_simulation_error(ctrl):
    with pytest.raises(SimulationError, match=r"setpoints\[0\] \(t = 5 s\).*cannot be assigned"):
        pp.simulate(ctrl, Q0, setpoints=[(5.0, [0.3, -0.3])])


def test_singular_control_law_at_q0_raises(robot):
    with pytest.warns(pp.GainWarning, match=r"q\* is not stabilised"):
        c = pp.PIDPBC(robot, PAPER_GAINS.replace(ke=16.0), np.zeros(2))
    q_u = brentq(lambda x: c.det_gain(np.array([x, 0.0])), 0.0, Q0[0])
    with pytest.raises(SimulationError, match="det K"):
        pp.simulate(c, np.array([q_u, -0.6]))


def test_progress_is_reported(ctrl):
    seen = []
    pp.simulate(
        ctrl,
        Q0,
        t_final=2.0,
        solver=pp.Solver(n_out=11),
        progress=lambda t, tf: seen.append((t, tf)),
    )
    ts = [t for t, _ in seen]
    assert len(seen) >= 5 and all(tf == 2.0 for _, tf in seen)
    assert ts == sorted(ts) and ts[-1] >= 0.98 * 2.0


# ---------------------------------------------------------------------------- Trajectory
def _synthetic(t, q, v=None, qdd=None, q_star=None, m=1):
    N, n = q.shape
    z = np.zeros((N, m))
    return Trajectory(
        t=t,
        q=q,
        v=np.zeros_like(q) if v is None else v,
        qdd=np.zeros_like(q) if qdd is None else qdd,
        tau=z,
        u=z,
        z1=z,
        z2=None,
        y_d=z,
        K=np.ones((N, m, m)),
        det_K=np.ones(N),
        H_d=np.zeros(N),
        U=np.zeros(N),
        q_star=np.zeros((N, n)) if q_star is None else q_star,
        coordinate_names=tuple(f"c{i}" for i in range(n)),
    )


def _last_exit(f, level, t_hi):
    """Largest t in (0, t_hi) with |f(t)| = level, from a fine grid then Brent."""
    tt = np.linspace(0.0, t_hi, 2_000_001)
    out = np.flatnonzero(np.abs(f(tt)) > level)
    k = out[-1]
    return brentq(lambda x: abs(f(x)) - level, tt[k], tt[k + 1], xtol=1e-14)


def test_settling_time_of_known_signals():
    t = np.linspace(0.0, 8.0, 8001)
    f0 = lambda x: np.exp(-x) * np.cos(2 * np.pi * x)  # noqa: E731
    f1 = lambda x: 0.5 * np.exp(-2 * x)  # noqa: E731
    tr = _synthetic(t, np.column_stack([f0(t), f1(t)]))
    ts0 = _last_exit(f0, 0.02, 8.0)
    ts1 = math.log(50.0) / 2.0  # 0.5 e^{-2t} = 0.02 * 0.5
    assert abs(tr.settling_time(coordinates="c0") - ts0) <= 1e-5
    assert abs(tr.settling_time(coordinates=[1]) - ts1) <= 1e-5
    assert abs(tr.settling_time() - max(ts0, ts1)) <= 1e-5
    # absolute band, per coordinate
    ts_abs = _last_exit(f0, 0.05, 8.0)
    assert abs(tr.settling_time(coordinates="c0", absolute=0.05) - ts_abs) <= 1e-5
    assert abs(tr.settling_time(absolute=[0.05, 0.01]) - max(ts_abs, math.log(50) / 2)) <= 1e-5
    # never leaving the band, never settling, too short
    assert tr.settling_time(absolute=10.0) == 0.0
    grow = _synthetic(t, np.column_stack([0.1 + 0.0 * t, t]))
    assert grow.settling_time(coordinates=1) == math.inf
    assert math.isnan(_synthetic(t[:1], np.zeros((1, 2))).settling_time())
    with pytest.raises(ConfigurationError, match="unknown coordinate 'x'"):
        tr.settling_time(coordinates="x")


def test_settling_time_of_a_coordinate_starting_at_its_set_point():
    t = np.linspace(0.0, 10.0, 10001)
    f = lambda x: x * np.exp(-x)  # noqa: E731  starts at 0, peak e^-1 at t = 1
    tr = _synthetic(t, f(t)[:, None])
    expected = brentq(lambda x: f(x) - 0.02 * math.exp(-1.0), 1.0, 10.0, xtol=1e-14)
    assert abs(tr.settling_time() - expected) <= 1e-5
    assert abs(tr.settling_time(reference="peak") - expected) <= 1e-5


def test_final_error_and_len():
    t = np.linspace(0.0, 1.0, 5)
    q = np.zeros((5, 2))
    q[-1] = (0.001, -0.299)
    qs = np.zeros((5, 2))
    qs[2:] = (0.0, -0.3)
    tr = _synthetic(t, q, q_star=qs)
    np.testing.assert_allclose(tr.final_error(), [0.001, 0.001], atol=1e-15)
    assert len(tr) == 5


def test_segments_and_sample(ctrl, run_change):
    tr = run_change
    segs = tr.segments()
    assert [len(s) for s in segs] == [31, 31]
    assert segs[0].t[-1] == segs[1].t[0] == 1.5
    np.testing.assert_array_equal(segs[1].q_star[0], [0.0, -0.3])
    # Hermite interpolation of q (with v as its derivative) against a run that samples the
    # midpoints exactly: far better than linear interpolation of the same samples
    t_mid = (tr.t[1:20] + tr.t[2:21]) / 2
    exact = pp.simulate(
        ctrl, Q0, t_final=3.0, setpoints=[(1.5, [-0.3])], solver=pp.Solver(t_eval=t_mid)
    )
    ex = exact.sample(t_mid)
    err = np.abs(tr.sample(t_mid).q - ex.q).max()
    lin = np.column_stack([np.interp(t_mid, tr.t[:31], tr.q[:31, j]) for j in range(2)])
    err_lin = np.abs(lin - ex.q).max()
    assert err <= 0.05 * err_lin, (err, err_lin)
    # right-continuous at the change
    np.testing.assert_array_equal(tr.sample(1.5).q_star[0], [0.0, -0.3])
    np.testing.assert_array_equal(tr.sample(1.5 - 1e-9).q_star[0], [0.0, 0.0])
    with pytest.raises(ConfigurationError, match="sample times must lie"):
        tr.sample(3.5)


def test_sample_reproduces_a_known_motion():
    t = np.linspace(0.0, 2.0, 41)
    w = 3.0
    q = np.column_stack([np.sin(w * t)])
    tr = _synthetic(t, q, v=w * np.cos(w * t)[:, None], qdd=-w * w * np.sin(w * t)[:, None])
    tq = np.linspace(0.0, 2.0, 333)
    s = tr.sample(tq)
    h = t[1] - t[0]
    assert np.abs(s.q[:, 0] - np.sin(w * tq)).max() <= (w * h) ** 4 / 384 * 1.01
    assert np.abs(s.v[:, 0] - w * np.cos(w * tq)).max() <= w * (w * h) ** 4 / 384 * 1.01


def test_npz_round_trip(tmp_path, run_change):
    path = tmp_path / "run.npz"
    run_change.save_npz(path)
    back = Trajectory.load_npz(path)
    for name in Trajectory._ARRAYS:
        a, b = getattr(run_change, name), getattr(back, name)
        if a is None:
            assert b is None, name
        else:
            np.testing.assert_array_equal(a, b, err_msg=name)
    for name in (
        "status",
        "message",
        "coordinate_names",
        "robot_name",
        "setpoint_times",
        "control_period",
        "form",
        "nfev",
        "wall_time",
    ):
        assert getattr(back, name) == getattr(run_change, name), name
    assert back.controller is None
    assert back.settling_time() == run_change.settling_time()


def test_csv_has_named_columns_and_exact_values(tmp_path, run_change):
    path = tmp_path / "run.csv"
    run_change.to_csv(path)
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    assert header[:3] == ["t", "q[pendulum]", "q[cart]"]
    for col in (
        "v[cart]",
        "tau[cart]",
        "u[cart]",
        "z1[cart]",
        "y_d[cart]",
        "K[0,0]",
        "det_K",
        "H_d",
        "U",
        "q_star[cart]",
        "qdd[pendulum]",
    ):
        assert col in header, col
    assert data.shape == (len(run_change), len(header))
    np.testing.assert_array_equal(data[:, 0], run_change.t)
    np.testing.assert_array_equal(data[:, header.index("q[cart]")], run_change.q[:, 1])
    np.testing.assert_array_equal(data[:, header.index("H_d")], run_change.H_d)


def test_recorded_signals_are_consistent(ctrl, run_change):
    tr = run_change
    n = len(tr)
    assert tr.q.shape == tr.v.shape == tr.qdd.shape == tr.q_star.shape == (n, 2)
    for name in ("tau", "u", "z1", "y_d"):
        assert getattr(tr, name).shape == (n, 1), name
    assert tr.K.shape == (n, 1, 1) and tr.det_K.shape == tr.H_d.shape == tr.U.shape == (n,)
    assert tr.z2 is None and tr.dissipation is None
    i = 10
    c = ctrl
    np.testing.assert_allclose(tr.tau[i], c.torque(tr.q[i], tr.v[i], tr.z1[i]), rtol=1e-12)
    np.testing.assert_allclose(tr.u[i], c.input_u(tr.q[i], tr.tau[i]), rtol=1e-12)
    np.testing.assert_allclose(tr.y_d[i], c.y_d(tr.q[i], tr.v[i]), rtol=1e-12)
    np.testing.assert_allclose(tr.K[i], c.nonlinear_gain(tr.q[i]), rtol=1e-12)
    np.testing.assert_allclose(tr.det_K[i], c.det_gain(tr.q[i]), rtol=1e-12)
    # H_d uses V_N integrated along the motion (no quadrature per sample): the integrator's
    # accuracy, not round-off (see test_engine.py for every sample and other robots)
    np.testing.assert_allclose(tr.H_d[i], c.lyapunov(tr.q[i], tr.v[i]), rtol=TOL_HD_INTEGRATED)
    np.testing.assert_allclose(tr.U[i], c.storage(tr.q[i], tr.v[i], tr.z1[i]), rtol=1e-12)
    np.testing.assert_allclose(
        tr.qdd[i], c.robot.forward_dynamics(tr.q[i], tr.v[i], tr.tau[i]), rtol=1e-12
    )
    assert not hasattr(tr, "qdot")  # one name for the velocities: traj.v
    assert tr.controller is ctrl and tr.robot_name == "cart_pendulum_incline"
    assert tr.real_time_factor > 0
    assert "cart_pendulum_incline" in repr(tr)


@pytest.mark.slow
def test_filtered_derivative_approaches_the_exact_law():
    """derivative="filtered" integrates z2 of eq. appdif (z2(0) = y_d(0)); on the overhead
    crane, where sign det K = sign k_e^m so the filter's fast mode is stable, the closed
    loop approaches the exact-derivative one as the bandwidth a = b grows, as 1/a."""
    crane = pp.load_model("overhead_crane")
    q0 = np.array([0.3, -0.2, -0.5, 0.4])
    t_eval = np.linspace(0.0, 5.0, 51)
    exact = pp.simulate(
        pp.PIDPBC(crane, CRANE_GAINS, np.zeros(4)), q0, t_final=5.0, solver=pp.Solver(t_eval=t_eval)
    )
    errs = []
    for a in (30.0, 100.0, 300.0):
        c = pp.PIDPBC(
            crane, CRANE_GAINS, np.zeros(4), derivative="filtered", derivative_filter=(a, a)
        )
        tr = pp.simulate(c, q0, t_final=5.0, solver=pp.Solver(t_eval=t_eval))
        assert tr.success, tr.message
        assert tr.z2 is not None and tr.z2.shape == (len(tr), 2)
        np.testing.assert_allclose(tr.z2[0], c.y_d(q0, np.zeros(4)))
        errs.append(float(np.abs(tr.q - exact.q).max()))
    ratios = [errs[1] / errs[0], errs[2] / errs[1]]
    assert all(0.2 <= r <= 0.5 for r in ratios), (errs, ratios)
