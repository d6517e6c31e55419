"""Tests of the generic PID-PBC (controller.py) against independent derivations.

Each formula is checked two ways: the generic code (K = ke I + KD Gamma M^-1 G, S from the
drift acceleration and Mdot = C + C^T) against the paper's block formulas (eq. bark0, bfS,
built here from Pinocchio's dM/dq), against the hand-specialised closed forms of Sec. 6.2, and
against finite differences in time along the dynamics.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import pidpbc_pin as pp

# The gains here are chosen for the identities tested, not to stabilise q*: many fail A7 or
# leave a pole in the right half plane, which PIDPBC(...) reports as a GainWarning (that
# warning is tested in test_outcomes.py).
pytestmark = pytest.mark.filterwarnings("ignore::pidpbc_pin.errors.GainWarning")

PAPER_GAINS = pp.SEC_6_2.gains  # Sec. 6.2
# Sec. 6.2 parameters (the bundled model's defaults)
m_p, M_c, ell, psi, g0 = 0.14, 0.44, 0.215, np.deg2rad(20.0), 9.81

#: identities that are exact in floating point (same quantity computed two ways)
TOL_IDENTITY = 1e-9
#: central finite differences in time with step 1e-5 s
TOL_FD = 1e-5


def _states(robot, rng, count=5, vscale=1.0):
    lo, hi = robot.default_domain()
    for _ in range(count):
        yield rng.uniform(lo, hi), vscale * rng.standard_normal(robot.n)


def _gains_for(robot):
    # gains with ke ku < 0 shape an upright pendulum; they need not satisfy A7 for the
    # algebraic identities tested here.
    m = robot.m
    return pp.Gains(ke=2.0, ka=3.0, ku=-7.0, KP=np.eye(m), KI=2 * np.eye(m), KD=0.3 * np.eye(m))


def _equilibrium(robot):
    """q* = 0 is assignable for every bundled model (upright or hanging)."""
    return np.zeros(robot.n)


def _bfS(robot, gains, q, v):
    """S(q, qdot) of eq. bfS, built from the paper's C_mu (eq. Cmuu), D_mu (eq. Dmu)."""
    s, m = robot.s, robot.m
    D = robot.mass_matrix_derivatives(q)  # D[:, :, k] = dM/dq_k
    M = robot.mass_matrix(q)
    m_uu, m_au, m_aa = M[:s, :s], M[s:, :s], M[s:, s:]
    vu, va = v[:s], v[s:]
    KD = np.asarray(gains.KD) * np.eye(m)
    mai = np.linalg.inv(m_aa)
    mus = m_uu - m_au.T @ mai @ m_au
    musi = np.linalg.inv(mus)
    N = mai @ m_au @ musi @ m_au.T @ mai
    E = np.einsum("ijk,j->ik", D[s:, :s, :s], vu)  # grad_{q_u}(m_au qdot_u), (m, s)
    mdot_au = np.einsum("ijk,k->ij", D[s:, :s, :], v)
    A = np.einsum("ijk,j->ik", D[:s, :s, :s], vu)  # grad(m_uu qdot_u)
    C_mu = A - 0.5 * A.T
    B = np.einsum("jik,j->ik", D[s:, :s, :s], va)  # grad(m_au^T qdot_a)
    D_mu = B @ vu - E.T @ va
    grad_Vu = robot.potential_gradient(q)[:s]
    inner = mai @ mdot_au @ vu + N @ (E @ vu) - mai @ m_au @ musi @ (C_mu @ vu + D_mu + grad_Vu)
    return -gains.ku * KD @ inner


def _bark0(robot, gains, q):
    m = robot.m
    m_uu, m_au, m_aa = robot.mass_blocks(q)
    KD = np.asarray(gains.KD) * np.eye(m)
    mai = np.linalg.inv(m_aa)
    mus = m_uu - m_au.T @ mai @ m_au
    N = mai @ m_au @ np.linalg.inv(mus) @ m_au.T @ mai
    return gains.ke * np.eye(m) + gains.ka * KD @ mai + gains.ku * KD @ N


# ---------------------------------------------------------------------------- gains
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(ke=0.0, ka=1.0, ku=2.0), "ke must be finite and nonzero"),
        (dict(ke=1.0, ka=2.0, ku=2.0), "ka and ku must differ"),
        (dict(ke=1.0, ka=float("nan"), ku=2.0), "ka must be finite"),
    ],
)
def test_gains_reject_invalid_scalars(kwargs, match):
    with pytest.raises(pp.GainError, match=match):
        pp.Gains(**kwargs)


def test_gain_matrices_validated(incline):
    with pytest.raises(pp.GainError, match="KP must be positive definite"):
        pp.PIDPBC(incline, pp.Gains(ke=1, ka=1, ku=2, KP=-1.0), [0, 0])
    with pytest.raises(pp.GainError, match=r"KI has shape \(2, 2\); expected a scalar or \(1, 1\)"):
        pp.PIDPBC(incline, pp.Gains(ke=1, ka=1, ku=2, KI=np.eye(2)), [0, 0])
    with pytest.raises(pp.GainError, match="KD must be positive semi-definite"):
        pp.PIDPBC(incline, pp.Gains(ke=1, ka=1, ku=2, KD=-0.1), [0, 0])


def test_singular_gains_at_equilibrium_raise(incline):
    # choose ke so that K(q_u*) = 0 exactly: K = ke + KD (ka/m_aa + ku N)
    g = PAPER_GAINS
    ctrl = pp.PIDPBC(incline, g, [0.0, 0.0])
    K0 = ctrl.nonlinear_gain([0.0, 0.0])[0, 0]
    ke_bad = g.ke - K0
    with pytest.raises(pp.GainError, match=r"det K\(q_u\*\) = .*singular"):
        pp.PIDPBC(incline, g.replace(ke=ke_bad), [0.0, 0.0])


def test_torque_raises_where_K_is_singular(incline):
    ctrl = pp.PIDPBC(incline, PAPER_GAINS, [0.0, 0.0])
    from scipy.optimize import brentq

    qu0 = brentq(lambda x: ctrl.det_gain([x, 0.0]), -0.9, -0.1)  # det K crosses 0 near -21 deg
    with pytest.raises(pp.GainError, match="A5 fails there"):
        ctrl.torque([qu0, 0.0], [0.0, 0.0], [0.0])


# ---------------------------------------------------------------------------- K and S
@pytest.mark.parametrize(
    "name",
    [
        "cart_pendulum_incline",
        "cart_pole",
        "inertia_wheel_pendulum",
        "overhead_crane",
        "spherical_pendulum_puck",
        "two_mass_spring",
    ],
)
def test_generic_K_and_S_equal_eq_bark0_and_bfS(name):
    robot = pp.load_model(name)
    gains = _gains_for(robot)
    ctrl = pp.PIDPBC(robot, gains, _equilibrium(robot))
    rng = np.random.default_rng(1)
    for q, v in _states(robot, rng):
        K = ctrl.nonlinear_gain(q)
        K_ref = _bark0(robot, gains, q)
        assert np.allclose(K, K_ref, rtol=TOL_IDENTITY, atol=TOL_IDENTITY * np.abs(K_ref).max()), (
            name
        )
        S = ctrl.derivative_drift(q, v)
        S_ref = _bfS(robot, gains, q, v)
        scale = max(1.0, np.abs(S_ref).max())
        assert np.allclose(S, S_ref, rtol=1e-8, atol=1e-8 * scale), (name, S, S_ref)


@pytest.mark.parametrize("cancel", [True, False])
@pytest.mark.parametrize(
    "name", ["cart_pendulum_incline", "overhead_crane", "inertia_wheel_pendulum"]
)
def test_exact_derivative_satisfies_the_pid_equation_along_the_dynamics(name, cancel):
    """k_e u + K_P y_d + K_I z1 + K_D dy_d/dt = 0 (eq. pidcon1) with dy_d/dt by central
    differences in time along the closed-loop flow: the law (eq. bark) is exact."""
    robot = pp.load_model(name)
    gains = _gains_for(robot)
    ctrl = pp.PIDPBC(robot, gains, _equilibrium(robot), cancel_potential=cancel)
    rng = np.random.default_rng(2)
    h = 1e-5
    for q, v in _states(robot, rng, count=3, vscale=0.5):
        z1 = rng.standard_normal(robot.m)
        tau = ctrl.torque(q, v, z1)
        qdd = robot.forward_dynamics(q, v, tau)
        # second-order Taylor step of the flow with tau frozen: y_d(t +- h)
        yd_p = ctrl.y_d(q + h * v + 0.5 * h * h * qdd, v + h * qdd)
        yd_m = ctrl.y_d(q - h * v + 0.5 * h * h * qdd, v - h * qdd)
        yd_dot = (yd_p - yd_m) / (2 * h)
        u = ctrl.input_u(q, tau)
        KP, KI, KD = gains.matrices(robot.m)
        residual = gains.ke * u + KP @ ctrl.y_d(q, v) + KI @ z1 + KD @ yd_dot
        scale = np.abs(gains.ke * u).max() + np.abs(KI @ z1).max() + 1.0
        assert np.abs(residual).max() <= TOL_FD * scale, (name, cancel, residual)


def test_paper_sec62_K_has_a_sign_typo(incline):
    """The printed K(q_u) of Sec. 6.2 carries -k_u K_D m cos^2/(...); eq. bark0 gives +."""
    ctrl = pp.PIDPBC(incline, PAPER_GAINS, [0.0, 0.0])
    g = PAPER_GAINS
    for qu in np.linspace(-1.0, 1.0, 9):
        c, sn = np.cos(qu - psi), np.sin(qu - psi)
        frac = g.KD * m_p * c**2 / ((M_c + m_p) * (M_c + m_p * sn**2))
        base = g.ke + g.ka * g.KD / (M_c + m_p)
        K_printed = -g.ku * frac + base
        K_corrected = g.ku * frac + base
        K = ctrl.nonlinear_gain([qu, 0.3])[0, 0]
        assert K == pytest.approx(K_corrected, rel=1e-12)
        assert abs(K - K_printed) == pytest.approx(2 * abs(g.ku) * frac, rel=1e-9)


def test_paper_sec62_S_is_the_prop4_drift(incline):
    """The printed S(q, qdot) of Sec. 6.2 equals the generic drift of the variant without
    cancellation (Prop. 4, which the section applies); dropping its two sin(psi) terms gives
    the drift with cancellation."""
    g = PAPER_GAINS
    c4 = pp.PIDPBC(incline, g, [0.0, 0.0], cancel_potential=False)
    c3 = pp.PIDPBC(incline, g, [0.0, 0.0], cancel_potential=True)
    rng = np.random.default_rng(3)
    for _ in range(6):
        qu, qa, vu, va = rng.uniform(-1.0, 1.0, 4)
        c, sn = np.cos(qu - psi), np.sin(qu - psi)
        mus = m_p * ell**2 - (m_p * ell * c) ** 2 / (M_c + m_p)
        N = m_p * c**2 / ((M_c + m_p) * (M_c + m_p - m_p * c**2))
        common = (
            -m_p * ell / (M_c + m_p) * sn * vu**2
            + N * (-m_p * ell * sn * vu**2)
            + m_p**2 * ell**2 * g0 / (M_c + m_p) / mus * c * np.sin(qu)
        )
        incline_terms = -g.ku * g.KD * N * (
            -(M_c + m_p) * g0 * np.sin(psi)
        ) + g.ka * g.KD * g0 * np.sin(psi)
        S_printed = -g.ku * g.KD * common + incline_terms
        q, v = np.array([qu, qa]), np.array([vu, va])
        assert c4.derivative_drift(q, v)[0] == pytest.approx(S_printed, rel=1e-9, abs=1e-9)
        assert c3.derivative_drift(q, v)[0] == pytest.approx(
            -g.ku * g.KD * common, rel=1e-9, abs=1e-9
        )


def test_paper_sec62_VN_and_kappa(incline):
    ctrl = pp.PIDPBC(incline, PAPER_GAINS, [0.0, 0.0])
    g = PAPER_GAINS
    for qu in (-0.7, 0.2, 1.1):
        VN_paper = m_p * ell / (M_c + m_p) * np.sin(qu - psi)
        VN = incline.coupling_potential([qu])[0]
        assert VN == pytest.approx(VN_paper - m_p * ell / (M_c + m_p) * np.sin(-psi), rel=1e-11)
    # kappa of Sec. 6.2 with q_a* = -0.3: z1 = ka qa + (ka-ku) VN_paper(q_u) + kappa
    qa_star = -0.3
    c2 = ctrl.with_setpoint([0.0, qa_star])
    kappa = -g.ka * qa_star + (g.ka - g.ku) * m_p * ell * np.sin(psi) / (M_c + m_p)
    for q in ([0.3, -0.6], [-0.2, 0.4]):
        z_paper = g.ka * q[1] + (g.ka - g.ku) * m_p * ell / (M_c + m_p) * np.sin(q[0] - psi) + kappa
        assert c2.initial_integrator(q)[0] == pytest.approx(z_paper, rel=1e-10, abs=1e-10)


# ---------------------------------------------------------------------------- equilibrium
def test_non_assignable_equilibrium_names_residual_and_nearest(incline):
    pattern = r"not an assignable.*\|grad V_u\(q_u\*\)\| = .*nearest assignable q_u\* = \[0"
    with pytest.raises(pp.EquilibriumError, match=pattern) as exc:
        pp.PIDPBC(incline, PAPER_GAINS, [0.2, 0.0])
    assert exc.value.nearest is not None and abs(exc.value.nearest[0]) < 1e-8
    assert exc.value.residual == pytest.approx(m_p * g0 * ell * np.sin(0.2), rel=1e-9)


@pytest.mark.parametrize("cancel", [True, False])
@pytest.mark.parametrize("name", ["cart_pendulum_incline", "overhead_crane", "two_mass_spring"])
def test_q_star_is_an_equilibrium(name, cancel):
    """Prop. 2 (and its Prop. 4 counterpart): at (q*, 0) with z1 = z1(q*) of eq. z10, qdd = 0
    and dz1/dt = 0."""
    robot = pp.load_model(name)
    q_star = _equilibrium(robot)
    q_star[robot.s :] = np.linspace(-0.3, 0.2, robot.m)
    ctrl = pp.PIDPBC(robot, _gains_for(robot), q_star, cancel_potential=cancel)
    z1 = ctrl.initial_integrator(q_star)
    tau = ctrl.torque(q_star, np.zeros(robot.n), z1)
    qdd = robot.forward_dynamics(q_star, np.zeros(robot.n), tau)
    assert np.abs(qdd).max() < 1e-10, (name, cancel, qdd)
    if not cancel:
        assert np.allclose(tau, robot.potential_gradient(q_star)[robot.s :])


def test_no_cancellation_requires_A8():
    from pidpbc_pin import models

    plain = pp.load_model("cart_pole")
    # a spring on the actuated joint makes V_a quadratic: A4 still holds, A8 does not
    sprung = pp.Robot.from_urdf(models.cart_pole(), springs={plain.actuated_joints[0]: 3.0})
    with pytest.raises(pp.NotInClassError, match="A8"):
        pp.PIDPBC(sprung, _gains_for(sprung), np.zeros(sprung.n), cancel_potential=False)
    # with cancellation the same robot is fine
    pp.PIDPBC(sprung, _gains_for(sprung), np.zeros(sprung.n), cancel_potential=True)


def test_robot_outside_class_is_refused():
    dp = pp.Robot.from_example_robot_data("double_pendulum", actuated=["joint1"])
    with pytest.raises(pp.NotInClassError, match="A3"):
        pp.PIDPBC(dp, pp.Gains(ke=1, ka=1, ku=2), [0.0, 0.0])


def test_set_point_jump_matches_static_form(incline):
    ctrl = pp.PIDPBC(incline, PAPER_GAINS, [0.0, 0.0])
    new = [0.0, -0.3]
    jump = ctrl.integrator_jump(new)
    q = np.array([0.1, -0.2])
    assert np.allclose(
        ctrl.initial_integrator(q) + jump, ctrl.with_setpoint(new).initial_integrator(q)
    )
    assert jump[0] == pytest.approx(-PAPER_GAINS.ka * (-0.3))


# ---------------------------------------------------------------------------- Lyapunov terms
@pytest.mark.parametrize(
    "name",
    [
        "cart_pendulum_incline",
        "overhead_crane",
        "inertia_wheel_pendulum",
        "spherical_pendulum_puck",
    ],
)
def test_Md_is_the_kinetic_part_of_U(name):
    """eq. rhs: 1/2 qdot^T M_d qdot = ke[ka H_a + ku (H_u - V_u)] + 1/2 |y_d|^2_KD."""
    robot = pp.load_model(name)
    gains = _gains_for(robot)
    ctrl = pp.PIDPBC(robot, gains, _equilibrium(robot))
    rng = np.random.default_rng(4)
    KD = gains.matrices(robot.m)[2]
    for q, v in _states(robot, rng):
        H_u, H_a = robot.storage_functions(q, v)
        kin_u = H_u - robot.unactuated_potential(q[: robot.s])
        yd = ctrl.y_d(q, v)
        rhs = gains.ke * (gains.ka * H_a + gains.ku * kin_u) + 0.5 * yd @ KD @ yd
        lhs = 0.5 * v @ ctrl.desired_inertia(q) @ v
        assert lhs == pytest.approx(rhs, rel=1e-10, abs=1e-10), name


@pytest.mark.parametrize("cancel", [True, False])
def test_U_equals_H_d_up_to_a_constant(incline, cancel):
    ctrl = pp.PIDPBC(incline, PAPER_GAINS, [0.0, -0.1], cancel_potential=cancel)
    rng = np.random.default_rng(5)
    diffs = []
    for q, v in _states(incline, rng):
        z1 = ctrl.initial_integrator(q)
        diffs.append(ctrl.storage(q, v, z1) - ctrl.lyapunov(q, v))
    if cancel:
        assert np.abs(diffs).max() < 1e-9
    else:
        assert np.ptp(diffs) < 1e-9


def test_check_gains_on_the_paper_example(incline):
    ctrl = pp.PIDPBC(incline, PAPER_GAINS, [0.0, 0.0])
    full = ctrl.check_gains(samples=128)
    # on the full circle det K changes sign (at about -21 deg and 61 deg) and M_d loses
    # definiteness: the paper's "always satisfying A5 and A7" holds on an operating range only
    assert not full["A5"].holds
    assert "changes sign" in full["A5"].message
    assert not full["A7"].holds
    assert not full["Lemma1"].holds  # ku < 0 < ke, ka
    op = ctrl.check_gains(samples=128, domain={"pendulum": (-0.3, 0.9)})
    assert op["A5"].holds and op["A5"].residual > 0.1
    assert op["A7"].holds, op["A7"].message
    assert op.lyapunov_stable


# ---------------------------------------------------------------------------- Sec. 6.1
def _closed_loop_jacobian(ctrl, static=True, h=1e-6):
    robot = ctrl.robot
    n = robot.n

    def f(x):
        q, v = x[:n], x[n : 2 * n]
        if static:
            tau = ctrl.static_torque(q, v)
            return np.concatenate([v, robot.forward_dynamics(q, v, tau)])
        z1 = x[2 * n :]
        tau = ctrl.torque(q, v, z1)
        return np.concatenate([v, robot.forward_dynamics(q, v, tau), ctrl.y_d(q, v)])

    x0 = np.concatenate(
        [ctrl.q_star, np.zeros(n)] + ([] if static else [ctrl.initial_integrator(ctrl.q_star)])
    )
    J = np.empty((x0.size, x0.size))
    for i in range(x0.size):
        e = np.zeros(x0.size)
        e[i] = h
        J[:, i] = (f(x0 + e) - f(x0 - e)) / (2 * h)
    return J


def _polynomial_matrix_roots(robot, gains, printed=False):
    """Roots of det of the polynomial matrix of Sec. 6.1 (s = m = 1 here)."""
    M = robot.mass_matrix(np.zeros(robot.n))
    Sm = robot.potential_hessian(np.zeros(robot.n))
    m_uu, m_au, m_aa = M[0, 0], M[1, 0], M[1, 1]
    S_u = Sm[0, 0]
    ke, ka, ku, KP, KI, KD = gains.ke, gains.ka, gains.ku, gains.KP, gains.KI, gains.KD
    m0 = (ka - ku) * m_au / m_aa
    pid = np.array([KD, KP, KI], dtype=float)
    P11 = np.array([m_uu, 0.0, S_u])
    P12 = np.array([m_au, 0.0, 0.0])
    P21 = np.array([m_au, 0.0, 0.0]) + pid * m0 / ke
    P22 = (0.0 if printed else 1.0) * np.array([m_aa, 0.0, 0.0]) + pid * ka / ke
    det = np.polysub(np.polymul(P11, P22), np.polymul(P12, P21))
    return np.roots(det)


def _sort(z):
    return np.array(sorted(np.asarray(z, dtype=complex), key=lambda c: (round(c.real, 6), c.imag)))


@pytest.mark.parametrize(
    "gains",
    [
        pp.Gains(ke=2.0, ka=1.0, ku=-3.0, KP=1.5, KI=0.8, KD=0.4),
        pp.Gains(ke=1.0, ka=2.0, ku=5.0, KP=1.0, KI=1.0, KD=0.1),
        pp.Gains(ke=-1.0, ka=2.0, ku=5.0, KP=1.0, KI=1.0, KD=0.1),
        pp.Gains(ke=0.5, ka=-1.0, ku=3.0, KP=2.0, KI=0.5, KD=0.2),
    ],
)
def test_sec61_linear_closed_loop_eigenvalues_are_the_roots_of_det(gains):
    robot = pp.load_model("two_mass_spring")
    ctrl = pp.PIDPBC(robot, gains, np.zeros(robot.n))
    roots = _polynomial_matrix_roots(robot, gains)
    eig_static = np.linalg.eigvals(_closed_loop_jacobian(ctrl, static=True))
    assert np.allclose(_sort(eig_static), _sort(roots), rtol=1e-5, atol=1e-6)
    # the integrator form has the same eigenvalues plus 0 (the invariant kappa of eq. z11)
    eig_int = np.linalg.eigvals(_closed_loop_jacobian(ctrl, static=False))
    zero = int(np.argmin(np.abs(eig_int)))
    assert abs(eig_int[zero]) < 1e-6
    assert np.allclose(_sort(np.delete(eig_int, zero)), _sort(roots), rtol=1e-5, atol=1e-6)
    # stability matches Hurwitzness: simulate the linear closed loop from a small offset
    hurwitz = bool(np.all(roots.real < 0))
    q0 = np.array([0.05, -0.02])

    def rhs(t, x):
        q, v = x[:2], x[2:]
        return np.concatenate([v, robot.forward_dynamics(q, v, ctrl.static_torque(q, v))])

    slowest = float(np.max(roots.real))
    t_end = min(40.0, 8.0 / max(abs(slowest), 0.05))
    sol = solve_ivp(rhs, (0.0, t_end), np.concatenate([q0, np.zeros(2)]), rtol=1e-9, atol=1e-12)
    decayed = np.linalg.norm(sol.y[:, -1]) < 0.1 * np.linalg.norm(sol.y[:, 0])
    assert decayed == hurwitz, (gains, roots)


def test_sec61_printed_polynomial_matrix_misses_m_aa():
    robot = pp.load_model("two_mass_spring")
    gains = pp.Gains(ke=2.0, ka=1.0, ku=-3.0, KP=1.5, KI=0.8, KD=0.4)
    ctrl = pp.PIDPBC(robot, gains, np.zeros(robot.n))
    eig = _sort(np.linalg.eigvals(_closed_loop_jacobian(ctrl, static=True)))
    printed = _sort(_polynomial_matrix_roots(robot, gains, printed=True))
    assert not np.allclose(eig, printed, rtol=1e-3)


def test_sec61_linear_lyapunov_matrix(incline):
    robot = pp.load_model("two_mass_spring")
    gains = pp.Gains(ke=2.0, ka=1.0, ku=-3.0, KP=1.5, KI=0.8, KD=0.4)
    ctrl = pp.PIDPBC(robot, gains, np.zeros(robot.n))
    M = robot.mass_matrix(np.zeros(2))
    S_u = robot.potential_hessian(np.zeros(2))[0, 0]
    m0 = (gains.ka - gains.ku) * M[1, 0] / M[1, 1]
    P = np.array(
        [
            [gains.ke * gains.ku * S_u + m0 * gains.KI * m0, gains.ka * m0 * gains.KI],
            [gains.ka * gains.KI * m0, gains.ka**2 * gains.KI],
        ]
    )
    rng = np.random.default_rng(6)
    for _ in range(4):
        q = rng.standard_normal(2) * 0.1
        assert ctrl.desired_potential(q) - ctrl.desired_potential(np.zeros(2)) == pytest.approx(
            0.5 * q @ P @ q, rel=1e-9, abs=1e-12
        )


# ---------------------------------------------------------------------------- filtered derivative
def test_filtered_derivative_law_and_rates(incline):
    ctrl = pp.PIDPBC(
        incline, PAPER_GAINS, [0.0, 0.0], derivative="filtered", derivative_filter=(40.0, 60.0)
    )
    q, v, z1, z2 = np.array([0.1, 0.2]), np.array([0.3, -0.1]), np.array([0.05]), np.array([0.2])
    yd = ctrl.y_d(q, v)
    g = PAPER_GAINS
    u = -(g.KP * yd + g.KI * z1 + g.KD * 40.0 * (yd - z2)) / g.ke
    tau = u + incline.potential_gradient(q)[1:]
    assert np.allclose(ctrl.torque(q, v, z1, z2), tau)
    dz1, dz2 = ctrl.controller_rates(q, v, z1, z2)
    assert np.allclose(dz1, yd) and np.allclose(dz2, 60.0 * (yd - z2))
    with pytest.raises(pp.ConfigurationError, match="needs the filter state z2"):
        ctrl.torque(q, v, z1)
    report = ctrl.check_gains(samples=8)
    assert report["A5"].holds  # not needed by the filtered form
    # K < 0 < ke near the upright position: the fast mode of the filter grows
    assert not report["filter"].holds


def test_bad_state_input_is_named(incline):
    ctrl = pp.PIDPBC(incline, PAPER_GAINS, [0.0, 0.0])
    with pytest.raises(pp.ConfigurationError, match=r"q has shape \(3,\); expected \(2,\)"):
        ctrl.torque([0, 0, 0], [0, 0], [0])
    with pytest.raises(pp.ConfigurationError, match="non-finite"):
        ctrl.torque([np.nan, 0], [0, 0], [0])
    with pytest.raises(pp.ConfigurationError, match="derivative must be"):
        pp.PIDPBC(incline, PAPER_GAINS, [0.0, 0.0], derivative="numerical")


# ---------------------------------------------------------------------------- kernels
@pytest.mark.parametrize("cancel", [True, False])
@pytest.mark.parametrize(
    "name", ["cart_pendulum_incline", "overhead_crane", "inertia_wheel_pendulum", "two_mass_spring"]
)
def test_the_torque_is_the_numpy_oracle(name, cancel):
    """The compiled law (pidpbc_pin.law) against tests/law_oracle.py at equilibria of the
    bundled models (springs included), to 1e-10."""
    import law_oracle

    robot = pp.load_model(name)
    ctrl = pp.PIDPBC(robot, _gains_for(robot), _equilibrium(robot), cancel_potential=cancel)
    rng = np.random.default_rng(7)
    for q, v in _states(robot, rng, count=4):
        z1 = rng.standard_normal(robot.m)
        tau_c, det_c, yd_c = ctrl._torque_exact(q, v, z1)
        tau_n, det_n, yd_n = law_oracle.torque(
            robot, ctrl.gains, ctrl.KP, ctrl.KI, ctrl.KD, q, v, z1, cancel
        )
        assert np.allclose(tau_c, tau_n, rtol=1e-10, atol=1e-10)
        assert det_c == pytest.approx(det_n, rel=1e-10)
        assert np.allclose(yd_c, ctrl.y_d(q, v), rtol=1e-12, atol=1e-12)
        tau, yd, det = ctrl.evaluate(q, v, z1)
        assert np.allclose(tau, tau_c) and det == pytest.approx(det_c)


def test_filter_condition_holds_when_K_and_ke_share_their_sign():
    crane = pp.load_model("overhead_crane")
    gains = pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07)
    ctrl = pp.PIDPBC(
        crane, gains, np.zeros(4), derivative="filtered", derivative_filter=(200.0, 200.0)
    )
    report = ctrl.check_gains(samples=32)
    assert report["filter"].holds and report["filter"].residual > 0.1, report["filter"].message


def test_with_setpoint_keeps_the_subclass(incline):
    class Logged(pp.PIDPBC):
        pass

    ctrl = Logged(incline, PAPER_GAINS, [0.0, 0.0])
    assert type(ctrl.with_setpoint([0.0, -0.3])) is Logged
