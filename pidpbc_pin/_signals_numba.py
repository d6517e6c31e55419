"""The PID-PBC's recorded signals at N samples in one compiled loop (:mod:`._diagnostics`).

Per sample, from ``pin.crba``'s upper triangle, ``pin.computeCoriolisMatrix`` and
``pin.computeGeneralizedGravity`` (Pinocchio's velocity order; symmetrised and permuted
here), with :math:`X = m_{aa}^{-1} m_{au}`, :math:`\\Gamma = [(k_a - k_u) X,\\ k_a I]`:

.. math::

    [Y \\mid \\ddot q_0 \\mid a] = M^{-1} [G \\mid r \\mid -C\\dot q - \\nabla V],\\quad
    K = k_e I + K_D \\Gamma Y,\\quad y_d = \\Gamma \\dot q,\\quad
    K u = -K_P y_d - K_I z_1 - S,

the torque law of :mod:`pidpbc_pin._kernels` (eq. (14) [bark], (15) [bark0], (16) [bfS]) in
the same arithmetic as the kernel the simulation calls, plus what the other signals share:
:math:`Y = M^{-1} G` and :math:`a = M^{-1}(-C\\dot q - \\nabla V)` (the acceleration of the
model is :math:`a + Y f` under an actuated force f), and the two quadratic forms of the
storage functions (eq. (6) [newstofun1]/2),
:math:`\\tfrac12 \\dot q_u^\\top m^s_{uu} \\dot q_u` and
:math:`\\tfrac12 (X\\dot q_u + \\dot q_a)^\\top m_{aa} (X\\dot q_u + \\dot q_a)`.
Without the Coriolis matrix (``with_c`` false: a sampled-data run whose torque is held)
the terms that need it (tau, S, a) are NaN.
"""

from __future__ import annotations

import numpy as np

from ._kernels_numba import _njit

__all__ = ["batch_signals"]


@_njit
def _lu_inplace(a, x):
    """Solve a X = x in place (a overwritten by its LU factors, x by X); returns det a.

    The arithmetic of :func:`pidpbc_pin._kernels_numba._lu_solve` (partial pivoting, the
    same operations in the same order) without its two copies.
    """
    n = a.shape[0]
    k = x.shape[1]
    det = 1.0
    for c in range(n):
        p = c
        big = abs(a[c, c])
        for r in range(c + 1, n):
            if abs(a[r, c]) > big:
                big = abs(a[r, c])
                p = r
        if p != c:
            det = -det
            for j in range(n):
                a[c, j], a[p, j] = a[p, j], a[c, j]
            for j in range(k):
                x[c, j], x[p, j] = x[p, j], x[c, j]
        piv = a[c, c]
        det *= piv
        if piv == 0.0:
            for i in range(n):
                for j in range(k):
                    x[i, j] = np.nan
            return 0.0
        for r in range(c + 1, n):
            f = a[r, c] / piv
            if f != 0.0:
                for j in range(c, n):
                    a[r, j] -= f * a[c, j]
                for j in range(k):
                    x[r, j] -= f * x[c, j]
    for c in range(n - 1, -1, -1):
        for j in range(k):
            acc = x[c, j]
            for r in range(c + 1, n):
                acc -= a[c, r] * x[r, j]
            x[c, j] = acc / a[c, c]
    return det


@_njit
def _solve_model(Mu, Cp, gp, spring, idx, v, s, cancel, with_c, w, k):
    """M, C and grad V in the paper's order, then [Y | qdd0 | a] = M^-1 [G | r | -C v - grad V]
    into R, m_aa^-1 into Ai and X = m_aa^-1 m_au."""
    gv, M, C, R, m_aa, Ai, X, lu = w[6], w[8], w[9], w[10], w[11], w[12], w[13], w[19]
    n = Mu.shape[0]
    m = n - s
    for i in range(n):
        pi = idx[i]
        gv[k, i] = gp[pi] + spring[i]
        for j in range(n):
            pj = idx[j]
            M[i, j] = Mu[pi, pj] if pi <= pj else Mu[pj, pi]
            C[i, j] = Cp[pi, pj] if with_c else 0.0
    for i in range(n):
        for j in range(m):
            R[i, j] = 1.0 if i == s + j else 0.0
        acc_i = 0.0
        for j in range(n):
            acc_i -= C[i, j] * v[j]
        R[i, m + 1] = acc_i - gv[k, i]
        if (not cancel) or i < s:
            acc_i -= gv[k, i]
        R[i, m] = acc_i
        for j in range(n):
            lu[i, j] = M[i, j]
    _lu_inplace(lu[:n, :n], R)
    for i in range(m):
        for j in range(m):
            m_aa[i, j] = M[s + i, s + j]
            lu[i, j] = M[s + i, s + j]
            Ai[i, j] = 1.0 if i == j else 0.0
    _lu_inplace(lu[:m, :m], Ai)
    for i in range(m):
        for j in range(s):
            a = 0.0
            for q in range(m):
                a += Ai[i, q] * M[s + q, j]
            X[i, j] = a


@_njit
def _gain_and_torque(v, z1, s, ke, ka, ku, KP, KI, KD, cancel, with_c, w, k):
    """y_d, Xdot qdot_u (Mdot = C + C^T), K, det K and tau of eq. (14) [bark], and Y, a."""
    tau, detk, yd, K, Y, acc, gv = w[0], w[1], w[2], w[3], w[4], w[5], w[6]
    C, R, Ai, X, T, Xdv = w[9], w[10], w[12], w[13], w[14], w[15]
    e, GY, rhs, lu = w[16], w[17], w[18], w[19]
    n = v.shape[0]
    m = n - s
    kd = ka - ku
    for i in range(m):
        for j in range(s):
            a = C[s + i, j] + C[j, s + i]
            for q in range(m):
                a -= (C[s + i, s + q] + C[s + q, s + i]) * X[q, j]
            T[i, j] = a
    for i in range(m):
        a = 0.0
        a2 = 0.0
        for j in range(s):
            xd = 0.0
            for q in range(m):
                xd += Ai[i, q] * T[q, j]
            a += xd * v[j]
            a2 += X[i, j] * v[j]
        Xdv[i] = a
        yd[k, i] = kd * a2 + ka * v[s + i]
        e[i] = a2 + v[s + i]  # X qdot_u + qdot_a
    for i in range(m):
        for j in range(m + 1):
            a = ka * R[s + i, j]
            for q in range(s):
                a += kd * X[i, q] * R[q, j]
            GY[i, j] = a
    for i in range(m):
        Si = 0.0
        for j in range(m):
            a = ke if i == j else 0.0
            for p in range(m):
                a += KD[i, p] * GY[p, j]
            K[k, i, j] = a
            lu[i, j] = a
        for p in range(m):
            Si += KD[i, p] * (GY[p, m] + kd * Xdv[p])
        a = -Si
        for p in range(m):
            a -= KP[i, p] * yd[k, p] + KI[i, p] * z1[p]
        rhs[i, 0] = a
    detk[k] = _lu_inplace(lu[:m, :m], rhs)
    for i in range(m):
        tau[k, i] = (rhs[i, 0] + (gv[k, s + i] if cancel else 0.0)) if with_c else np.nan
    for i in range(n):
        acc[k, i] = R[i, m + 1] if with_c else np.nan
        for j in range(m):
            Y[k, i, j] = R[i, j]


@_njit
def _quadratic_forms(v, s, w, k):
    """1/2 qdot_u^T (m_uu - m_au^T X) qdot_u and 1/2 e^T m_aa e, e = X qdot_u + qdot_a."""
    quad, M, m_aa, X, e = w[7], w[8], w[11], w[13], w[16]
    m = v.shape[0] - s
    hu = 0.0
    for i in range(s):
        for j in range(s):
            mus = M[i, j]
            for q in range(m):
                mus -= M[s + q, i] * X[q, j]
            hu += v[i] * mus * v[j]
    ha = 0.0
    for i in range(m):
        for j in range(m):
            ha += e[i] * m_aa[i, j] * e[j]
    quad[k, 0] = 0.5 * hu
    quad[k, 1] = 0.5 * ha


@_njit
def _batch(Mu, Cp, gp, spring, idx, V, Z1, params, gains, with_c):
    N, n = V.shape
    s = int(params[0])
    m = n - s
    cancel = params[1] != 0.0
    ke, ka, ku = params[2], params[3], params[4]
    KP, KI, KD = gains[0], gains[1], gains[2]
    outputs = (
        np.empty((N, m)),  # tau
        np.empty(N),  # det K
        np.empty((N, m)),  # y_d
        np.empty((N, m, m)),  # K
        np.empty((N, n, m)),  # Y = M^-1 G
        np.empty((N, n)),  # a = M^-1 (-C v - grad V)
        np.empty((N, n)),  # grad V
        np.empty((N, 2)),  # the two quadratic forms
    )
    work = (
        np.empty((n, n)),  # M
        np.empty((n, n)),  # C
        np.empty((n, m + 2)),  # [G | r | -C v - grad V], then M^-1 of it
        np.empty((m, m)),  # m_aa
        np.empty((m, m)),  # m_aa^-1
        np.empty((m, s)),  # X
        np.empty((m, s)),  # mdot_au - mdot_aa X
        np.empty(m),  # Xdot qdot_u
        np.empty(m),  # X qdot_u + qdot_a
        np.empty((m, m + 1)),  # Gamma [Y | qdd0]
        np.empty((m, 1)),  # right side, then u
        np.empty((n, n)),  # LU factors
    )
    w = outputs + work
    for k in range(N):
        Ck = Cp[k] if with_c else Cp[0]
        _solve_model(Mu[k], Ck, gp[k], spring[k], idx, V[k], s, cancel, with_c, w, k)
        _gain_and_torque(V[k], Z1[k], s, ke, ka, ku, KP, KI, KD, cancel, with_c, w, k)
        _quadratic_forms(V[k], s, w, k)
    return outputs


def batch_signals(
    Mu: np.ndarray,
    Cp: np.ndarray | None,
    gp: np.ndarray,
    spring: np.ndarray,
    idx: np.ndarray,
    V: np.ndarray,
    Z1: np.ndarray,
    params: np.ndarray,
    gains: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """(tau, det K, y_d, K, Y = M^-1 G, a, grad V, quad) at N samples (rows), one call.

    ``Mu`` (N, n, n), ``Cp`` (N, n, n) or ``None``, ``gp`` (N, n): Pinocchio's crba, Coriolis
    and gravity, its velocity order; ``spring`` (N, n), ``V`` (N, n), ``Z1`` (N, m): paper
    order; (params, gains) of :func:`pidpbc_pin._kernels.pack`. ``quad`` (N, 2) holds the two
    quadratic forms of the module docstring.
    """
    with_c = Cp is not None
    C = Cp if Cp is not None else np.zeros((1,) + Mu.shape[1:])
    return _batch(Mu, C, gp, spring, idx, V, Z1, params, gains, with_c)
