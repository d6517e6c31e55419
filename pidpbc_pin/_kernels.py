"""The post-processing of the exact-derivative torque law, in one function.

Given M (upper triangle as ``pin.crba`` leaves it), C, grad V and the state, it evaluates

.. math::

    \\Gamma = [(k_a - k_u) X,\\; k_a I],\\quad X = m_{aa}^{-1} m_{au},\\qquad
    [Y \\mid \\ddot q_0] = M^{-1} [G \\mid r],\\quad
    r = -C\\dot q - \\begin{bmatrix}\\nabla_u V \\\\ 0\\end{bmatrix}
    \\ (\\text{or } -C\\dot q - \\nabla V \\text{ without cancellation}),

    K = k_e I + K_D \\Gamma Y,\\qquad
    S = K_D\\big(\\Gamma \\ddot q_0 + (k_a - k_u)\\dot X \\dot q_u\\big),\\qquad
    \\dot X = m_{aa}^{-1}(\\dot m_{au} - \\dot m_{aa} X),\\ \\dot M = C + C^\\top,

    K u = -K_P y_d - K_I z_1 - S,\\qquad \\tau = u + \\nabla_a V \\ (\\text{or } u).

Small-matrix NumPy calls cost about a microsecond each, several times the Pinocchio calls
of a 2-DOF robot; when Numba is installed (``pip install pidpbc_pin[fast]``) the same
algorithm is compiled (:data:`HAVE_NUMBA`, ``torque_exact_compiled``). The NumPy functions
:func:`gain_numpy` and :func:`drift_numpy` also serve ``PIDPBC.nonlinear_gain`` and
``PIDPBC.derivative_drift``; both paths are tested to agree.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "HAVE_NUMBA",
    "drift_numpy",
    "gain_numpy",
    "pack",
    "torque_exact_compiled",
    "torque_exact_numpy",
]


def gain_numpy(
    M: np.ndarray, X: np.ndarray, s: int, ke: float, ka: float, ku: float, KD: np.ndarray
) -> np.ndarray:
    """K(q_u) = k_e I + K_D Gamma M^-1 G (eq. bark0), M in the paper's order, X = m_aa^-1 m_au."""
    m = M.shape[0] - s
    Y = np.linalg.solve(M, np.vstack([np.zeros((s, m)), np.eye(m)]))  # M^-1 G
    GY = (ka - ku) * (X @ Y[:s]) + ka * Y[s:]
    return ke * np.eye(m) + KD @ GY


def drift_numpy(
    M: np.ndarray,
    C: np.ndarray,
    grad_V: np.ndarray,
    X: np.ndarray,
    v: np.ndarray,
    s: int,
    ka: float,
    ku: float,
    KD: np.ndarray,
    cancel: bool,
) -> np.ndarray:
    """S = K_D (Gamma qdd_0 + Gammadot qdot) (eq. bfS, or its Prop. 4 counterpart).

    qdd_0 is the acceleration with u = 0: with cancellation tau = grad V_a, so the actuated
    rows of grad V drop out; without, the whole grad V acts.
    """
    r = -C @ v
    if cancel:
        r[:s] -= grad_V[:s]
    else:
        r -= grad_V
    qdd0 = np.linalg.solve(M, r)
    Mdot = C + C.T
    # d/dt (m_aa^-1 m_au) = m_aa^-1 (mdot_au - mdot_aa m_aa^-1 m_au)
    Xdot = np.linalg.solve(M[s:, s:], Mdot[s:, :s] - Mdot[s:, s:] @ X)
    Gam_qdd0 = (ka - ku) * (X @ qdd0[:s]) + ka * qdd0[s:]
    return KD @ (Gam_qdd0 + (ka - ku) * (Xdot @ v[:s]))


def torque_exact_numpy(
    M_upper: np.ndarray,
    C: np.ndarray,
    g_pin: np.ndarray,
    spring_grad: np.ndarray,
    idx: np.ndarray,
    v: np.ndarray,
    z1: np.ndarray,
    s: int,
    ke: float,
    ka: float,
    ku: float,
    KP: np.ndarray,
    KI: np.ndarray,
    KD: np.ndarray,
    cancel: bool,
) -> tuple[np.ndarray, float, np.ndarray]:
    """(tau, det K, y_d) of the exact-derivative law, from :func:`gain_numpy` and
    :func:`drift_numpy`.

    ``M_upper``, ``C`` and ``g_pin`` are Pinocchio's (its velocity order); ``idx[i]`` is the
    Pinocchio index of the paper's coordinate i; ``spring_grad`` and ``v`` are in the paper's
    order.
    """
    M = np.triu(M_upper) + np.triu(M_upper, 1).T
    M = M[np.ix_(idx, idx)]
    C = C[np.ix_(idx, idx)]
    grad_V = g_pin[idx] + spring_grad
    X = np.linalg.solve(M[s:, s:], M[s:, :s])
    K = gain_numpy(M, X, s, ke, ka, ku, KD)
    S = drift_numpy(M, C, grad_V, X, v, s, ka, ku, KD, cancel)
    yd = (ka - ku) * (X @ v[:s]) + ka * v[s:]
    detK = float(np.linalg.det(K))
    u = np.linalg.solve(K, -KP @ yd - KI @ z1 - S)
    if cancel:
        u = u + grad_V[s:]
    return u, detK, yd


try:  # pragma: no cover - exercised when numba is installed
    import numba

    @numba.njit(cache=True)
    def _lu_solve(A, B):
        """Solve A X = B by Gaussian elimination with partial pivoting; returns (X, det A).

        For the tiny systems of the torque law, where LAPACK's call overhead dominates.
        """
        n = A.shape[0]
        k = B.shape[1]
        a = A.copy()
        x = B.copy()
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
                return x * np.nan, 0.0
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
        return x, det

    @numba.njit(cache=True)
    def _torque_exact_nb(
        M_upper, Cp, g_pin, spring_grad, idx, v, z1, s, ke, ka, ku, KP, KI, KD, cancel
    ):
        # explicit loops: numba's matrix products go through BLAS, whose call overhead
        # dominates at these sizes
        n = M_upper.shape[0]
        m = n - s
        kd = ka - ku
        M = np.empty((n, n))
        C = np.empty((n, n))
        grad_V = np.empty(n)
        for i in range(n):
            pi = idx[i]
            grad_V[i] = g_pin[pi] + spring_grad[i]
            for j in range(n):
                pj = idx[j]
                M[i, j] = M_upper[pi, pj] if pi <= pj else M_upper[pj, pi]
                C[i, j] = Cp[pi, pj]
        # [Y | qdd0] = M^-1 [G | r]
        R = np.zeros((n, m + 1))
        for i in range(m):
            R[s + i, i] = 1.0
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc -= C[i, j] * v[j]
            if (not cancel) or i < s:
                acc -= grad_V[i]
            R[i, m] = acc
        Y, _ = _lu_solve(M, R)
        # m_aa^-1
        m_aa = np.empty((m, m))
        eye = np.zeros((m, m))
        for i in range(m):
            eye[i, i] = 1.0
            for j in range(m):
                m_aa[i, j] = M[s + i, s + j]
        Ai, _ = _lu_solve(m_aa, eye)
        # X = m_aa^-1 m_au, Xdot = m_aa^-1 (mdot_au - mdot_aa X), Mdot = C + C^T
        X = np.zeros((m, s))
        for i in range(m):
            for j in range(s):
                acc = 0.0
                for k in range(m):
                    acc += Ai[i, k] * M[s + k, j]
                X[i, j] = acc
        T = np.empty((m, s))
        for i in range(m):
            for j in range(s):
                acc = C[s + i, j] + C[j, s + i]
                for k in range(m):
                    acc -= (C[s + i, s + k] + C[s + k, s + i]) * X[k, j]
                T[i, j] = acc
        Xdot_v = np.zeros(m)
        yd = np.empty(m)
        for i in range(m):
            acc = 0.0
            acc2 = 0.0
            for j in range(s):
                xd = 0.0
                for k in range(m):
                    xd += Ai[i, k] * T[k, j]
                acc += xd * v[j]
                acc2 += X[i, j] * v[j]
            Xdot_v[i] = acc
            yd[i] = kd * acc2 + ka * v[s + i]
        # Gamma [Y | qdd0]
        GY = np.empty((m, m + 1))
        for i in range(m):
            for j in range(m + 1):
                acc = ka * Y[s + i, j]
                for k in range(s):
                    acc += kd * X[i, k] * Y[k, j]
                GY[i, j] = acc
        K = np.empty((m, m))
        rhs = np.empty((m, 1))
        for i in range(m):
            Si = 0.0
            for j in range(m):
                acc = ke if i == j else 0.0
                for p in range(m):
                    acc += KD[i, p] * GY[p, j]
                K[i, j] = acc
            for p in range(m):
                Si += KD[i, p] * (GY[p, m] + kd * Xdot_v[p])
            acc = -Si
            for p in range(m):
                acc -= KP[i, p] * yd[p] + KI[i, p] * z1[p]
            rhs[i, 0] = acc
        sol, detK = _lu_solve(K, rhs)
        u = np.empty(m)
        for i in range(m):
            u[i] = sol[i, 0] + (grad_V[s + i] if cancel else 0.0)
        return u, detK, yd

    @numba.njit(cache=True)
    def _torque_exact_packed(M_upper, Cp, g_pin, spring_grad, idx, v, z1, params, gains):
        s = int(params[0])
        cancel = params[1] != 0.0
        return _torque_exact_nb(
            M_upper,
            Cp,
            g_pin,
            spring_grad,
            idx,
            v,
            z1,
            s,
            params[2],
            params[3],
            params[4],
            gains[0],
            gains[1],
            gains[2],
            cancel,
        )

    HAVE_NUMBA = True
    #: the compiled kernel, called with the (params, gains) of :func:`pack`; None without Numba
    torque_exact_compiled = _torque_exact_packed
except ImportError:  # pragma: no cover - the plain NumPy path
    HAVE_NUMBA = False
    torque_exact_compiled = None


def pack(
    s: int,
    cancel: bool,
    ke: float,
    ka: float,
    ku: float,
    KP: np.ndarray,
    KI: np.ndarray,
    KD: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(params, gains) arrays for ``torque_exact_compiled`` (few arguments: fast dispatch).

    ``params = [s, cancel, ke, ka, ku]`` and ``gains = [KP, KI, KD]``.
    """
    params = np.array([s, 1.0 if cancel else 0.0, ke, ka, ku], dtype=float)
    gains = np.ascontiguousarray(np.stack([KP, KI, KD]).astype(float))
    return params, gains
