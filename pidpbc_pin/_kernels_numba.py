"""The exact-derivative torque law of :mod:`pidpbc_pin._kernels`, compiled with Numba.

Imported by :mod:`pidpbc_pin._kernels` on the first read of ``torque_exact_compiled`` (the
first torque evaluation), so that importing the package does not pay Numba's import.
``cache=True`` keeps the machine code on disk: in the package's ``__pycache__`` when that
directory is writable (an editable or a user-owned install), else in Numba's per-user cache
directory (``NUMBA_CACHE_DIR`` overrides both); the next process loads it instead of
compiling. Where Numba finds no writable place at all (a read-only install without a home
directory), the kernel is compiled in every process, with a warning naming the fix.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

__all__ = [
    "closed_loop_field",
    "closed_loop_field_many",
    "lqr_field",
    "lqr_field_many",
    "lqr_torque_packed",
    "model_acceleration",
    "rk4_finish",
    "rk4_gather",
    "rk4_stage",
    "torque_exact_packed",
]

_warned = False


def _compile(fn: Callable[..., Any], **options: Any) -> Any:
    """``numba.njit(cache=True, **options)``, or without the cache where Numba has nowhere to
    write it."""
    global _warned
    try:
        return numba.njit(cache=True, **options)(fn)
    except RuntimeError as exc:  # "cannot cache function ...: no locator available"
        if not _warned:
            _warned = True
            warnings.warn(
                f"Numba cannot cache the torque kernel ({exc}): it is compiled in every "
                "process (a few seconds). Set NUMBA_CACHE_DIR to a writable directory to keep "
                "the compiled code.",
                RuntimeWarning,
                stacklevel=3,
            )
        return numba.njit(**options)(fn)


def _njit(fn: Callable[..., Any]) -> Any:
    """A compiled function (an entry point, or called from other compiled code)."""
    return _compile(fn)


def _inline(fn: Callable[..., Any]) -> Any:
    """A step of a kernel, compiled into its callers (Numba's IR inlining): splitting the
    kernel into such steps costs no call and no hand-over of arrays (measured at 2 DOF: the
    split torque kernel took 0.6 us more than the single function it replaced without it,
    the same time with it). The LU routines, called from several steps, stay ordinary
    compiled functions: inlining them too saves 0.2-0.3 us a call but triples the first
    compile (measured: about 50 s instead of 15 s)."""
    return _compile(fn, inline="always")


@_njit
def _lu_factor_inplace(a):
    """LU factors of a with partial pivoting, in a: (a, pivot rows, det); det 0 where a pivot
    is exactly 0 (then the factors are unusable and :func:`_lu_apply_inplace` gives NaN).

    For the tiny systems of the torque law, where LAPACK's call overhead dominates. The
    arithmetic is that of Gaussian elimination on [A | B], step by step.
    """
    n = a.shape[0]
    piv = np.empty(n, dtype=np.int64)
    det = 1.0
    for c in range(n):
        p = c
        big = abs(a[c, c])
        for r in range(c + 1, n):
            if abs(a[r, c]) > big:
                big = abs(a[r, c])
                p = r
        piv[c] = p
        if p != c:
            det = -det
            for j in range(c, n):  # the multipliers left of c stay where they were made
                a[c, j], a[p, j] = a[p, j], a[c, j]
        d = a[c, c]
        det *= d
        if d == 0.0:
            return a, piv, 0.0
        for r in range(c + 1, n):
            f = a[r, c] / d
            a[r, c] = f
            if f != 0.0:
                for j in range(c + 1, n):
                    a[r, j] -= f * a[c, j]
    return a, piv, det


@_njit
def _lu_factor(A):
    """:func:`_lu_factor_inplace` on a copy of A."""
    return _lu_factor_inplace(A.copy())


@_njit
def _lu_apply_inplace(a, piv, det, x):
    """x <- A^-1 x from the factors of :func:`_lu_factor_inplace` (NaN where det A = 0)."""
    n = a.shape[0]
    k = x.shape[1]
    if det == 0.0:
        x[:, :] = np.nan
        return x
    for c in range(n):
        p = piv[c]
        if p != c:
            for j in range(k):
                x[c, j], x[p, j] = x[p, j], x[c, j]
        for r in range(c + 1, n):
            f = a[r, c]
            if f != 0.0:
                for j in range(k):
                    x[r, j] -= f * x[c, j]
    for c in range(n - 1, -1, -1):
        for j in range(k):
            acc = x[c, j]
            for r in range(c + 1, n):
                acc -= a[c, r] * x[r, j]
            x[c, j] = acc / a[c, c]
    return x


@_njit
def _lu_solve_inplace(A, B):
    """A^-1 B and det A, overwriting both A and B (scratch arrays of the caller)."""
    a, piv, det = _lu_factor_inplace(A)
    return _lu_apply_inplace(a, piv, det, B), det


# ---------------------------------------------------------------------- the torque law
# Explicit loops: Numba's matrix products go through BLAS, whose call overhead dominates at
# these sizes. The steps below are those of pidpbc_pin._kernels.torque_exact_numpy.


@_inline
def _paper_terms(M_upper, Cp, g_pin, spring_grad, idx):
    """M (symmetrised from crba's upper triangle), C and grad V in the paper's order."""
    n = M_upper.shape[0]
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
    return M, C, grad_V


@_inline
def _drift_columns(C, grad_V, v, s, cancel):
    """[G | r], r = -C qdot - (grad_u V, 0) (or -C qdot - grad V without cancellation)."""
    n = C.shape[0]
    m = n - s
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
    return R


@_inline
def _coupling(M, C, v, s, ka, ku):
    """X = m_aa^-1 m_au, Xdot qdot_u with Xdot = m_aa^-1 (mdot_au - mdot_aa X), Mdot = C +
    C^T, and y_d = (ka - ku) X qdot_u + ka qdot_a (eq. (13) [yd1])."""
    n = M.shape[0]
    m = n - s
    kd = ka - ku
    m_aa = np.empty((m, m))
    eye = np.zeros((m, m))
    for i in range(m):
        eye[i, i] = 1.0
        for j in range(m):
            m_aa[i, j] = M[s + i, s + j]
    Ai, _ = _lu_solve_inplace(m_aa, eye)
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
    return X, Xdot_v, yd


@_inline
def _gain_system(Y, X, Xdot_v, yd, z1, s, ke, ka, ku, KP, KI, KD):
    """K = ke I + K_D Gamma Y_G and the right side -K_P y_d - K_I z1 - S of K u = ...,
    S = K_D (Gamma qdd_0 + (ka - ku) Xdot qdot_u), from [Y_G | qdd_0] = M^-1 [G | r]."""
    m = X.shape[0]
    kd = ka - ku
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
    return K, rhs


@_inline
def _law_terms(M, C, grad_V, v, s, ka, ku, cancel):
    """What the law needs besides z1: [Y_G | qdd_0] = M^-1 [G | r], X, Xdot qdot_u, y_d
    (which does not depend on z1) and the LU factors of M."""
    R = _drift_columns(C, grad_V, v, s, cancel)
    lu, piv, detM = _lu_factor(M)
    Y = _lu_apply_inplace(lu, piv, detM, R)
    X, Xdot_v, yd = _coupling(M, C, v, s, ka, ku)
    return Y, X, Xdot_v, yd, lu, piv, detM


@_inline
def _law_solve(Y, X, Xdot_v, yd, grad_V, z1, s, ke, ka, ku, KP, KI, KD, cancel):
    """(tau, det K) of K u = -K_P y_d - K_I z1 - S at the integrator state z1."""
    m = X.shape[0]
    K, rhs = _gain_system(Y, X, Xdot_v, yd, z1, s, ke, ka, ku, KP, KI, KD)
    sol, detK = _lu_solve_inplace(K, rhs)
    u = np.empty(m)
    for i in range(m):
        u[i] = sol[i, 0] + (grad_V[s + i] if cancel else 0.0)
    return u, detK


@_inline
def _torque_from_terms(M, C, grad_V, v, z1, s, ke, ka, ku, KP, KI, KD, cancel):
    """(tau, det K, y_d) and the LU factors of M, from M, C, grad V in the paper's order."""
    Y, X, Xdot_v, yd, lu, piv, detM = _law_terms(M, C, grad_V, v, s, ka, ku, cancel)
    u, detK = _law_solve(Y, X, Xdot_v, yd, grad_V, z1, s, ke, ka, ku, KP, KI, KD, cancel)
    return u, detK, yd, lu, piv, detM


@_inline
def _torque_exact_nb(
    M_upper, Cp, g_pin, spring_grad, idx, v, z1, s, ke, ka, ku, KP, KI, KD, cancel
):
    M, C, grad_V = _paper_terms(M_upper, Cp, g_pin, spring_grad, idx)
    u, detK, yd, _, _, _ = _torque_from_terms(
        M, C, grad_V, v, z1, s, ke, ka, ku, KP, KI, KD, cancel
    )
    return u, detK, yd


@_njit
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


#: the compiled kernel, called with the (params, gains) of :func:`pidpbc_pin._kernels.pack`
torque_exact_packed = _torque_exact_packed


# ---------------------------------------------------------------------- the fused vector field


@_inline
def _acceleration_from_lu(lu, piv, detM, C, grad_V, v, tau, s):
    """qdd = M^-1 (G tau - C qdot - grad V) from the LU factors of M (paper's order)."""
    n = C.shape[0]
    b = np.empty((n, 1))
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc -= C[i, j] * v[j]
        acc -= grad_V[i]
        if i >= s:
            acc += tau[i - s]
        b[i, 0] = acc
    return _lu_apply_inplace(lu, piv, detM, b)[:, 0]


@_njit
def _model_acceleration(M_upper, Cp, g_pin, spring_grad, idx, v, tau, s):
    """Forward dynamics of the model from crba's M, C and gravity (Pinocchio's order):
    qdd (n,) in the paper's order, M qdd + C qdot + grad V = G tau."""
    M, C, grad_V = _paper_terms(M_upper, Cp, g_pin, spring_grad, idx)
    lu, piv, detM = _lu_factor(M)
    return _acceleration_from_lu(lu, piv, detM, C, grad_V, v, tau, s)


@_inline
def _unpack_gains(pack, m, at):
    """(K_P, K_I, K_D), each (m, m), stored row by row in ``pack`` from ``at`` on."""
    out = np.empty((3, m, m))
    for g in range(3):
        for i in range(m):
            for j in range(m):
                out[g, i, j] = pack[at + (g * m + i) * m + j]
    return out[0], out[1], out[2]


@_njit
def _closed_loop_field(M_upper, Cp, g_pin, x, pack):
    """dx/dt = (qdot, qdd, y_d) of the PID-PBC closed loop on its own model, x = (q, qdot, z1).

    One pass over M, C, grad V (no springs): tau and y_d as :func:`_torque_exact_nb`, then
    qdd = M^-1 (G tau - C qdot - grad V) with the factors of M the law already made.
    ``pack`` (:func:`pidpbc_pin._kernels.pack_field`: one argument, for a fast dispatch) is
    ``[s, cancel, ke, ka, ku, det floor, K_P, K_I, K_D, idx, q, det K]``; the last n + 1
    entries receive (q, det K). Returns (dx, ok), ok: det K above the floor and every entry
    of dx finite.
    """
    n = M_upper.shape[0]
    s = int(pack[0])
    m = n - s
    cancel = pack[1] != 0.0
    KP, KI, KD = _unpack_gains(pack, m, 6)
    at = 6 + 3 * m * m
    idx = np.empty(n, dtype=np.int64)
    for i in range(n):
        idx[i] = int(pack[at + i])
    v = x[n : 2 * n]
    z1 = x[2 * n :]
    M, C, grad_V = _paper_terms(M_upper, Cp, g_pin, np.zeros(n), idx)
    tau, detK, yd, lu, piv, detM = _torque_from_terms(
        M, C, grad_V, v, z1, s, pack[2], pack[3], pack[4], KP, KI, KD, cancel
    )
    qdd = _acceleration_from_lu(lu, piv, detM, C, grad_V, v, tau, s)
    out = np.empty(x.shape[0])
    total = 0.0
    for i in range(n):
        out[i] = v[i]
        out[n + i] = qdd[i]
        pack[at + n + i] = x[i]
        total += v[i] * v[i] + qdd[i] * qdd[i]
    for i in range(m):
        out[2 * n + i] = yd[i]
        total += yd[i] * yd[i]
    pack[at + 2 * n] = detK
    ok = abs(detK) > pack[5] and abs(total) < np.inf
    return out, ok


#: M, C, g (Pinocchio's), idx, v, tau, s -> qdd (n,), the model's forward dynamics by LU
model_acceleration = _model_acceleration
#: the fused closed-loop vector field (see :func:`_closed_loop_field`)
closed_loop_field = _closed_loop_field


@_njit
def _closed_loop_field_many(MU, C, G, X, pack, out, ok):
    """:func:`_closed_loop_field` at the rows of X (B, 2n + m), from Pinocchio's terms of each
    row (MU, C (B, n, n), G (B, n)): out[j], ok[j] = the field at X[j], the same function
    called row after row (its numbers bit for bit; ``pack`` is left with the last row's q
    and det K)."""
    for j in range(X.shape[0]):
        dx, good = _closed_loop_field(MU[j], C[j], G[j], X[j], pack)
        out[j] = dx
        ok[j] = good


#: the fused field at many states (see :func:`_closed_loop_field_many`)
closed_loop_field_many = _closed_loop_field_many


# ---------------------------------------------------------------------- RK4 under a held force
# The arithmetic of the sampled-data plant step (pidpbc_pin.simulation.sampled): one call
# replaces four to ten small-array NumPy operations (about 0.4 us against 0.3-0.7 us each),
# element by element in the same order as the NumPy expressions, so the step is the same.


@_njit
def _rk4_gather(x, inv, q, v):
    """q, v = x[:n][inv], x[n:][inv] (Pinocchio's joint order) into the given buffers."""
    n = q.shape[0]
    for i in range(n):
        q[i] = x[inv[i]]
        v[i] = x[n + inv[i]]


@_njit
def _rk4_stage(q, v, vk, ak, c, qs, vs):
    """qs = q + c vk, vs = v + c ak (a Runge-Kutta stage's point)."""
    for i in range(q.shape[0]):
        qs[i] = q[i] + c * vk[i]
        vs[i] = v[i] + c * ak[i]


@_njit
def _rk4_finish(q, v, v2, v3, v4, a1, a2, a3, a4, h6, idx):
    """The RK4 step's end (q, v) + h/6 (k1 + 2 (k2 + k3) + k4), back in the paper's order
    (``idx``), and max |entry| (the divergence bound's argument)."""
    n = q.shape[0]
    out = np.empty(2 * n)
    big = 0.0
    for i in range(n):
        qi = q[i] + h6 * (v[i] + 2.0 * (v2[i] + v3[i]) + v4[i])
        vi = v[i] + h6 * (a1[i] + 2.0 * (a2[i] + a3[i]) + a4[i])
        out[idx[i]] = qi
        out[n + idx[i]] = vi
    for i in range(2 * n):
        if abs(out[i]) > big or out[i] != out[i]:
            big = abs(out[i])
    return out, big


rk4_gather = _rk4_gather
rk4_stage = _rk4_stage
rk4_finish = _rk4_finish


# ---------------------------------------------------------------------- a sampled-data tick
@_njit
def _sampled_tick_packed(
    M_upper, Cp, g_pin, spring_grad, idx, v, z_prev, y_prev, half_T, params, gains
):
    """One tick of the sampled-data PID (``PIDPBC.sampled_update``, exact derivative) in one
    call: y_{d,k} from the torque kernel at z_{k-1} (y_d does not depend on z1), Tustin's
    update z_k = z_{k-1} + T/2 (y_{d,k-1} + y_{d,k}) in the arithmetic of ``PIDPBC.tustin``
    (``half_T`` = 0.5 T), and the torque at z_k. Returns (tau, det K, z_k, y_{d,k}): those of
    two kernel calls around ``PIDPBC.tustin``, bit for bit, at one call's dispatch cost and
    one pass of the law (only its right side -K_I z1 changes between the two)."""
    s = int(params[0])
    cancel = params[1] != 0.0
    ke, ka, ku = params[2], params[3], params[4]
    KP, KI, KD = gains[0], gains[1], gains[2]
    M, C, grad_V = _paper_terms(M_upper, Cp, g_pin, spring_grad, idx)
    Y, X, Xdot_v, y, _, _, _ = _law_terms(M, C, grad_V, v, s, ka, ku, cancel)
    z = z_prev + half_T * (y_prev + y)
    tau, detK = _law_solve(Y, X, Xdot_v, y, grad_V, z, s, ke, ka, ku, KP, KI, KD, cancel)
    return tau, detK, z, y


sampled_tick_packed = _sampled_tick_packed


# ---------------------------------------------------------------------- the stepper's clamp
@_njit
def _held_tick_packed(
    M_upper, Cp, g_pin, spring_grad, idx, v, z_prev, y_prev, half_T, params, gains
):
    """The anti-windup of ``DiscretePIDPBC`` on a held integrator in one call: the torque at
    the held z_{k-1}, Tustin's z_k = z_{k-1} + T/2 (y_{d,k-1} + y_{d,k}) and the torque at
    z_k, in the arithmetic of :func:`_sampled_tick_packed` (bit for bit). Returns
    (tau at z_{k-1}, z_k, tau at z_k): one pass of the law, solved at the two z."""
    s = int(params[0])
    cancel = params[1] != 0.0
    ke, ka, ku = params[2], params[3], params[4]
    KP, KI, KD = gains[0], gains[1], gains[2]
    M, C, grad_V = _paper_terms(M_upper, Cp, g_pin, spring_grad, idx)
    Y, X, Xdot_v, y, _, _, _ = _law_terms(M, C, grad_V, v, s, ka, ku, cancel)
    tau_held, _ = _law_solve(Y, X, Xdot_v, y, grad_V, z_prev, s, ke, ka, ku, KP, KI, KD, cancel)
    z = z_prev + half_T * (y_prev + y)
    tau, _ = _law_solve(Y, X, Xdot_v, y, grad_V, z, s, ke, ka, ku, KP, KI, KD, cancel)
    return tau_held, z, tau


held_tick_packed = _held_tick_packed


# ---------------------------------------------------------------------- the LQR baseline
# pack (pidpbc_pin._kernels.pack_lqr): [s, idx (n), tau* (m), q* (n), K (m x 2n, row by row)]


@_inline
def _lqr_law(x, pack, n, m):
    """tau = tau* - K (x - x*), x* = (q*, 0): the law of ``pidpbc_pin.LQR``, each row of
    K (x - x*) summed left to right over (q - q*, qdot)."""
    at_tau = 1 + n
    at_q = at_tau + m
    at_k = at_q + n
    tau = np.empty(m)
    for i in range(m):
        row = at_k + i * 2 * n
        acc = 0.0
        for j in range(n):
            acc += pack[row + j] * (x[j] - pack[at_q + j])
        for j in range(n):
            acc += pack[row + n + j] * x[n + j]
        tau[i] = pack[at_tau + i] - acc
    return tau


@_njit
def _lqr_torque_packed(x, pack):
    """The LQR's torque (m,) at x = (q, qdot) (2n,) in the paper's order."""
    n = x.shape[0] // 2
    return _lqr_law(x, pack, n, n - int(pack[0]))


@_njit
def _lqr_field(M_upper, Cp, g_pin, x, pack):
    """dx/dt = (qdot, qdd) of the LQR closed loop on its own model, x = (q, qdot) (2n,).

    tau from :func:`_lqr_law` (the arithmetic of :func:`_lqr_torque_packed`), then qdd =
    M^-1 (G tau - C qdot - grad V) by :func:`_model_acceleration` on crba's M, C and gravity
    (Pinocchio's order, no springs). Returns (dx, ok), ok: every entry of dx finite.
    """
    n = M_upper.shape[0]
    s = int(pack[0])
    idx = np.empty(n, dtype=np.int64)
    for i in range(n):
        idx[i] = int(pack[1 + i])
    tau = _lqr_law(x, pack, n, n - s)
    qdd = _model_acceleration(M_upper, Cp, g_pin, np.zeros(n), idx, x[n : 2 * n], tau, s)
    out = np.empty(2 * n)
    ok = True
    for i in range(n):
        out[i] = x[n + i]
        out[n + i] = qdd[i]
        if not (abs(out[i]) < np.inf and abs(qdd[i]) < np.inf):  # also catches NaN
            ok = False
    return out, ok


#: x = (q, qdot), pack -> tau (m,), the LQR's law (pack from pidpbc_pin._kernels.pack_lqr)
lqr_torque_packed = _lqr_torque_packed
#: M, C, g (Pinocchio's), x, pack -> (dx/dt, ok), the LQR's closed loop on its model
lqr_field = _lqr_field


@_njit
def _lqr_field_many(MU, C, G, X, pack, out, ok):
    """:func:`_lqr_field` at the rows of X (B, 2n): out[j], ok[j] as
    :func:`_closed_loop_field_many`."""
    for j in range(X.shape[0]):
        dx, good = _lqr_field(MU[j], C[j], G[j], X[j], pack)
        out[j] = dx
        ok[j] = good


#: the LQR's closed loop at many states (see :func:`_lqr_field_many`)
lqr_field_many = _lqr_field_many
