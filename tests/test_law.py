"""The compiled law (:mod:`pidpbc_pin.law`) against a NumPy oracle, ``pin.aba``, finite
differences and the closed form of eq. (15) [bark0], on every bundled model.

Each entry point (the one-state torque, the closed-loop field and its stacked form, the
sampled tick and the held tick of the stepper, the filtered variant, the recorded terms at N
states, the model's and the LQR's acceleration) is checked to a stated relative tolerance:
``|a - b|_inf <= RTOL * max(|b|_inf, 1)``. The oracle (``tests/law_oracle.py``) is NumPy's
``solve`` on Pinocchio's M, C, grad V, written as the paper writes the law.
"""

from __future__ import annotations

import functools
import importlib
import re
import warnings
from pathlib import Path

import law_oracle as oracle
import numba
import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import law, models

#: relative tolerance of a compiled term against the NumPy oracle or pin.aba: both are
#: backward-stable solves of systems whose condition numbers stay below 1e3 on these samples,
#: so they agree to a few hundred eps (measured: below 2e-14)
RTOL = 1e-12
#: central differences of step H: truncation O(H^2) and rounding O(eps / H) near 1e-10
H = 1e-5
FD_RTOL = 1e-7
BUNDLED = sorted(models.MODELS)
TRIALS = 20


def _close(a, b, rtol=RTOL):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = max(float(np.abs(b).max(initial=0.0)), 1.0)
    return float(np.abs(a - b).max(initial=0.0)) <= rtol * scale


def _gains(rng, m):
    ke, ka, ku = rng.uniform(0.5, 2.0), rng.uniform(0.5, 2.0), rng.uniform(-9.0, 9.0)
    KP = np.diag(rng.uniform(0.5, 2.0, m))
    KI = np.diag(rng.uniform(0.5, 2.0, m))
    B = rng.normal(0.0, 0.4, (m, m))
    KD = B @ B.T  # symmetric positive semi-definite, as Gains asks
    return pp.Gains(ke=ke, ka=ka, ku=ku, KP=KP, KI=KI, KD=KD), KP, KI, KD


def _cases(name, seed):
    """(robot, gains, KP, KI, KD, cancel, P, q, v, z1) at seeded random states and gains."""
    robot = pp.load_model(name)
    n, s, m = robot.n, robot.s, robot.m
    rng = np.random.default_rng(seed)
    for trial in range(TRIALS):
        g, KP, KI, KD = _gains(rng, m)
        cancel = trial % 2 == 0
        P = law.pack(s, cancel, g.ke, g.ka, g.ku, 0.0, 3.0, KP, KI, KD, robot.velocity_index)
        q, v, z1 = rng.uniform(-1, 1, n), rng.normal(0, 1, n), rng.normal(0, 1, m)
        yield robot, g, KP, KI, KD, cancel, P, q, v, z1


@pytest.fixture(scope="module", autouse=True)
def _compiled():
    law.load()


@pytest.mark.parametrize("name", BUNDLED)
def test_torque_is_the_oracle(name):
    for robot, g, KP, KI, KD, cancel, P, q, v, z1 in _cases(name, 1):
        tau, det, yd = law.torque(*robot.pinocchio_terms(q, v), v, z1, P)
        tau_o, det_o, yd_o = oracle.torque(robot, g, KP, KI, KD, q, v, z1, cancel)
        assert _close(tau, tau_o) and _close(yd, yd_o), (name, q, v, tau - tau_o)
        assert _close(det, det_o), (name, det, det_o)


@pytest.mark.parametrize("name", BUNDLED)
def test_terms_at_many_states_are_the_oracle(name):
    """evaluate_many (the recorded signals, nonlinear_gain, derivative_drift) at N = 20
    stacked states: K, S, y_d, tau, det K, M^-1 G, a, grad V and the storages' quadratic
    forms."""
    cases = list(_cases(name, 2))
    robot, P = cases[0][0], cases[0][6]
    n, s, m = robot.n, robot.s, robot.m
    for cancel in (True, False):  # one parameter array for the stack: gains of case 0
        g, KP, KI, KD = cases[0][1:5]
        P = law.pack(s, cancel, g.ke, g.ka, g.ku, 0.0, 3.0, KP, KI, KD, robot.velocity_index)
        terms = [robot.pinocchio_terms(c[7], c[8]) for c in cases]
        MU, C, G, SPR = (np.array([t[i] for t in terms]) for i in range(4))
        Q, V, Z = (np.array([c[i] for c in cases]) for i in (7, 8, 9))
        N = len(cases)
        out = (
            np.empty((N, m)), np.empty(N), np.empty((N, m)), np.empty((N, m, m)),
            np.empty((N, n, m)), np.empty((N, n)), np.empty((N, n)), np.empty((N, 2)),
            np.empty((N, m)),
        )  # fmt: skip
        law.evaluate_many(MU, C, G, SPR, V, Z, P, True, out)
        tau, det, yd, K, Y, a, gv, quad, S = out
        for k in range(N):
            T = oracle.terms(robot, g.ke, g.ka, g.ku, KD, Q[k], V[k], cancel)
            tau_o, det_o, _ = oracle.torque(robot, g, KP, KI, KD, Q[k], V[k], Z[k], cancel)
            for got, want in (
                (tau[k], tau_o), (det[k], det_o), (yd[k], T.y_d), (K[k], T.K), (S[k], T.S),
                (Y[k], T.Y), (a[k], T.a), (gv[k], T.grad_V),
            ):  # fmt: skip
                assert _close(got, want), (name, k, got, want)
            vu, e = V[k, :s], T.X @ V[k, :s] + V[k, s:]
            M = T.M
            mus = M[:s, :s] - M[s:, :s].T @ T.X
            assert _close(quad[k], [0.5 * vu @ mus @ vu, 0.5 * e @ M[s:, s:] @ e]), (name, k)


@pytest.mark.parametrize("name", BUNDLED)
def test_gain_is_the_closed_form_of_eq_bark0(name):
    """K(q_u) = k_e I + K_D Gamma M^-1 G (the law) equals eq. (15) [bark0] written with the
    block inverse of M."""
    for robot, g, _, _, KD, _, _, q, _, _ in _cases(name, 3):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", pp.GainWarning)
            ctrl = pp.PIDPBC(robot, g, np.zeros(robot.n), check_class=False)
        K = ctrl.nonlinear_gain(q)
        assert _close(K, oracle.gain_closed_form(robot, g.ke, g.ka, g.ku, KD, q)), name
        assert ctrl.det_gain(q) == pytest.approx(np.linalg.det(K), rel=RTOL)
        break  # one controller a model: its construction is the cost


def _fd_along_motion(f, q, v, a):
    """d/dt f(q(t), qdot(t)) at t = 0 along qdot = v, qddot = a, by central differences."""
    return (f(q + H * v, v + H * a) - f(q - H * v, v - H * a)) / (2 * H)


@pytest.mark.parametrize("name", BUNDLED)
def test_drift_is_the_derivative_of_y_d_along_the_motion_at_u_0(name):
    """S = K_D dy_d/dt along the free motion u = 0 (tau = grad V_a with cancellation, 0
    without), qdd by pin.aba (eq. (16) [bfS])."""
    rng = np.random.default_rng(4)
    robot = pp.load_model(name)
    n, s, m = robot.n, robot.s, robot.m
    g, KP, KI, KD = _gains(rng, m)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pp.GainWarning)
        ctrls = [
            pp.PIDPBC(robot, g, np.zeros(n), cancel_potential=c, check_class=False)
            for c in (True, False)
        ]  # fmt: skip
    for trial in range(6):
        ctrl = ctrls[trial % 2]
        q, v = rng.uniform(-1, 1, n), rng.normal(0, 1, n)
        tau0 = robot.potential_gradient(q)[s:] if ctrl.cancel_potential else np.zeros(m)
        a = robot.forward_dynamics(q, v, tau0)
        dyd = _fd_along_motion(ctrl.y_d, q, v, a)
        assert _close(ctrl.derivative_drift(q, v), KD @ dyd, FD_RTOL), (name, trial)


@pytest.mark.parametrize("name", BUNDLED)
def test_y_d_is_the_gradient_of_the_coupling_potential(name):
    """y_d = k_a qdot_a + (k_a - k_u) (dV_N/dq_u) qdot_u with dV_N/dq_u = m_aa^-1 m_au (eq.
    (22) [dotvn]): the law's y_d against central differences of the quadrature V_N."""
    rng = np.random.default_rng(5)
    robot = pp.load_model(name)
    n, s, m = robot.n, robot.s, robot.m
    g = pp.Gains(ke=1.0, ka=1.5, ku=-3.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pp.GainWarning)
        ctrl = pp.PIDPBC(robot, g, np.zeros(n), check_class=False)
    for _ in range(3):
        q, v = rng.uniform(-0.8, 0.8, n), rng.normal(0, 1, n)
        J = np.empty((m, s))
        for j in range(s):
            e = np.zeros(s)
            e[j] = H
            J[:, j] = (
                robot.coupling_potential(q[:s] + e) - robot.coupling_potential(q[:s] - e)
            ) / (2 * H)
        want = g.ka * v[s:] + (g.ka - g.ku) * J @ v[:s]
        assert _close(ctrl.y_d(q, v), want, FD_RTOL), name


@pytest.mark.parametrize("name", BUNDLED)
def test_field_is_the_law_and_pin_aba(name):
    """field (one state) and field_many (the stack): (qdot, qdd, y_d) with tau of the oracle
    and qdd of pin.aba under it; (q, det K) left in the parameters' tail."""
    cases = list(_cases(name, 6))
    robot = cases[0][0]
    n = robot.n
    if robot.has_springs:
        pytest.skip("the field serves models without springs (model_field is None there)")
    for robot, g, KP, KI, KD, cancel, P, q, v, z1 in cases:
        Mu, C, gp, _ = robot.pinocchio_terms(q, v)
        x = np.concatenate([q, v, z1])
        dx, ok = law.field(Mu, C, gp, x, P)
        tau_o, det_o, yd_o = oracle.torque(robot, g, KP, KI, KD, q, v, z1, cancel)
        assert ok == (abs(det_o) > 0.0)
        assert np.array_equal(dx[:n], v) and _close(dx[2 * n :], yd_o), name
        assert _close(dx[n : 2 * n], _aba_no_springs(robot, q, v, tau_o)), name
        assert np.array_equal(P[-n - 1 : -1], q) and _close(P[-1], det_o), name
        # the stack: three rows, the same state in the middle
        X = np.array([x, x, x])
        out, okm = np.empty_like(X), np.empty(3, dtype=np.bool_)
        MU, CC, GG = (np.array([t] * 3) for t in (Mu, C, gp))
        law.field_many(MU, CC, GG, X, P, out, okm)
        assert okm.tolist() == [ok] * 3 and all(_close(row, dx) for row in out), name


def _aba_no_springs(robot, q, v, tau):
    """qdd by pin.aba of the Pinocchio model itself (the field has no springs)."""
    import pinocchio as pin

    force = np.zeros(robot.n)
    force[robot.s :] = tau
    qp = robot.configuration(q)
    vp, fp = robot.to_tangent(v), robot.to_tangent(force)
    return np.array(pin.aba(robot.model, robot.data, qp, vp, fp))[robot.velocity_index]


@functools.cache
def _model_acceleration():
    """qdd (n,) paper order, M qdd + C qdot + grad V = G tau, by the law's own steps
    (:func:`law.gather`, :func:`law.acceleration`) compiled into one call; H = ``[s, idx]``."""
    law.load()

    @numba.njit
    def model_acceleration(Mu, Cp, gp, spring, v, tau, H):
        n = Mu.shape[0]
        s = int(H[0])
        w = law.workspace(n, s)
        law.gather(Mu, Cp, gp, spring, H, 1, True, w)
        qdd = np.empty(n)
        law.acceleration(v, tau, s, w, qdd)
        return qdd

    return model_acceleration


@pytest.mark.parametrize("name", BUNDLED)
def test_model_acceleration_is_pin_aba(name):
    """law.acceleration (the model in the compiled fields), springs included, is pin.aba's."""
    robot = pp.load_model(name)
    H_ = np.concatenate([[robot.s], robot.velocity_index]).astype(float)
    rng = np.random.default_rng(7)
    for _ in range(TRIALS):
        q, v, tau = (
            rng.uniform(-1, 1, robot.n),
            rng.normal(0, 1, robot.n),
            rng.normal(0, 3, robot.m),
        )
        qdd = _model_acceleration()(*robot.pinocchio_terms(q, v), v, tau, H_)
        assert _close(qdd, robot.forward_dynamics(q, v, tau)), name


@pytest.mark.parametrize("name", BUNDLED)
def test_ticks_are_tustin_and_the_oracle(name):
    """tick: y_k, z_k = z_{k-1} + T/2 (y_{k-1} + y_k), tau at z_k; held_tick: tau at z_{k-1}
    too."""
    T = 1e-3
    for robot, g, KP, KI, KD, cancel, P, q, v, z_prev in _cases(name, 8):
        y_prev = np.full(robot.m, 0.3)
        terms = robot.pinocchio_terms(q, v)
        tau, det, z, y = law.tick(*terms, v, z_prev, y_prev, 0.5 * T, P)
        _, _, y_o = oracle.torque(robot, g, KP, KI, KD, q, v, z_prev, cancel)
        z_o = oracle.tustin(z_prev, y_prev, y_o, T)
        tau_o, det_o, _ = oracle.torque(robot, g, KP, KI, KD, q, v, z_o, cancel)
        assert _close(y, y_o) and _close(z, z_o) and _close(tau, tau_o), name
        assert _close(det, det_o), name
        held, z2, tau2 = law.held_tick(*terms, v, z_prev, y_prev, 0.5 * T, P)
        held_o = oracle.torque(robot, g, KP, KI, KD, q, v, z_prev, cancel)[0]
        assert _close(held, held_o) and _close(z2, z_o) and _close(tau2, tau_o), name


@pytest.mark.parametrize("name", BUNDLED)
def test_filtered_is_the_oracle(name):
    """Eq. (17) [appdif] at one state and at a stack of states."""
    cases = list(_cases(name, 9))
    rng = np.random.default_rng(9)
    for robot, g, KP, KI, KD, cancel, P, q, v, z1 in cases:
        z2 = rng.normal(0, 1, robot.m)
        Mu, _, gp, spring = robot.pinocchio_terms(q, v)
        tau, yd = law.filtered(Mu, gp, spring, v, z1, z2, P)
        want = oracle.filtered_torque(robot, g, KP, KI, KD, 3.0, q, v, z1, z2, cancel)
        assert _close(tau, want), name
        assert _close(yd, oracle.terms(robot, g.ke, g.ka, g.ku, KD, q, v).y_d), name
        tau_m, yd_m = np.empty((2, robot.m)), np.empty((2, robot.m))
        law.filtered_many(
            np.array([Mu, Mu]), np.array([gp, gp]), np.array([spring, spring]),
            np.array([v, v]), np.array([z1, z1]), np.array([z2, z2]), P, tau_m, yd_m,
        )  # fmt: skip
        assert _close(tau_m[1], want) and _close(yd_m[0], yd), name


@pytest.mark.parametrize("name", BUNDLED)
def test_lqr_field_is_its_law_and_pin_aba(name):
    rng = np.random.default_rng(10)
    robot = pp.load_model(name)
    n, m = robot.n, robot.m
    K = rng.normal(0, 1, (m, 2 * n))
    tau_star, q_star = rng.normal(0, 1, m), rng.uniform(-0.5, 0.5, n)
    H_ = law.pack_lqr(robot.s, robot.velocity_index, tau_star, q_star, K)
    for _ in range(TRIALS):
        q, v = rng.uniform(-1, 1, n), rng.normal(0, 1, n)
        x = np.concatenate([q, v])
        tau = tau_star - K @ (x - np.concatenate([q_star, np.zeros(n)]))
        assert _close(law.lqr_torque(x, H_), tau), name
        Mu, C, gp, _ = robot.pinocchio_terms(q, v)
        dx, ok = law.lqr_field(Mu, C, gp, x, H_)
        assert ok and np.array_equal(dx[:n], v), name
        assert _close(dx[n:], _aba_no_springs(robot, q, v, tau)), name
        out, okm = np.empty((1, 2 * n)), np.empty(1, dtype=np.bool_)
        law.lqr_field_many(Mu[None], C[None], gp[None], x[None], H_, out, okm)
        assert okm[0] and _close(out[0], dx), name


def test_solve_is_numpy_and_names_a_singular_matrix_by_nan():
    rng = np.random.default_rng(11)
    for p in (1, 2, 3, 5):
        A = rng.normal(0, 1, (p, p))
        B = rng.normal(0, 1, (p, 2))
        x, a = B.copy(), A.copy()
        det = law.solve(a, x)
        assert _close(x, np.linalg.solve(A, B), 1e-10) and det == pytest.approx(np.linalg.det(A))
    a, x = np.array([[1.0, 2.0], [2.0, 4.0]]), np.ones((2, 1))
    assert law.solve(a, x) == 0.0 and np.isnan(x).all()


def test_the_public_methods_are_the_law():
    """PIDPBC.torque, y_d, nonlinear_gain, derivative_drift, sampled_update and the
    stepper's step on the Sec. 6.2 controller: the oracle's numbers."""
    ctrl = pp.SEC_6_2.controller()
    robot, g = ctrl.robot, ctrl.gains
    q, v, z1 = np.array([0.3, -0.6]), np.array([0.1, 0.2]), np.array([0.05])
    tau_o, _, yd_o = oracle.torque(robot, g, ctrl.KP, ctrl.KI, ctrl.KD, q, v, z1)
    T_o = oracle.terms(robot, g.ke, g.ka, g.ku, ctrl.KD, q, v)
    assert _close(ctrl.torque(q, v, z1), tau_o) and _close(ctrl.y_d(q, v), yd_o)
    assert _close(ctrl.nonlinear_gain(q), T_o.K) and _close(ctrl.derivative_drift(q, v), T_o.S)
    tau, xi, y = ctrl.sampled_update(q, v, z1, 1e-3, np.array([0.2]))
    z_o = oracle.tustin(z1, np.array([0.2]), yd_o, 1e-3)
    assert _close(xi, z_o) and _close(y, yd_o)
    assert _close(tau, oracle.torque(robot, g, ctrl.KP, ctrl.KI, ctrl.KD, q, v, z_o)[0])
    stepper = ctrl.discrete(1e-3)
    stepper.reset(q)
    z0 = ctrl.initial_integrator(q)
    assert _close(
        stepper.step(q, v), oracle.torque(robot, g, ctrl.KP, ctrl.KI, ctrl.KD, q, v, z0)[0]
    )


def test_each_equation_row_names_a_function_that_exists():
    """docs/equations.md: every ``pidpbc_pin.module.name[.member]`` it names resolves, and
    the law's equations (11)-(17) point into pidpbc_pin.law (one hop to the code)."""
    text = (Path(__file__).parent.parent / "docs" / "equations.md").read_text()
    names = set(re.findall(r"`(pidpbc_pin(?:\.\w+)+)`", text))
    assert len(names) > 15
    for name in sorted(names):
        parts = name.split(".")
        for cut in range(len(parts), 0, -1):  # the longest importable module prefix
            try:
                obj = importlib.import_module(".".join(parts[:cut]))
            except ImportError:
                continue
            break
        for attr in parts[cut:]:
            assert hasattr(obj, attr), f"{name}: no {attr}"
            obj = getattr(obj, attr)
    for label in ("pidcon1", "yd", "yd1", "bark", "bark0", "bfS", "appdif"):
        row = next(line for line in text.splitlines() if f"| `{label}` |" in line)
        assert "`pidpbc_pin.law." in row.split("|")[5], label
