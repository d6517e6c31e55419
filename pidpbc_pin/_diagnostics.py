"""The PID-PBC's recorded signals at many samples at once (``PIDPBC.diagnostics``).

The same formulas as ``PIDPBC.y_d``, ``nonlinear_gain`` (eq. (15) [bark0]), ``desired_inertia``
(eq. (32) [mdph]), ``desired_potential`` (eq. (34) [vdph]), ``lyapunov`` (eq. (33) [tilhd]),
``storage`` (eq. (28) [u])
and ``input_u`` (eq. (4) [utau]), evaluated over N samples with one ``pin.crba``, one
``pin.computeGeneralizedGravity`` and one or two ``pin.computePotentialEnergy`` per sample
and batched NumPy for the rest. V_N(q_u) comes integrated along the motion (the engine's
auxiliary state, :math:`\\dot V_N = m_{aa}^{-1} m_{au} \\dot q_u`, or z1 itself on the
continuous integrator form) instead of a quadrature per sample.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from .robot import symmetrize_upper

__all__ = ["pidpbc_diagnostics"]


def _pinocchio_terms(
    robot: Any, q: np.ndarray, actuated_potential: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """M (N, n, n), grad V (N, n), V_u(q_u) (N,) and V_a(q_a) (N,) or None, paper order.

    One crba, gravity and potential-energy call a sample; symmetrisation, permutation and
    springs batched.
    """
    N, n = q.shape
    s = robot.s
    model, data = robot.model, robot.data
    Mu = np.empty((N, n, n))
    gp = np.empty((N, n))
    Vu = np.empty(N)
    Va = np.empty(N) if actuated_potential else None
    zero = np.zeros(n)
    qu0 = np.zeros(n)
    config = robot.configuration_unchecked
    energy = pin.computePotentialEnergy
    V00 = float(energy(model, data, config(zero)))
    if not robot.has_continuous_joints:
        _plain_terms(robot, q, Mu, gp, Vu, Va, V00)
    for k in range(N if robot.has_continuous_joints else 0):
        qp = config(q[k])
        Mu[k] = pin.crba(model, data, qp)
        gp[k] = pin.computeGeneralizedGravity(model, data, qp)
        qu0[:s] = q[k, :s]
        qu0[s:] = 0.0
        Vu[k] = energy(model, data, config(qu0)) - V00
        if Va is not None:
            qu0[:s] = 0.0
            qu0[s:] = q[k, s:]
            Va[k] = energy(model, data, config(qu0)) - V00
    M = symmetrize_upper(Mu)
    if robot.tangent_index is not None:
        idx = robot.velocity_index
        M = M[:, idx][:, :, idx]
        gp = gp[:, idx]
    if robot.has_springs:
        rest = robot.spring_rest
        d = q - rest
        gp = gp + robot.spring_stiffness * d
        k_u, k_a = robot.spring_stiffness.copy(), robot.spring_stiffness.copy()
        k_u[s:], k_a[:s] = 0.0, 0.0
        Vu = Vu + 0.5 * np.einsum("ni,i,ni->n", d, k_u, d) - 0.5 * float(rest @ (k_u * rest))
        if Va is not None:
            Va = Va + 0.5 * np.einsum("ni,i,ni->n", d, k_a, d) - 0.5 * float(rest @ (k_a * rest))
    return M, gp, Vu, Va


def _plain_terms(
    robot: Any,
    q: np.ndarray,
    Mu: np.ndarray,
    gp: np.ndarray,
    Vu: np.ndarray,
    Va: np.ndarray | None,
    V00: float,
) -> None:
    """The loop of :func:`_pinocchio_terms` where the configuration is the coordinates
    (permuted): the configurations of every sample gathered at once."""
    model, data, s = robot.model, robot.data, robot.s
    order = slice(None) if robot.tangent_index is None else robot.tangent_index
    QP = np.ascontiguousarray(q[:, order])
    qu = q.copy()
    qu[:, s:] = 0.0
    QU = np.ascontiguousarray(qu[:, order])
    QA = None
    if Va is not None:
        qa = q.copy()
        qa[:, :s] = 0.0
        QA = np.ascontiguousarray(qa[:, order])
    crba, gravity, energy = pin.crba, pin.computeGeneralizedGravity, pin.computePotentialEnergy
    for k in range(len(q)):
        Mu[k] = crba(model, data, QP[k])
        gp[k] = gravity(model, data, QP[k])
        Vu[k] = energy(model, data, QU[k]) - V00
        if QA is not None:
            assert Va is not None
            Va[k] = energy(model, data, QA[k]) - V00


def _quad(a: np.ndarray, P: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a_k^T P_k b_k for each row k (P broadcast if (p, r))."""
    if P.ndim == 2:
        return np.einsum("ni,ij,nj->n", a, P, b)
    return np.einsum("ni,nij,nj->n", a, P, b)


def _coupling_potential(
    ctrl: Any, q: np.ndarray, xi: np.ndarray, aux: np.ndarray | None, period: float
) -> np.ndarray:
    """V_N(q_u) at the samples of one constant-set-point segment (N, m).

    From the auxiliary state when the engine integrated it; on the continuous integrator
    form from z1 itself, which integrates y_d: along the motion
    :math:`z_1(t) - z_1(t_0) = k_a (q_a(t) - q_a(t_0)) + (k_a - k_u)(V_N(t) - V_N(t_0))`,
    with one quadrature at the segment's first sample; else (sampled data, where z1 follows
    Tustin's rule) by quadrature at every sample.
    """
    robot, g = ctrl.robot, ctrl.gains
    s, m, N = robot.s, robot.m, len(q)
    if aux is not None:
        return np.asarray(aux, dtype=float).reshape(N, m)
    if ctrl.form == "integrator" and period == 0.0 and N:
        VN0 = robot.coupling_potential(q[0, :s])
        dz = xi[:, :m] - xi[0, :m] - g.ka * (q[:, s:] - q[0, s:])
        return VN0 + dz / (g.ka - g.ku)
    return np.array([robot.coupling_potential(qk[:s]) for qk in q]).reshape(N, m)


def pidpbc_diagnostics(
    ctrl: Any,
    q: np.ndarray,
    v: np.ndarray,
    xi: np.ndarray,
    tau: np.ndarray,
    aux: np.ndarray | None,
    period: float = 0.0,
) -> dict[str, Any]:
    """z1, z2, u, y_d, K, det_K, H_d, U of the PID-PBC ``ctrl`` at the samples (rows)."""
    robot, g = ctrl.robot, ctrl.gains
    s, m = robot.s, robot.m
    ke, ka, ku = g.ke, g.ka, g.ku
    KI, KD = ctrl.KI, ctrl.KD
    q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
    N = len(q)
    M, gV, Vu, Va = _pinocchio_terms(robot, q, not ctrl.cancel_potential)
    m_uu, m_au, m_aa = M[:, :s, :s], M[:, s:, :s], M[:, s:, s:]
    X = np.linalg.solve(m_aa, m_au)  # (N, m, s)
    vu, va = v[:, :s], v[:, s:]
    Xvu = np.einsum("nij,nj->ni", X, vu)
    yd = (ka - ku) * Xvu + ka * va
    Gm = np.zeros((robot.n, m))
    Gm[s:] = np.eye(m)
    Y = np.linalg.solve(M, np.broadcast_to(Gm, (N, robot.n, m)))  # M^-1 G
    GY = (ka - ku) * (X @ Y[:, :s]) + ka * Y[:, s:]
    K = ke * np.eye(m) + KD @ GY
    auT = np.transpose(m_au, (0, 2, 1))
    mus = m_uu - auT @ X
    A = ke * ku * mus + ke * ka * (auT @ X) + (ka - ku) ** 2 * (np.transpose(X, (0, 2, 1)) @ KD @ X)
    B = ke * ka * m_au + ka * (ka - ku) * (KD @ X)
    D = ke * ka * m_aa + ka**2 * KD
    vMdv = _quad(vu, A, vu) + 2 * _quad(va, B, vu) + _quad(va, D, va)
    xi = np.asarray(xi, dtype=float).reshape(N, -1)
    VN = _coupling_potential(ctrl, q, xi, aux, period)
    VN_star = ctrl.coupling_potential_star
    w = ka * (q[:, s:] - ctrl.q_star[s:]) + (ka - ku) * (VN - VN_star)  # z1 - z1*
    H_d = 0.5 * vMdv + ke * ku * Vu + 0.5 * _quad(w, KI, w)
    z1 = xi[:, :m] if ctrl.form == "integrator" else w + ctrl.z1_equilibrium
    z2 = xi[:, -m:] if ctrl.derivative == "filtered" else None
    H_u = 0.5 * _quad(vu, mus, vu) + Vu
    e = Xvu + va
    H_a = 0.5 * _quad(e, m_aa, e)
    if not ctrl.cancel_potential:
        assert Va is not None
        V0 = VN @ ctrl.potential_slope
        H_u = H_u - V0
        H_a = H_a + Va + V0
    U = ke * (ka * H_a + ku * H_u) + 0.5 * _quad(yd, KD, yd) + 0.5 * _quad(z1, KI, z1)
    tau = np.asarray(tau, dtype=float).reshape(N, m)
    u = tau - gV[:, s:] if ctrl.cancel_potential else tau.copy()
    det_K = np.linalg.det(K) if N else np.empty(0)
    return {"z1": z1, "z2": z2, "u": u, "y_d": yd, "K": K, "det_K": det_K, "H_d": H_d, "U": U}
