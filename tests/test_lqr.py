"""Tests of the LQR baseline (analysis/lqr.py).

The Riccati solution is checked by its residual and independently by python-control's
``lqr``; the feedback regulates the nonlinear closed loop (scipy's solve_ivp on Pinocchio's
aba) to exactly q*, and the quadratic Lyapunov function decreases at the rate
``lyapunov_rate`` gives, checked against the trajectory and against -x^T (Q + K^T R K) x.
"""

from __future__ import annotations

import doctest
import importlib

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from spectra import matched

import pidpbc_pin as pp
from pidpbc_pin.analysis import UnstabilisableError, bryson_weights
from pidpbc_pin.simulation import Controller, SupportsSetpoints

lqrmod = importlib.import_module("pidpbc_pin.analysis.lqr")

MODELS = list(pp.bundled_models())
#: CARE residual |A^T P + P A - P B R^-1 B^T P + Q| relative to max(|Q|, |P B R^-1 B^T P|)
TOL_CARE = 1e-9
#: python-control's lqr (its own CARE solver) against ours, relative
TOL_CONTROL = 1e-7
#: |q(t_end) - q*|, |qdot(t_end)| after 12 / decay_rate seconds from a small offset
TOL_CONVERGED = 1e-4
#: V(t) - V(0) against the integral of lyapunov_rate along a run (rtol 1e-10), relative
TOL_RATE_INTEGRAL = 1e-6


def _q_star(robot):
    q = np.zeros(robot.n)
    q[robot.s :] = 0.2
    return q


def _run(lqr, q0, t_end):
    robot = lqr.robot
    n = robot.n

    def rhs(t, x):
        q, v = x[:n], x[n : 2 * n]
        tau, _ = lqr.control(q, v, np.zeros(0))
        return np.concatenate([v, robot.forward_dynamics(q, v, tau), [lqr.lyapunov_rate(q, v)]])

    x0 = np.concatenate([q0, np.zeros(n), [0.0]])
    return solve_ivp(rhs, (0.0, t_end), x0, method="LSODA", rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("name", MODELS)
def test_riccati_solution_and_gain(name):
    robot = pp.load_model(name)
    lqr = pp.LQR(robot, _q_star(robot))
    lin = lqr.linearization
    A, B, Q, R, P = lin.A, lin.B, lqr.Q, lqr.R, lqr.P
    np.testing.assert_array_equal(Q, np.eye(2 * robot.n))  # the stated default weights
    np.testing.assert_array_equal(R, np.eye(robot.m))
    quad = P @ B @ np.linalg.solve(R, B.T @ P)
    residual = A.T @ P + P @ A - quad + Q
    scale = max(np.abs(Q).max(), np.abs(quad).max())
    assert np.abs(residual).max() <= TOL_CARE * scale, (name, np.abs(residual).max())
    np.testing.assert_allclose(lqr.K, np.linalg.solve(R, B.T @ P), rtol=1e-12, atol=0)
    np.testing.assert_array_equal(P, P.T)
    assert np.linalg.eigvalsh(P)[0] > 0, name
    poles = lqr.poles()
    assert np.all(poles.real < 0), (name, poles)
    assert lqr.decay_rate() == pytest.approx(-poles.real.max())
    np.testing.assert_allclose(*matched(lqr.closed_loop().poles(), poles))


@pytest.mark.parametrize("name", MODELS)
def test_python_control_lqr_agrees(name):
    control = pytest.importorskip("control", reason="python-control (extra 'control') absent")
    robot = pp.load_model(name)
    Q, R = bryson_weights(robot, q_max=0.2, v_max=1.0, tau_max=5.0)
    lqr = pp.LQR(robot, _q_star(robot), Q=Q, R=R)
    K, P, E = control.lqr(lqr.linearization.to_statespace(), Q, R)
    np.testing.assert_allclose(lqr.K, K, rtol=TOL_CONTROL, atol=TOL_CONTROL * np.abs(K).max())
    np.testing.assert_allclose(lqr.P, P, rtol=TOL_CONTROL, atol=TOL_CONTROL * np.abs(P).max())
    np.testing.assert_allclose(*matched(lqr.poles(), E), rtol=TOL_CONTROL, atol=1e-9)


@pytest.mark.parametrize("name", MODELS)
def test_closed_loop_converges_from_a_small_offset(name):
    robot = pp.load_model(name)
    q_star = _q_star(robot)
    lqr = pp.LQR(robot, q_star)
    q0 = q_star + 0.05 * np.random.default_rng(3).uniform(-1.0, 1.0, robot.n)
    t_end = 12.0 / lqr.decay_rate()
    sol = _run(lqr, q0, t_end)
    assert sol.success, sol.message
    n = robot.n
    q_end, v_end = sol.y[:n, -1], sol.y[n : 2 * n, -1]
    assert np.abs(q_end - q_star).max() <= TOL_CONVERGED, (name, q_end - q_star)
    assert np.abs(v_end).max() <= TOL_CONVERGED, (name, v_end)
    np.testing.assert_allclose(lqr.torque(q_end, v_end), lqr.tau_star, atol=1e-3)
    # the Lyapunov function: V(t) - V(0) = int dV/dt, and it decreases along the run
    V = np.array([lqr.lyapunov(sol.y[:n, k], sol.y[n : 2 * n, k]) for k in range(sol.t.size)])
    integral = sol.y[-1]
    assert np.abs(V - V[0] - integral).max() <= TOL_RATE_INTEGRAL * V[0], name
    assert np.all(np.diff(V) <= 1e-12 * V[0]), name


def test_gravity_torque_makes_regulation_exact():
    """On the incline the cart needs tau* = -(M_c + m) g sin(psi) = -1.946 N at rest: the
    LQR holds q* exactly; the same gain without tau* settles off q*."""
    robot = pp.load_model("cart_pendulum_incline")
    q_star = np.array([0.0, -0.3])
    lqr = pp.LQR(robot, q_star)
    p = pp.models.CartPendulumInclineParams()
    expected = -(p.cart_mass + p.pendulum_mass) * p.gravity * np.sin(p.incline)
    assert lqr.tau_star[0] == pytest.approx(expected, rel=1e-12)
    np.testing.assert_array_equal(lqr.torque(q_star, np.zeros(2)), lqr.tau_star)
    sol = _run(lqr, q_star + [0.05, 0.1], 12.0 / lqr.decay_rate())
    assert np.abs(sol.y[:2, -1] - q_star).max() <= TOL_CONVERGED

    def no_feedforward(t, x):
        tau = -lqr.K @ np.concatenate([x[:2] - q_star, x[2:]])
        return np.concatenate([x[2:], robot.forward_dynamics(x[:2], x[2:], tau)])

    bad = solve_ivp(no_feedforward, (0.0, 40.0), np.concatenate([q_star, [0, 0]]), rtol=1e-9)
    assert np.abs(bad.y[:2, -1] - q_star).max() > 0.05


@pytest.mark.parametrize("name", ["cart_pendulum_incline", "overhead_crane"])
def test_lyapunov_rate_tends_to_the_quadratic_form(name):
    """Near x*: dV/dt = 2 e^T P f(x) -> -e^T (Q + K^T R K) e (the CARE rearranged); the
    relative gap shrinks linearly with the size of the offset (nonlinear terms)."""
    robot = pp.load_model(name)
    lqr = pp.LQR(robot, _q_star(robot))
    n = robot.n
    d = np.random.default_rng(5).standard_normal(2 * n)
    d /= np.linalg.norm(d)
    gaps = []
    for eps in (1e-2, 1e-3):
        e = eps * d
        q, v = lqr.q_star + e[:n], e[n:]
        quad = -float(e @ (lqr.Q + lqr.K.T @ lqr.R @ lqr.K) @ e)
        gaps.append(abs(lqr.lyapunov_rate(q, v) / quad - 1.0))
        assert lqr.lyapunov(q, v) == pytest.approx(float(e @ lqr.P @ e), rel=1e-12)
    assert gaps[1] <= 0.2 * gaps[0] + 1e-7 and gaps[1] < 1e-2, gaps
    assert lqr.lyapunov(lqr.q_star, np.zeros(n)) == 0.0


def test_controller_protocol_and_set_points():
    robot = pp.load_model("cart_pendulum_incline")
    lqr = pp.LQR(robot, np.zeros(2))
    assert isinstance(lqr, Controller) and isinstance(lqr, SupportsSetpoints)
    assert lqr.state_size == 0
    assert lqr.initial_state(np.zeros(2), np.zeros(2)).shape == (0,)
    tau, xi_dot = lqr.control(np.array([0.1, 0.0]), np.zeros(2), np.zeros(0))
    assert tau.shape == (1,) and xi_dot.shape == (0,)
    new = lqr.with_setpoint([0.0, -0.3])
    assert isinstance(new, pp.LQR) and new is not lqr
    np.testing.assert_array_equal(new.q_star, [0.0, -0.3])
    np.testing.assert_array_equal(new.Q, lqr.Q)
    assert lqr.state_jump(new, np.zeros(0)).shape == (0,)
    with pytest.raises(pp.EquilibriumError, match="pendulum"):
        lqr.with_setpoint([0.4, 0.0])
    with pytest.raises(pp.ConfigurationError, match="q has shape"):
        lqr.torque([0.0], [0.0, 0.0])


def test_bad_weights():
    robot = pp.load_model("cart_pole")
    q0 = np.zeros(2)
    with pytest.raises(pp.ConfigurationError, match=r"weight Q has shape \(3, 3\)"):
        pp.LQR(robot, q0, Q=np.eye(3))
    with pytest.raises(pp.ConfigurationError, match=r"weight R has shape \(2,\)"):
        pp.LQR(robot, q0, R=[1.0, 2.0])
    asym = np.eye(4)
    asym[0, 1] = 0.5
    with pytest.raises(pp.GainError, match="Q must be symmetric"):
        pp.LQR(robot, q0, Q=asym)
    with pytest.raises(pp.GainError, match="Q must be positive semi-definite"):
        pp.LQR(robot, q0, Q=[1.0, -1.0, 1.0, 1.0])
    with pytest.raises(pp.GainError, match="R must be positive definite"):
        pp.LQR(robot, q0, R=0.0)
    with pytest.raises(pp.GainError, match="non-finite"):
        pp.LQR(robot, q0, R=np.nan)
    # diagonal and scalar forms
    lqr = pp.LQR(robot, q0, Q=[10.0, 1.0, 1.0, 1.0], R=0.1)
    np.testing.assert_array_equal(np.diag(lqr.Q), [10.0, 1.0, 1.0, 1.0])
    np.testing.assert_array_equal(lqr.R, [[0.1]])
    with pytest.raises(pp.ConfigurationError, match="tau_max"):
        bryson_weights(robot, 0.1, 1.0, -1.0)


def _decoupled_pendulum_urdf():
    """The cart-pole with its pole hinged on the world instead of on the cart."""
    xml = pp.models.cart_pole()
    old = '<parent link="cart_link"/>\n    <child link="pole_link"/>'
    assert old in xml
    return xml.replace(old, '<parent link="world"/>\n    <child link="pole_link"/>')


@pytest.mark.parametrize(("q_pole", "kind"), [(0.0, "upright"), (np.pi, "hanging")])
def test_unstabilisable_linearisation_names_the_mode(q_pole, kind):
    """A pole the cart cannot move: upright its mode +sqrt(g/l) is unreachable; hanging, the
    undamped +-i sqrt(g/l) is (Re = 0, so not stabilisable either)."""
    robot = pp.Robot.from_urdf(_decoupled_pendulum_urdf())
    assert robot.coordinate_names == ("pole", "cart")
    with pytest.raises(UnstabilisableError, match="cannot be moved by the inputs") as err:
        pp.LQR(robot, [q_pole, 0.0])
    rate = np.sqrt(9.81 / 0.5)
    assert abs(abs(err.value.eigenvalue) - rate) <= 1e-9 * rate, (kind, err.value.eigenvalue)
    assert set(err.value.states) <= {"pole", "pole_dot"} and err.value.states, err.value.states
    assert "pole" in str(err.value) and isinstance(err.value, pp.GainError)


def test_unweighted_imaginary_axis_mode():
    """Q without weight on the cart's position leaves its double integrator (eigenvalue 0)
    unseen: no stabilising CARE solution, said by name."""
    robot = pp.load_model("cart_pole")
    with pytest.raises(UnstabilisableError, match="does not see the mode") as err:
        pp.LQR(robot, np.zeros(2), Q=[1.0, 0.0, 1.0, 1.0])
    assert "cart" in err.value.states
    pp.LQR(robot, np.zeros(2), Q=[1.0, 1e-3, 1.0, 1.0])  # any weight on it is enough


def test_docstring_examples_run():
    result = doctest.testmod(lqrmod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0, result


# ---------------------------------------------------------------------------- engine and viz
@pytest.fixture(scope="module")
def incline_run():
    robot = pp.load_model("cart_pendulum_incline")
    lqr = pp.LQR(robot, np.zeros(2))
    traj = pp.simulate(
        lqr,
        np.array([0.1, -0.2]),
        t_final=10.0,
        solver=pp.Solver(n_out=401),
        setpoints=[(5.0, [0.0, -0.3])],
    )
    return lqr, traj


def test_simulate_runs_the_lqr_like_solve_ivp(incline_run):
    """pp.simulate takes the LQR through the protocol; its run equals a bare solve_ivp of the
    same closed loop, and the set-point change re-solves the CARE at the new q*."""
    lqr, traj = incline_run
    assert traj.success, traj.message
    assert traj.z1 is None and traj.H_d is None and traj.xi.shape == (len(traj.t), 0)
    first, second = traj.segments()
    ref = _run(lqr, np.array([0.1, -0.2]), 5.0)
    np.testing.assert_allclose(first.q[-1], ref.y[:2, -1], rtol=0, atol=1e-7)
    np.testing.assert_allclose(first.tau[-1], lqr.torque(first.q[-1], first.v[-1]), atol=1e-9)
    new = lqr.with_setpoint([0.0, -0.3])
    np.testing.assert_allclose(second.tau[-1], new.torque(second.q[-1], second.v[-1]), atol=1e-9)
    np.testing.assert_allclose(second.q_star[-1], [0.0, -0.3])
    # 5 s after the 0.3 m step at the decay rate 1.27 1/s: e^-6.4 x 0.3 m = 5e-4 m
    assert np.abs(traj.final_error()).max() <= 5e-3, traj.final_error()


def test_plots_of_an_lqr_run(incline_run):
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg", force=True)
    from pidpbc_pin.viz import plots

    lqr, traj = incline_run
    fig = plots.plot_input(traj)
    assert len(fig.axes) == 1 and "tau" in fig.axes[0].get_ylabel()  # no K(q_u) panel
    fig = plots.plot_lyapunov(traj)
    ax = fig.axes[0]
    (line,) = [ln for ln in ax.get_lines() if ln.get_gid() == "V"]
    new = lqr.with_setpoint([0.0, -0.3])
    first, second = traj.segments()
    expected = [lqr.lyapunov(q, v) for q, v in zip(first.q, first.v, strict=True)] + [
        new.lyapunov(q, v) for q, v in zip(second.q, second.v, strict=True)
    ]
    np.testing.assert_allclose(line.get_ydata(), expected, rtol=1e-12, atol=1e-15)
    assert not [ln for ln in ax.get_lines() if ln.get_gid() == "V:increase"]
    assert "V" in ax.get_ylabel()
    assert len(plots.plot_trajectory(traj).axes) == 2 + 2 + 1 + 1
    plots.plot_sweep([traj, traj], ["a", "b"])


def test_meshcat_page_of_an_lqr_run(incline_run):
    """The self-contained meshcat page animates every visual of the robot over the run."""
    import base64
    import math
    import re

    umsgpack = pytest.importorskip("umsgpack")
    from pidpbc_pin.viz import meshcat as vm

    lqr, traj = incline_run
    fps = 10.0
    html = vm.static_html(traj, fps=fps)
    assert vm.external_urls(html) == [] and "<script src" not in html
    found = re.findall(r'pidpbcCommand\("([A-Za-z0-9+/=]*)"\)', html)
    commands = [umsgpack.unpackb(base64.b64decode(b)) for b in found]
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    paths = {a["path"] for a in anim["animations"]}
    geoms = lqr.robot.visual_model.geometryObjects
    assert paths == {f"/meshcat/pinocchio/visuals/{g.name}" for g in geoms}
    frames = int(math.floor(traj.t[-1] * fps + 1e-9)) + 1
    for a in anim["animations"]:
        keys = {tr["name"]: tr for tr in a["clip"]["tracks"]}[".position"]["keys"]
        assert len(keys) == frames
