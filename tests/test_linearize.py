"""Tests of the tangent linearisation (analysis/linearize.py, PIDPBC.linearize/poles).

The analytical Jacobians (Pinocchio's ABA and gravity derivatives) are checked against central
finite differences of the full nonlinear vector fields, against the closed form
A_qq = -M^-1 grad^2 V at rest, and, for the linear systems of Sec. 6.1, against the roots of
the determinant of the polynomial matrix.
"""

from __future__ import annotations

import doctest
import importlib
import sys

import numpy as np
import pytest
from spectra import matched

import pidpbc_pin as pp

# The gains here are chosen for the identities tested, not to stabilise q*: many fail A7 or
# leave a pole in the right half plane, which PIDPBC(...) reports as a GainWarning (that
# warning is tested in test_outcomes.py).
pytestmark = pytest.mark.filterwarnings("ignore::pidpbc_pin.errors.GainWarning")

# the module (the package attribute ``linearize`` is the function)
linmod = importlib.import_module("pidpbc_pin.analysis.linearize")

#: central differences with step H_FD of the nonlinear vector fields, relative to max |A|
#: (measured: at most 5e-10, on the incline without cancellation)
TOL_FD = 1e-7
H_FD = 1e-6
#: the same matrix computed two ways in floating point
TOL_IDENTITY = 1e-10
#: closed-loop eigenvalues against np.roots of the Sec. 6.1 determinant (relative)
TOL_ROOTS = 1e-8
#: |f(x*)| at the equilibrium of a closed loop
TOL_EQUILIBRIUM = 1e-12

PAPER_GAINS = pp.SEC_6_2.gains  # Sec. 6.2
GAINS = {
    "cart_pendulum_incline": PAPER_GAINS,
    "overhead_crane": pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07),
    "inertia_wheel_pendulum": pp.Gains(ke=0.5, ka=0.5, ku=-20.0, KP=0.4, KI=2.0, KD=0.02),
}
#: gains with det K(q*) != 0 for the other models (stability is not needed for the Jacobians)
OTHER_GAINS = pp.Gains(ke=2.0, ka=3.0, ku=-7.0, KP=1.0, KI=2.0, KD=0.3)
MODELS = list(pp.bundled_models())


def _robot(name):
    return pp.load_model(name)


def _q_star(robot):
    """q_u* = 0 (assignable on every bundled model) and q_a* = 0.2 off the origin."""
    q = np.zeros(robot.n)
    q[robot.s :] = 0.2
    return q


def _jacobian_fd(f, x0, h=H_FD):
    J = np.empty((x0.size, x0.size))
    for i in range(x0.size):
        e = np.zeros(x0.size)
        e[i] = h
        J[:, i] = (f(x0 + e) - f(x0 - e)) / (2 * h)
    return J


def _closed_loop_field(ctrl):
    """The full nonlinear closed loop: the exact or filtered PID-PBC on Pinocchio's aba."""
    robot = ctrl.robot
    n, m = robot.n, robot.m

    def f(x):
        q, v, z1 = x[:n], x[n : 2 * n], x[2 * n : 2 * n + m]
        if ctrl.derivative == "exact":
            tau, extra = ctrl.torque(q, v, z1), []
        else:
            z2 = x[2 * n + m :]
            tau = ctrl.torque(q, v, z1, z2)
            extra = [ctrl.filter_b * (ctrl.y_d(q, v) - z2)]
        return np.concatenate([v, robot.forward_dynamics(q, v, tau), ctrl.y_d(q, v)] + extra)

    return f


def _static_field(ctrl):
    """The static form (z1 = initial_integrator(q), eq. z11), state (q, qdot[, z2])."""
    robot = ctrl.robot
    n = robot.n

    def f(x):
        q, v = x[:n], x[n : 2 * n]
        if ctrl.derivative == "exact":
            tau, extra = ctrl.static_torque(q, v), []
        else:
            z2 = x[2 * n :]
            tau = ctrl.static_torque(q, v, z2)
            extra = [ctrl.filter_b * (ctrl.y_d(q, v) - z2)]
        return np.concatenate([v, robot.forward_dynamics(q, v, tau)] + extra)

    return f


def _assert_close(got, expected, tol, what):
    scale = max(1.0, float(np.abs(expected).max()))
    err = float(np.abs(got - expected).max()) / scale
    assert err <= tol, f"{what}: relative error {err:.3g} > {tol:.1g}"


# ---------------------------------------------------------------------------- the plant
@pytest.mark.parametrize("name", MODELS)
def test_plant_linearisation_matches_finite_differences(name):
    robot = _robot(name)
    q_star = _q_star(robot)
    lin = pp.linearize(robot, q_star)
    n, m = robot.n, robot.m
    assert lin.A.shape == (2 * n, 2 * n) and lin.B.shape == (2 * n, m)
    assert lin.A.dtype == np.float64 and not lin.A.flags.writeable
    np.testing.assert_array_equal(lin.tau_star, robot.potential_gradient(q_star)[robot.s :])
    tau = lin.tau_star

    def f(x):
        q, v = x[:n], x[n:]
        return np.concatenate([v, robot.forward_dynamics(q, v, tau)])

    x0 = lin.x_star
    assert np.abs(f(x0)).max() <= TOL_EQUILIBRIUM * max(1.0, np.abs(tau).max()), name
    _assert_close(lin.A, _jacobian_fd(f, x0), TOL_FD, f"{name}: A")
    Bfd = np.empty((2 * n, m))
    for j in range(m):
        e = np.zeros(m)
        e[j] = H_FD
        Bfd[:, j] = (
            np.concatenate(
                [
                    np.zeros(n),
                    robot.forward_dynamics(q_star, 0 * q_star, tau + e)
                    - robot.forward_dynamics(q_star, 0 * q_star, tau - e),
                ]
            )
        ) / (2 * H_FD)
    _assert_close(lin.B, Bfd, TOL_FD, f"{name}: B")


@pytest.mark.parametrize("name", MODELS)
def test_plant_linearisation_closed_form_at_rest(name):
    """At rest (q*, 0, tau*): d qdd/dq = -M^-1 grad^2 V (the dM/dq terms multiply the zero
    net force), d qdd/dqdot = 0, B = M^-1 G: built from crba and the gravity derivatives."""
    robot = _robot(name)
    q_star = _q_star(robot)
    lin = pp.linearize(robot, q_star)
    n, s = robot.n, robot.s
    Minv = np.linalg.inv(robot.mass_matrix(q_star))
    _assert_close(lin.A[n:, :n], -Minv @ robot.potential_hessian(q_star), TOL_IDENTITY, name)
    _assert_close(lin.A[n:, n:], np.zeros((n, n)), TOL_IDENTITY, name)
    _assert_close(lin.A[:n], np.hstack([np.zeros((n, n)), np.eye(n)]), 0.0, name)
    _assert_close(lin.B[n:], Minv[:, s:], TOL_IDENTITY, name)


def test_plant_names_follow_the_paper_order():
    robot = _robot("cart_pendulum_incline")  # URDF order (cart, pendulum), paper (pendulum, cart)
    lin = pp.linearize(robot, np.zeros(2))
    assert lin.state_names == ("pendulum", "cart", "pendulum_dot", "cart_dot")
    assert lin.input_names == ("cart",)
    # the pendulum (first state) is the unstable upright mode; the cart's column is zero
    assert lin.A[2, 0] > 0 and np.all(lin.A[2:, 1] == 0)
    assert lin.decay_rate() < 0


def test_continuous_joints_far_from_the_origin():
    """Continuous joints: minimal coordinates (angles beyond pi) match the tangent space
    in which Pinocchio differentiates; the hanging pendulum (q_u = pi) is stable."""
    robot = _robot("inertia_wheel_pendulum")
    assert robot.joint_kinds == ("continuous", "continuous")
    q_star = np.array([np.pi, 7.0])
    lin = pp.linearize(robot, q_star)
    tau = lin.tau_star

    def f(x):
        return np.concatenate([x[2:], robot.forward_dynamics(x[:2], x[2:], tau)])

    _assert_close(lin.A, _jacobian_fd(f, lin.x_star), TOL_FD, "hanging wheel pendulum")
    pend = lin.A[2, 0]
    assert pend < 0  # restoring torque when hanging
    up = pp.linearize(robot, np.array([0.0, 7.0])).A[2, 0]
    assert up == pytest.approx(-pend, rel=1e-9)  # the same pendulum, upright


def test_equilibrium_is_required():
    robot = _robot("cart_pendulum_incline")
    with pytest.raises(pp.EquilibriumError, match="pendulum") as err:
        pp.linearize(robot, [0.3, 0.0])
    assert err.value.residual > err.value.tolerance
    tau = pp.linearize(robot, [0.0, 0.1]).tau_star
    lin = pp.linearize(robot, [0.0, 0.1], tau_star=tau)
    np.testing.assert_array_equal(lin.tau_star, tau)
    with pytest.raises(pp.EquilibriumError, match="tau_star"):
        pp.linearize(robot, [0.0, 0.1], tau_star=tau + 0.5)
    with pytest.raises(pp.ConfigurationError, match="q_star has shape"):
        pp.linearize(robot, [0.0, 0.1, 0.2])
    with pytest.raises(pp.ConfigurationError, match="tau_star has shape"):
        pp.linearize(robot, [0.0, 0.1], tau_star=[1.0, 2.0])
    with pytest.raises(pp.ConfigurationError, match="pidpbc_pin.Robot"):
        pp.linearize("cart_pole", [0.0, 0.0])


def test_to_statespace():
    control = pytest.importorskip("control", reason="python-control (extra 'control') absent")
    lin = pp.linearize(_robot("overhead_crane"), np.zeros(4))
    sys_ = lin.to_statespace()
    np.testing.assert_array_equal(sys_.A, lin.A)
    np.testing.assert_array_equal(sys_.B, lin.B)
    assert tuple(sys_.state_labels) == lin.state_names
    assert tuple(sys_.input_labels) == ("bridge", "trolley")
    np.testing.assert_allclose(*matched(control.poles(sys_), lin.poles()), rtol=1e-9, atol=1e-12)


def test_to_statespace_without_python_control(monkeypatch):
    lin = pp.linearize(_robot("cart_pole"), np.zeros(2))
    monkeypatch.setitem(sys.modules, "control", None)  # makes `import control` fail
    with pytest.raises(linmod.ControlUnavailable, match=r"pidpbc_pin\[control\]"):
        lin.to_statespace()
    with pytest.raises(ImportError):  # also an ImportError for callers catching that
        lin.to_statespace()


# ---------------------------------------------------------------------------- the closed loop
CASES = [
    (name, cancel, derivative)
    for name in MODELS
    for cancel in (True, False)
    for derivative in ("exact", "filtered")
]


def _controller(name, cancel, derivative, robot=None, **kw):
    robot = robot or _robot(name)
    gains = GAINS.get(name, OTHER_GAINS)
    return pp.PIDPBC(
        robot,
        gains,
        _q_star(robot),
        cancel_potential=cancel,
        derivative=derivative,
        derivative_filter=(20.0, 30.0),
        **kw,
    )


@pytest.mark.parametrize(("name", "cancel", "derivative"), CASES)
def test_closed_loop_linearisation_matches_finite_differences(name, cancel, derivative):
    ctrl = _controller(name, cancel, derivative)
    lin = ctrl.linearize()
    robot = ctrl.robot
    n, m = robot.n, robot.m
    N = 2 * n + (m if derivative == "exact" else 2 * m)
    assert lin.A.shape == (N, N) and lin.B.shape == (N, m) and len(lin.state_names) == N
    np.testing.assert_array_equal(lin.x_star[2 * n : 2 * n + m], ctrl.z1_equilibrium)
    f = _closed_loop_field(ctrl)
    case = f"{name} cancel={cancel} {derivative}"
    assert np.abs(f(lin.x_star)).max() <= TOL_EQUILIBRIUM, case  # x* is the equilibrium
    _assert_close(lin.A, _jacobian_fd(f, lin.x_star), TOL_FD, case)
    # the invariant kappa of eq. z11: L A = 0, m eigenvalues at 0 beside the poles
    assert np.abs(lin.invariant @ lin.A).max() <= TOL_IDENTITY * np.abs(lin.A).max(), case
    full = np.linalg.eigvals(lin.A)
    poles = ctrl.poles()
    assert poles.size == N - m
    zeros = np.sort(np.abs(full))[:m]
    assert zeros.max() <= 1e-8 * np.abs(full).max(), case
    rest = full[np.argsort(np.abs(full))[m:]]
    # paired by distance: the puck's double poles have real parts equal to rounding
    np.testing.assert_allclose(*matched(rest, poles), rtol=1e-7, atol=1e-9, err_msg=case)


@pytest.mark.parametrize(("name", "cancel", "derivative"), CASES[::3])
def test_reduced_system_is_the_static_form(name, cancel, derivative):
    """On the invariant's level set the closed loop is the static form z1 = z1(q) (eq. z11):
    reduced() equals the finite-difference Jacobian of that state feedback."""
    ctrl = _controller(name, cancel, derivative)
    red = ctrl.linearize().reduced()
    assert red.invariant is None and not any(s.startswith("z1_") for s in red.state_names)
    f = _static_field(ctrl)
    case = f"{name} cancel={cancel} {derivative}"
    assert np.abs(f(red.x_star)).max() <= TOL_EQUILIBRIUM, case
    _assert_close(red.A, _jacobian_fd(f, red.x_star), TOL_FD, case)


@pytest.mark.parametrize("cancel", [True, False])
@pytest.mark.parametrize("derivative", ["exact", "filtered"])
def test_non_affine_actuated_potential(cancel, derivative):
    """A spring on the cart makes V_a quadratic (A8 fails): the cancellation term
    H_a = d grad V_a/dq enters the Jacobian, and the two variants differ."""
    robot = pp.Robot.from_urdf(pp.models.cart_pole(), springs={"cart": 3.0})
    ctrl = _controller("cart_pole", cancel, derivative, robot=robot, check_class=cancel)
    assert np.abs(ctrl.z1_equilibrium).max() > 0.1 or cancel  # s_a = k q_a* = 0.6 N
    lin = ctrl.linearize()
    f = _closed_loop_field(ctrl)
    assert np.abs(f(lin.x_star)).max() <= TOL_EQUILIBRIUM
    _assert_close(lin.A, _jacobian_fd(f, lin.x_star), TOL_FD, f"cancel={cancel} {derivative}")
    other = _controller("cart_pole", not cancel, derivative, robot=robot, check_class=False)
    a, b = matched(other.poles(), ctrl.poles())
    assert np.abs(a - b).max() > 0.1


def test_variants_have_the_same_poles_under_A8():
    """With grad V_a = s_a constant, Prop. 4's controller is Prop. 3's (docs/paper-notes.md)."""
    a = pp.PIDPBC(_robot("cart_pendulum_incline"), PAPER_GAINS, [0.0, 0.0]).poles()
    b = pp.PIDPBC(
        _robot("cart_pendulum_incline"), PAPER_GAINS, [0.0, 0.0], cancel_potential=False
    ).poles()
    np.testing.assert_allclose(a, b, rtol=1e-12)


def test_sec62_paper_gains_poles():
    """The paper's Sec. 6.2 gains: exponentially stable, decay 2.171 1/s (both set points);
    the filtered derivative (a = b) has an unstable fast pole at the rate predicted by the
    fast-mode analysis of check_gains, -(b + a (K(q_u*) - k_e)/k_e), for large a."""
    robot = _robot("cart_pendulum_incline")
    for q_star in ([0.0, 0.0], [0.0, -0.3]):
        ctrl = pp.PIDPBC(robot, PAPER_GAINS, q_star)
        poles = ctrl.poles()
        assert poles.size == 4 and np.all(poles.real < 0)
        assert ctrl.linearize().decay_rate() == pytest.approx(2.1705, abs=1e-4)
    for bandwidth, rel in ((1e3, 0.05), (1e4, 0.005)):
        filt = pp.PIDPBC(
            robot,
            PAPER_GAINS,
            [0.0, 0.0],
            derivative="filtered",
            derivative_filter=(bandwidth, bandwidth),
        )
        K0 = filt.nonlinear_gain([0.0, 0.0])[0, 0]
        rate = -(bandwidth + bandwidth * (K0 - PAPER_GAINS.ke) / PAPER_GAINS.ke)
        fastest = filt.poles()[0]
        assert fastest.real > 0 and fastest.imag == 0
        # singular perturbation: the relative error decays as 1/bandwidth (measured 2.3e-2
        # at 1e3 and 2.3e-3 at 1e4)
        assert fastest.real == pytest.approx(rate, rel=rel), bandwidth


def test_sec62_nonlinear_run_decays_at_the_slowest_pole():
    """Along the nonlinear Sec. 6.2 run from q(0) = (20 deg, -0.6 m), the slowest modal
    coordinate w^H (q, qdot) (w its left eigenvector on the static form) decays as
    exp(Re lambda t): its fitted rate on 3-6 s matches the linearisation (measured 2e-5)."""
    robot = _robot("cart_pendulum_incline")
    ctrl = pp.PIDPBC(robot, PAPER_GAINS, [0.0, 0.0])
    tr = pp.simulate(
        ctrl, np.array([np.radians(20.0), -0.6]), t_final=6.0, solver=pp.Solver(n_out=301)
    )
    assert tr.success, tr.message
    red = ctrl.linearize().reduced()
    w, left = np.linalg.eig(red.A.T)
    k = int(np.argmax(w.real))
    modal = np.abs(np.hstack([tr.q, tr.v]) @ left[:, k])
    late = tr.t >= 3.0
    rate = np.polyfit(tr.t[late], np.log(modal[late]), 1)[0]
    assert rate == pytest.approx(w[k].real, rel=1e-3), (rate, w[k])
    assert -w[k].real == pytest.approx(ctrl.linearize().decay_rate(), rel=1e-12)


# ---------------------------------------------------------------------------- Sec. 6.1
def _polynomial_matrix_roots(robot, gains):
    """Roots of det of the Sec. 6.1 polynomial matrix (s = m = 1), with the m_aa entry that
    the printed matrix misses (docs/paper-notes.md)."""
    M = robot.mass_matrix(np.zeros(robot.n))
    S_u = robot.potential_hessian(np.zeros(robot.n))[0, 0]
    m_uu, m_au, m_aa = M[0, 0], M[1, 0], M[1, 1]
    ke, ka, ku = gains.ke, gains.ka, gains.ku
    pid = np.array([gains.KD, gains.KP, gains.KI], dtype=float)
    m0 = (ka - ku) * m_au / m_aa
    P11 = np.array([m_uu, 0.0, S_u])
    P12 = np.array([m_au, 0.0, 0.0])
    P21 = np.array([m_au, 0.0, 0.0]) + pid * m0 / ke
    P22 = np.array([m_aa, 0.0, 0.0]) + pid * ka / ke
    return np.roots(np.polysub(np.polymul(P11, P22), np.polymul(P12, P21)))


@pytest.mark.parametrize(
    "gains",
    [
        pp.Gains(ke=2.0, ka=1.0, ku=-3.0, KP=1.5, KI=0.8, KD=0.4),
        pp.Gains(ke=1.0, ka=2.0, ku=5.0, KP=1.0, KI=1.0, KD=0.1),
        pp.Gains(ke=-1.0, ka=2.0, ku=5.0, KP=1.0, KI=1.0, KD=0.1),
        pp.Gains(ke=0.5, ka=-1.0, ku=3.0, KP=2.0, KI=0.5, KD=0.2),
    ],
)
def test_sec61_poles_are_the_roots_of_the_determinant(gains):
    robot = _robot("two_mass_spring")
    ctrl = pp.PIDPBC(robot, gains, np.zeros(robot.n))
    poles, roots = matched(ctrl.poles(), _polynomial_matrix_roots(robot, gains))
    scale = np.abs(roots).max()
    assert np.abs(poles - roots).max() <= TOL_ROOTS * scale, (gains, poles, roots)
    assert (ctrl.linearize().decay_rate() > 0) == bool(np.all(roots.real < 0))


def test_docstring_examples_run():
    # the code lives in pidpbc_pin.linearization (below the controller); the analysis name
    # re-exports the same objects
    impl = importlib.import_module("pidpbc_pin.linearization")
    assert all(getattr(linmod, name) is getattr(impl, name) for name in linmod.__all__)
    result = doctest.testmod(impl, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0, result
