"""The PID-PBC's recorded signals at many samples at once (``PIDPBC.diagnostics``).

The same formulas as ``PIDPBC.y_d``, ``nonlinear_gain`` (eq. bark0), ``desired_inertia``
(eq. mdph), ``desired_potential`` (eq. vdph), ``lyapunov`` (eq. tilhd), ``storage`` (eq. u)
and ``input_u`` (eq. utau), evaluated over N samples with one ``pin.crba``, one
``pin.computeGeneralizedGravity`` and one or two ``pin.computePotentialEnergy`` per sample
and batched NumPy for the rest. V_N(q_u) comes integrated along the motion (the engine's
auxiliary state, :math:`\\dot V_N = m_{aa}^{-1} m_{au} \\dot q_u`) instead of a quadrature
per sample.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

__all__ = ["pidpbc_diagnostics"]


def _pinocchio_terms(robot: Any, q: np.ndarray, actuated_potential: bool
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """M (N, n, n), grad V (N, n), V_u(q_u) (N,) and V_a(q_a) (N,) or None, paper order."""
    N, n = q.shape
    s = robot.s
    model, data = robot.model, robot.data
    M = np.empty((N, n, n))
    gV = np.empty((N, n))
    Vu = np.empty(N)
    Va = np.empty(N) if actuated_potential else None
    V00 = robot.potential_energy(np.zeros(n))
    qu0 = np.zeros(n)
    for k in range(N):
        qk = np.ascontiguousarray(q[k])
        qp = robot._configuration(qk)
        Mu = pin.crba(model, data, qp)
        M[k] = robot._perm_matrix(np.triu(Mu) + np.triu(Mu, 1).T)
        gV[k] = robot._potential_gradient(qk, qp)
        qu0[:s] = qk[:s]
        qu0[s:] = 0.0
        Vu[k] = robot.potential_energy(qu0) - V00
        if Va is not None:
            qu0[:s] = 0.0
            qu0[s:] = qk[s:]
            Va[k] = robot.potential_energy(qu0) - V00
    return M, gV, Vu, Va


def _quad(a: np.ndarray, P: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a_k^T P_k b_k for each row k (P broadcast if (p, r))."""
    if P.ndim == 2:
        return np.einsum("ni,ij,nj->n", a, P, b)
    return np.einsum("ni,nij,nj->n", a, P, b)


def pidpbc_diagnostics(ctrl: Any, q: np.ndarray, v: np.ndarray, xi: np.ndarray,
                       tau: np.ndarray, aux: np.ndarray | None) -> dict[str, Any]:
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
    if aux is None:
        VN = np.array([robot.coupling_potential(qk[:s]) for qk in q]).reshape(N, m)
    else:
        VN = np.asarray(aux, dtype=float).reshape(N, m)
    w = ka * (q[:, s:] - ctrl.q_star[s:]) + (ka - ku) * (VN - ctrl._VN_star)  # z1 - z1*
    H_d = 0.5 * vMdv + ke * ku * Vu + 0.5 * _quad(w, KI, w)
    xi = np.asarray(xi, dtype=float).reshape(N, -1)
    z1 = xi[:, :m] if ctrl.form == "integrator" else w + ctrl._z1_eq
    z2 = xi[:, -m:] if ctrl.derivative == "filtered" else None
    H_u = 0.5 * _quad(vu, mus, vu) + Vu
    e = Xvu + va
    H_a = 0.5 * _quad(e, m_aa, e)
    if not ctrl.cancel_potential:
        assert Va is not None
        V0 = VN @ ctrl._s_a
        H_u = H_u - V0
        H_a = H_a + Va + V0
    U = ke * (ka * H_a + ku * H_u) + 0.5 * _quad(yd, KD, yd) + 0.5 * _quad(z1, KI, z1)
    tau = np.asarray(tau, dtype=float).reshape(N, m)
    u = tau - gV[:, s:] if ctrl.cancel_potential else tau.copy()
    det_K = np.linalg.det(K) if N else np.empty(0)
    return {"z1": z1, "z2": z2, "u": u, "y_d": yd, "K": K, "det_K": det_K, "H_d": H_d, "U": U}
