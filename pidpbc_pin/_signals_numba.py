"""The PID-PBC's recorded signals at N samples in one compiled call (:mod:`._diagnostics`).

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

Each step below runs over all N samples at once, on stacks (N, ...) allocated once a call:
no compiled call and no array view a sample (at 2 DOF a call handing arrays over costs
about 0.1 us, several times the arithmetic of a sample). The operations of each sample are
those of the per-sample kernel, in the same order, so the values are the same bit for bit.
"""

from __future__ import annotations

import numpy as np

from ._kernels_numba import _njit

__all__ = ["batch_signals"]


@_njit
def _lu_batch(a, x, det):
    """Solve a_k X_k = x_k in place for every k (a (N, p, p) overwritten by its LU factors, x
    (N, p, r) by X_k) and det[k] = det a_k (0, and x_k NaN, where a pivot is exactly 0).

    The arithmetic of :func:`pidpbc_pin._kernels_numba._lu_factor_inplace` and
    ``_lu_apply_inplace`` (partial pivoting, the same operations in the same order),
    without their copies and pivot array.
    """
    N, n, r = a.shape[0], a.shape[1], x.shape[2]
    for k in range(N):
        d = 1.0
        singular = False
        for c in range(n):
            p = c
            big = abs(a[k, c, c])
            for i in range(c + 1, n):
                if abs(a[k, i, c]) > big:
                    big = abs(a[k, i, c])
                    p = i
            if p != c:
                d = -d
                for j in range(n):
                    a[k, c, j], a[k, p, j] = a[k, p, j], a[k, c, j]
                for j in range(r):
                    x[k, c, j], x[k, p, j] = x[k, p, j], x[k, c, j]
            piv = a[k, c, c]
            d *= piv
            if piv == 0.0:
                x[k, :, :] = np.nan
                d, singular = 0.0, True
                break
            for i in range(c + 1, n):
                f = a[k, i, c] / piv
                if f != 0.0:
                    for j in range(c, n):
                        a[k, i, j] -= f * a[k, c, j]
                    for j in range(r):
                        x[k, i, j] -= f * x[k, c, j]
        det[k] = d
        if singular:
            continue
        for c in range(n - 1, -1, -1):
            for j in range(r):
                acc = x[k, c, j]
                for i in range(c + 1, n):
                    acc -= a[k, c, i] * x[k, i, j]
                x[k, c, j] = acc / a[k, c, c]


@_njit
def _model_terms(Mu, Cp, gp, spring, idx, V, s, cancel, with_c, w):
    """M, C and grad V in the paper's order, the right sides [G | r | -C v - grad V] and a
    copy of M to factor (``w``: the stacks of :func:`_batch`)."""
    gv, M, C, R, lu = w[0], w[1], w[2], w[3], w[4]
    N, n = V.shape
    m = n - s
    for k in range(N):
        for i in range(n):
            pi = idx[i]
            gv[k, i] = gp[k, pi] + spring[k, i]
            for j in range(n):
                pj = idx[j]
                M[k, i, j] = Mu[k, pi, pj] if pi <= pj else Mu[k, pj, pi]
                C[k, i, j] = Cp[k, pi, pj] if with_c else 0.0
        for i in range(n):
            for j in range(m):
                R[k, i, j] = 1.0 if i == s + j else 0.0
            acc_i = 0.0
            for j in range(n):
                acc_i -= C[k, i, j] * V[k, j]
            R[k, i, m + 1] = acc_i - gv[k, i]
            if (not cancel) or i < s:
                acc_i -= gv[k, i]
            R[k, i, m] = acc_i
            for j in range(n):
                lu[k, i, j] = M[k, i, j]


@_njit
def _coupling_terms(s, w):
    """m_aa, its inverse Ai and X = m_aa^-1 m_au at every sample."""
    M, m_aa, Ai, X, lu = w[1], w[5], w[6], w[7], w[8]
    N, n = M.shape[0], M.shape[1]
    m = n - s
    for k in range(N):
        for i in range(m):
            for j in range(m):
                m_aa[k, i, j] = M[k, s + i, s + j]
                lu[k, i, j] = M[k, s + i, s + j]
                Ai[k, i, j] = 1.0 if i == j else 0.0
    _lu_batch(lu, Ai, np.empty(N))
    for k in range(N):
        for i in range(m):
            for j in range(s):
                a = 0.0
                for q in range(m):
                    a += Ai[k, i, q] * M[k, s + q, j]
                X[k, i, j] = a


@_njit
def _gain_terms(V, Z1, s, ke, ka, ku, KP, KI, KD, w, yd, K):
    """y_d, e = X qdot_u + qdot_a, K and the right side of K u = -K_P y_d - K_I z_1 - S (with
    Xdot qdot_u, Xdot = m_aa^-1 (mdot_au - mdot_aa X), Mdot = C + C^T) with a copy of K to
    factor."""
    C, R, Ai, X, lu, e, rhs = w[2], w[3], w[6], w[7], w[8], w[9], w[10]
    N, n = V.shape
    m = n - s
    kd = ka - ku
    T = np.empty((m, s))  # mdot_au - mdot_aa X
    Xdv = np.empty(m)  # Xdot qdot_u
    GY = np.empty((m, m + 1))  # Gamma [Y | qdd0]
    for k in range(N):
        for i in range(m):
            for j in range(s):
                a = C[k, s + i, j] + C[k, j, s + i]
                for q in range(m):
                    a -= (C[k, s + i, s + q] + C[k, s + q, s + i]) * X[k, q, j]
                T[i, j] = a
        for i in range(m):
            a = 0.0
            a2 = 0.0
            for j in range(s):
                xd = 0.0
                for q in range(m):
                    xd += Ai[k, i, q] * T[q, j]
                a += xd * V[k, j]
                a2 += X[k, i, j] * V[k, j]
            Xdv[i] = a
            yd[k, i] = kd * a2 + ka * V[k, s + i]
            e[k, i] = a2 + V[k, s + i]
        for i in range(m):
            for j in range(m + 1):
                a = ka * R[k, s + i, j]
                for q in range(s):
                    a += kd * X[k, i, q] * R[k, q, j]
                GY[i, j] = a
        for i in range(m):
            Si = 0.0
            for j in range(m):
                a = ke if i == j else 0.0
                for p in range(m):
                    a += KD[i, p] * GY[p, j]
                K[k, i, j] = a
                lu[k, i, j] = a
            for p in range(m):
                Si += KD[i, p] * (GY[p, m] + kd * Xdv[p])
            a = -Si
            for p in range(m):
                a -= KP[i, p] * yd[k, p] + KI[i, p] * Z1[k, p]
            rhs[k, i, 0] = a


@_njit
def _finish(V, s, cancel, with_c, w, out):
    """tau (the solved K u plus the cancelled grad V_a), a, Y and the two quadratic forms
    1/2 qdot_u^T (m_uu - m_au^T X) qdot_u and 1/2 e^T m_aa e."""
    gv, M, R, m_aa, X, e, rhs = w[0], w[1], w[3], w[5], w[7], w[9], w[10]
    tau, Y, acc, quad = out[0], out[4], out[5], out[7]
    N, n = V.shape
    m = n - s
    for k in range(N):
        for i in range(m):
            tau[k, i] = (rhs[k, i, 0] + (gv[k, s + i] if cancel else 0.0)) if with_c else np.nan
        for i in range(n):
            acc[k, i] = R[k, i, m + 1] if with_c else np.nan
            for j in range(m):
                Y[k, i, j] = R[k, i, j]
        hu = 0.0
        for i in range(s):
            for j in range(s):
                mus = M[k, i, j]
                for q in range(m):
                    mus -= M[k, s + q, i] * X[k, q, j]
                hu += V[k, i] * mus * V[k, j]
        ha = 0.0
        for i in range(m):
            for j in range(m):
                ha += e[k, i] * m_aa[k, i, j] * e[k, j]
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
    out = (
        np.empty((N, m)),  # tau
        np.empty(N),  # det K
        np.empty((N, m)),  # y_d
        np.empty((N, m, m)),  # K
        np.empty((N, n, m)),  # Y = M^-1 G
        np.empty((N, n)),  # a = M^-1 (-C v - grad V)
        np.empty((N, n)),  # grad V
        np.empty((N, 2)),  # the two quadratic forms
    )
    w = (
        out[6],  # grad V
        np.empty((N, n, n)),  # M
        np.empty((N, n, n)),  # C
        np.empty((N, n, m + 2)),  # [G | r | -C v - grad V], then M^-1 of it
        np.empty((N, n, n)),  # LU factors of M
        np.empty((N, m, m)),  # m_aa
        np.empty((N, m, m)),  # m_aa^-1
        np.empty((N, m, s)),  # X
        np.empty((N, m, m)),  # LU factors of m_aa, then of K
        np.empty((N, m)),  # X qdot_u + qdot_a
        np.empty((N, m, 1)),  # right side of K u = ..., then u
    )
    _model_terms(Mu, Cp, gp, spring, idx, V, s, cancel, with_c, w)
    _lu_batch(w[4], w[3], np.empty(N))
    _coupling_terms(s, w)
    _gain_terms(V, Z1, s, ke, ka, ku, KP, KI, KD, w, out[2], out[3])
    _lu_batch(w[8], w[10], out[1])
    _finish(V, s, cancel, with_c, w, out)
    return out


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
