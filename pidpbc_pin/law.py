"""The PID-PBC law, written once: K(q_u), S, y_d, the torque (exact and filtered), the Tustin
tick and the model's acceleration, compiled with Numba, over a stack of N >= 1 states.

From ``pin.crba``'s upper triangle, ``pin.computeCoriolisMatrix`` and
``pin.computeGeneralizedGravity`` (Pinocchio's velocity order; gathered into the paper's
order q = (q_u, q_a) by :func:`gather`), with :math:`X = m_{aa}^{-1} m_{au}` and
:math:`\\Gamma = [(k_a - k_u) X,\\ k_a I]`:

.. math::

    y_d = \\Gamma \\dot q \\quad\\text{(eq. (13) [yd1], :func:`output`)},\\qquad
    [Y \\mid \\ddot q_0] = M^{-1} [G \\mid r],\\quad
    r = -C\\dot q - \\begin{bmatrix}\\nabla_u V \\\\ 0\\end{bmatrix}
    \\ (\\text{or } -C\\dot q - \\nabla V \\text{ without cancellation, Prop. 4}),

    K = k_e I + K_D \\Gamma Y \\ \\text{(eq. (15) [bark0])},\\qquad
    S = K_D\\big(\\Gamma \\ddot q_0 + (k_a - k_u)\\dot X \\dot q_u\\big)
    \\ \\text{(eq. (16) [bfS])},\\qquad
    \\dot X = m_{aa}^{-1}(\\dot m_{au} - \\dot m_{aa} X),\\ \\dot M = C + C^\\top

(both in :func:`drift_and_gain`; K by :func:`gain`, which :func:`gain_many` shares), and the
torque of eq. (14) [bark] (:func:`exact_torque`)

.. math::

    K u = -K_P y_d - K_I z_1 - S,\\qquad \\tau = u + \\nabla_a V \\ (\\text{or } u),

or of eq. (17) [appdif] (:func:`filtered_torque`),
:math:`k_e u = -K_P y_d - K_I z_1 - K_D a (y_d - z_2)`; Tustin's rule
:math:`z_{1,k} = z_{1,k-1} + \\tfrac T2 (y_{d,k-1} + y_{d,k})` (:func:`tick`); and the
acceleration :math:`\\ddot q = M^{-1}(G\\tau - C\\dot q - \\nabla V)` (:func:`acceleration`).
Every small linear system is solved by one routine, :func:`solve` (Gaussian elimination with
partial pivoting, in place). Explicit loops: at these sizes BLAS's call overhead dominates.

**Steps and entry points.** The steps above are compiled into their callers (Numba's
``inline="always"``) and work in a workspace (:func:`workspace`) that an entry point
allocates once a call, so the loop over the states allocates nothing. The entry points:
:func:`torque` (one state), :func:`field` / :func:`field_many` (the closed loop on the model,
one state / the rows of a stack), :func:`tick` / :func:`held_tick` (the sampled-data PID),
:func:`filtered` / :func:`filtered_many`, :func:`evaluate_many` (every term at N states: the
recorded signals, ``nonlinear_gain``, ``derivative_drift``, ``y_d``), :func:`gain_many` (K and
det K at a stack from its gain-independent parts: the analysis' sample banks) and the LQR
baseline's :func:`lqr_torque` / :func:`lqr_field` / :func:`lqr_field_many`
(whose acceleration is :func:`acceleration`, the same as the PID-PBC's).

**Compilation.** Numba is imported on the first :func:`load` (the first torque of a process),
not with the package; until then the names above are the plain Python functions, which
:func:`load` replaces by compiled ones (``cache=True``: the machine code is kept on disk, in
the package's ``__pycache__`` when writable, else Numba's per-user cache directory;
``NUMBA_CACHE_DIR`` overrides both). Where no writable place exists the kernels are compiled in
every process, with a warning naming the fix. Numba is a dependency: without it the law does
not run (:func:`load` raises an ImportError that says so).

**Parameters.** One float array (:func:`pack`): ``[s, cancel, ke, ka, ku, det floor, filter a,
K_P, K_I, K_D (row by row), idx (n), q (n), det K]``, ``idx[i]`` the Pinocchio index of the
paper's coordinate i; the last n + 1 entries receive the q and det K of the last
:func:`field` call. The LQR takes ``[s, idx, ...]`` (:func:`pack_lqr`).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = [
    "HEAD",
    "SINGULAR_GAIN_TOLERANCE",
    "acceleration",
    "compile_function",
    "coupling",
    "drift_and_gain",
    "evaluate_many",
    "evaluate_outputs",
    "exact_torque",
    "field",
    "field_many",
    "gain",
    "gain_many",
    "gamma_times",
    "filtered",
    "filtered_many",
    "filtered_torque",
    "gather",
    "held_tick",
    "load",
    "lqr_field",
    "lqr_field_many",
    "lqr_torque",
    "output",
    "pack",
    "pack_lqr",
    "prepare",
    "solve",
    "tick",
    "torque",
    "workspace",
]

#: Relative threshold under which |det K(q_u)| counts as singular (``PIDPBC.torque``,
#: ``PIDPBC.check_det``, the recorded signals): |det K| <= tol |k_e|^m.
SINGULAR_GAIN_TOLERANCE = 1e-12

#: Entries of the parameter array before the gains: s, cancel, ke, ka, ku, det floor, a.
HEAD = 7

#: name -> Numba options of every function :func:`load` compiles: the steps are compiled into
#: their callers (``inline="always"``), :func:`solve` and the entry points are ordinary
#: compiled functions
_COMPILED: dict[str, dict[str, str]] = {}
_state = {"loaded": False, "warned": False}


def _entry(fn: Callable[..., Any], **options: str) -> Callable[..., Any]:
    _COMPILED[fn.__name__] = options
    return fn


def _step(fn: Callable[..., Any]) -> Callable[..., Any]:
    return _entry(fn, inline="always")


def compile_function(fn: Callable[..., Any], **options: Any) -> Any:
    """``numba.njit(cache=True, **options)(fn)``, or without the cache where Numba has nowhere
    to write it (once, a RuntimeWarning naming ``NUMBA_CACHE_DIR``).

    Raises:
        ImportError: Numba cannot be imported (it is a dependency of pidpbc_pin).
    """
    try:
        import numba  # third-party and heavy: loaded with the first compiled call
    except (ImportError, OSError) as exc:
        raise ImportError(
            f"Numba could not be imported ({exc}); pidpbc_pin's control law is compiled with "
            "Numba, a dependency: reinstall numba to fix this."
        ) from exc
    try:
        return numba.njit(cache=True, **options)(fn)
    except RuntimeError as exc:  # "cannot cache function ...: no locator available"
        if not _state["warned"]:
            _state["warned"] = True
            warnings.warn(
                f"Numba cannot cache the torque kernel ({exc}): it is compiled in every "
                "process (a few seconds). Set NUMBA_CACHE_DIR to a writable directory to keep "
                "the compiled code.",
                RuntimeWarning,
                stacklevel=3,
            )
        return numba.njit(**options)(fn)


def load() -> None:
    """Replace the module's functions by their compiled versions (once; idempotent).

    The steps are inlined into their callers (splitting the law into them costs no call);
    :func:`solve`, called from several steps, stays an ordinary compiled function (inlining
    it too saves 0.2-0.3 us a call but triples the first compile).

    Raises:
        ImportError: Numba cannot be imported (it is a dependency of pidpbc_pin).
    """
    if _state["loaded"]:
        return
    space = globals()
    for name, options in _COMPILED.items():
        space[name] = compile_function(space[name], **options)
    _state["loaded"] = True


# ---------------------------------------------------------------------- parameters
def pack(
    s: int,
    cancel: bool,
    ke: float,
    ka: float,
    ku: float,
    det_floor: float,
    filter_a: float,
    KP: np.ndarray,
    KI: np.ndarray,
    KD: np.ndarray,
    idx: np.ndarray,
) -> np.ndarray:
    """The parameter array of the law's entry points (one argument: each argument of a Numba
    call costs about 0.1 us to dispatch); see the module docstring."""
    head = [s, cancel, ke, ka, ku, det_floor, filter_a]
    gains = [np.ravel(g) for g in (KP, KI, KD)]
    return np.concatenate([head, *gains, idx, np.zeros(len(idx) + 1)], dtype=float)


def pack_lqr(
    s: int, idx: np.ndarray, tau_star: np.ndarray, q_star: np.ndarray, K: np.ndarray
) -> np.ndarray:
    """``[s, idx (n), tau* (m), q* (n), K (m, 2n) row by row]``: the parameters of
    :func:`lqr_torque` and :func:`lqr_field`."""
    return np.concatenate([[s], idx, tau_star, q_star, np.ravel(K)], dtype=float)


# ---------------------------------------------------------------------- the one solve
@_entry
def solve(a, x):
    """x <- a^-1 x in place (a (p, p) overwritten by its LU factors, x (p, r)); returns det a.

    Gaussian elimination with partial pivoting on [a | x]. Where a pivot is exactly 0 the
    determinant is 0 and x is NaN.
    """
    n, r = a.shape[0], x.shape[1]
    det = 1.0
    for c in range(n):
        p, big = c, abs(a[c, c])
        for i in range(c + 1, n):
            if abs(a[i, c]) > big:
                p, big = i, abs(a[i, c])
        if p != c:
            det = -det
            for j in range(c, n):
                a[c, j], a[p, j] = a[p, j], a[c, j]
            for j in range(r):
                x[c, j], x[p, j] = x[p, j], x[c, j]
        piv = a[c, c]
        det *= piv
        if piv == 0.0:
            x[:, :] = np.nan
            return 0.0
        for i in range(c + 1, n):
            f = a[i, c] / piv
            if f != 0.0:
                for j in range(c + 1, n):
                    a[i, j] -= f * a[c, j]
                for j in range(r):
                    x[i, j] -= f * x[c, j]
    for c in range(n - 1, -1, -1):
        for j in range(r):
            acc = x[c, j]
            for i in range(c + 1, n):
                acc -= a[c, i] * x[i, j]
            x[c, j] = acc / a[c, c]
    return det


# ---------------------------------------------------------------------- the steps
@_step
def workspace(n, s):
    """The arrays the steps work in, for n coordinates of which s unactuated (m = n - s):
    (M, C, grad V, LU scratch (n, n), [Y | qdd_0] (n, m + 1), scratch (m, m), [X | m_aa^-1]
    (m, s + m), mdot_au - mdot_aa X (m, s), Xdot qdot_u (m), y_d (m), K (m, m), S (m),
    u (m, 1), Gamma [Y | qdd_0] (m, m + 1), right side (n, 1))."""
    m = n - s
    return (
        np.empty((n, n)),
        np.empty((n, n)),
        np.empty(n),
        np.empty((n, n)),
        np.empty((n, m + 1)),
        np.empty((m, m)),
        np.empty((m, s + m)),
        np.empty((m, s)),
        np.empty(m),
        np.empty(m),
        np.empty((m, m)),
        np.empty(m),
        np.empty((m, 1)),
        np.empty((m, m + 1)),
        np.empty((n, 1)),
    )


@_step
def gather(Mu, Cp, gp, spring, P, at, with_c, w):
    """M (mirrored from crba's upper triangle), C (zero unless ``with_c``) and grad V =
    gravity + springs into the workspace, in the paper's order (``P[at + i]``: the Pinocchio
    index of coordinate i)."""
    M, C, gv = w[0], w[1], w[2]
    n = Mu.shape[0]
    for i in range(n):
        pi = int(P[at + i])
        gv[i] = gp[pi] + spring[i]
        for j in range(n):
            pj = int(P[at + j])
            M[i, j] = Mu[pi, pj] if pi <= pj else Mu[pj, pi]
            C[i, j] = Cp[pi, pj] if with_c else 0.0


@_step
def coupling(v, s, w):
    """X = m_aa^-1 m_au and m_aa^-1 (one :func:`solve`), and Xdot qdot_u with
    Xdot = m_aa^-1 (mdot_au - mdot_aa X), Mdot = C + C^T (eq. (22) [dotvn])."""
    M, C, B, XA, T, Xdv = w[0], w[1], w[5], w[6], w[7], w[8]
    m = M.shape[0] - s
    for i in range(m):
        for j in range(m):
            B[i, j] = M[s + i, s + j]
            XA[i, s + j] = 1.0 if i == j else 0.0
        for j in range(s):
            XA[i, j] = M[s + i, j]
    solve(B, XA)
    for i in range(m):
        for j in range(s):
            acc = C[s + i, j] + C[j, s + i]
            for k in range(m):
                acc -= (C[s + i, s + k] + C[s + k, s + i]) * XA[k, j]
            T[i, j] = acc
    for i in range(m):
        acc = 0.0
        for j in range(s):
            xd = 0.0
            for k in range(m):
                xd += XA[i, s + k] * T[k, j]
            acc += xd * v[j]
        Xdv[i] = acc


@_step
def output(v, s, ka, ku, w):
    """y_d = (k_a - k_u) X qdot_u + k_a qdot_a (eq. (13) [yd1]), into the workspace."""
    XA, yd = w[6], w[9]
    m = yd.shape[0]
    kd = ka - ku
    for i in range(m):
        acc = 0.0
        for j in range(s):
            acc += XA[i, j] * v[j]
        yd[i] = kd * acc + ka * v[s + i]


@_step
def gamma_times(X, R, ka, kd, GY):
    """GY = Gamma R, Gamma = [(k_a - k_u) X, k_a I] (eq. (13) [yd1]), ``kd`` = k_a - k_u, for
    R (n, r) and X (m, >= s) whose first s columns are m_aa^-1 m_au; GY (m, r)."""
    m, r = GY.shape
    s = R.shape[0] - m
    for i in range(m):
        for j in range(r):
            acc = ka * R[s + i, j]
            for k in range(s):
                acc += kd * X[i, k] * R[k, j]
            GY[i, j] = acc


@_step
def gain(GY, ke, P, at_kd, K):
    """K = k_e I + K_D Gamma Y (eq. (15) [bark0]) from GY = Gamma Y (m, >= m), K_D row by row
    at ``P[at_kd:]``."""
    m = K.shape[0]
    for i in range(m):
        for j in range(m):
            acc = ke if i == j else 0.0
            for p in range(m):
                acc += P[at_kd + i * m + p] * GY[p, j]
            K[i, j] = acc


@_step
def drift_and_gain(v, s, cancel, ke, ka, ku, P, w):
    """K = k_e I + K_D Gamma M^-1 G (eq. (15) [bark0]) and S = K_D (Gamma qdd_0 + (k_a - k_u)
    Xdot qdot_u) (eq. (16) [bfS]) from [Y | qdd_0] = M^-1 [G | r] (one :func:`solve`)."""
    M, C, gv, A, R = w[0], w[1], w[2], w[3], w[4]
    XA, Xdv, K, S, GY = w[6], w[8], w[10], w[11], w[13]
    n = M.shape[0]
    m = n - s
    kd = ka - ku
    at_kd = HEAD + 2 * m * m
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc -= C[i, j] * v[j]
            A[i, j] = M[i, j]
        if (not cancel) or i < s:
            acc -= gv[i]
        R[i, m] = acc
        for j in range(m):
            R[i, j] = 1.0 if i == s + j else 0.0
    solve(A, R)
    gamma_times(XA, R, ka, kd, GY)
    gain(GY, ke, P, at_kd, K)
    for i in range(m):
        Si = 0.0
        for p in range(m):
            Si += P[at_kd + i * m + p] * (GY[p, m] + kd * Xdv[p])
        S[i] = Si


@_step
def prepare(Mu, Cp, gp, spring, v, P, with_c, full, w):
    """Everything of the law that does not depend on z1, into the workspace: M, C, grad V,
    X, y_d and (``full``) K and S."""
    s = int(P[0])
    m = Mu.shape[0] - s
    gather(Mu, Cp, gp, spring, P, HEAD + 3 * m * m, with_c, w)
    coupling(v, s, w)
    output(v, s, P[3], P[4], w)
    if full:
        drift_and_gain(v, s, P[1] != 0.0, P[2], P[3], P[4], P, w)


@_step
def exact_torque(z1, P, w, tau):
    """tau of eq. (14) [bark]: K u = -K_P y_d - K_I z1 - S solved (one :func:`solve`), then
    tau = u + grad_a V (or u without cancellation); returns det K."""
    gv, B, yd, K, S, u = w[2], w[5], w[9], w[10], w[11], w[12]
    m = yd.shape[0]
    s = gv.shape[0] - m
    for i in range(m):
        acc = -S[i]
        for p in range(m):
            acc -= P[HEAD + i * m + p] * yd[p] + P[HEAD + m * m + i * m + p] * z1[p]
            B[i, p] = K[i, p]
        u[i, 0] = acc
    det = solve(B, u)
    cancel = P[1] != 0.0
    for i in range(m):
        tau[i] = u[i, 0] + (gv[s + i] if cancel else 0.0)
    return det


@_step
def filtered_torque(z1, z2, P, w, tau):
    """tau of eq. (17) [appdif]: k_e u = -K_P y_d - K_I z1 - K_D a (y_d - z2), tau = u +
    grad_a V (or u)."""
    gv, yd = w[2], w[9]
    m = yd.shape[0]
    s = gv.shape[0] - m
    ke, a = P[2], P[6]
    cancel = P[1] != 0.0
    for i in range(m):
        acc = 0.0
        for p in range(m):
            acc += P[HEAD + i * m + p] * yd[p] + P[HEAD + m * m + i * m + p] * z1[p]
            acc += P[HEAD + 2 * m * m + i * m + p] * (a * (yd[p] - z2[p]))
        tau[i] = -acc / ke + (gv[s + i] if cancel else 0.0)


@_step
def acceleration(v, tau, s, w, qdd):
    """qdd = M^-1 (G tau - C qdot - grad V) (one :func:`solve` on a copy of M): the forward
    dynamics of the model, eq. (1) [lagr]."""
    M, C, gv, A, b = w[0], w[1], w[2], w[3], w[14]
    n = M.shape[0]
    for i in range(n):
        acc = -gv[i]
        for j in range(n):
            acc -= C[i, j] * v[j]
            A[i, j] = M[i, j]
        if i >= s:
            acc += tau[i - s]
        b[i, 0] = acc
    solve(A, b)
    for i in range(n):
        qdd[i] = b[i, 0]


@_step
def _prepared(Mu, Cp, gp, spring, v, P, full):
    """A new workspace holding :func:`prepare`'s terms (C and K, S with ``full``), and an
    empty torque (m,)."""
    w = workspace(Mu.shape[0], int(P[0]))
    prepare(Mu, Cp, gp, spring, v, P, full, full, w)
    return w, np.empty(w[9].shape[0])


@_step
def _scratch(n, P):
    """A new workspace, no springs (n,) and a torque (m,), for s = ``P[0]``."""
    s = int(P[0])
    return workspace(n, s), np.zeros(n), np.empty(n - s)


# ---------------------------------------------------------------------- entry points
@_entry
def torque(Mu, Cp, gp, spring, v, z1, P):
    """(tau, det K, y_d) of eq. (14) [bark] at one state."""
    w, tau = _prepared(Mu, Cp, gp, spring, v, P, True)
    det = exact_torque(z1, P, w, tau)
    return tau, det, w[9]


@_entry
def tick(Mu, Cp, gp, spring, v, z_prev, y_prev, half_T, P):
    """One tick of the sampled-data PID (exact derivative): y_{d,k} (independent of z1),
    Tustin's z_k = z_{k-1} + T/2 (y_{d,k-1} + y_{d,k}) (``half_T`` = T/2; the arithmetic of
    ``PIDPBC.tustin``) and the torque at z_k. Returns (tau, det K, z_k, y_{d,k})."""
    w, tau = _prepared(Mu, Cp, gp, spring, v, P, True)
    z = z_prev + half_T * (y_prev + w[9])
    det = exact_torque(z, P, w, tau)
    return tau, det, z, w[9]


@_entry
def held_tick(Mu, Cp, gp, spring, v, z_prev, y_prev, half_T, P):
    """The anti-windup of ``DiscretePIDPBC`` on a held integrator: (tau at z_{k-1}, z_k,
    tau at z_k), Tustin's z_k as in :func:`tick`; one pass of the law solved at both z."""
    w, held = _prepared(Mu, Cp, gp, spring, v, P, True)
    exact_torque(z_prev, P, w, held)
    z = z_prev + half_T * (y_prev + w[9])
    tau = np.empty(held.shape[0])
    exact_torque(z, P, w, tau)
    return held, z, tau


@_entry
def filtered(Mu, gp, spring, v, z1, z2, P):
    """(tau, y_d) of eq. (17) [appdif] at one state (M and gravity only)."""
    w, tau = _prepared(Mu, Mu, gp, spring, v, P, False)
    filtered_torque(z1, z2, P, w, tau)
    return tau, w[9]


@_entry
def filtered_many(MU, G, SPR, V, Z1, Z2, P, tau, yd):
    """:func:`filtered` at the rows of the stacks, into tau (N, m) and yd (N, m)."""
    w = workspace(MU.shape[1], int(P[0]))
    for k in range(V.shape[0]):
        prepare(MU[k], MU[k], G[k], SPR[k], V[k], P, False, False, w)
        filtered_torque(Z1[k], Z2[k], P, w, tau[k])
        yd[k] = w[9]


@_step
def _field_at(Mu, Cp, gp, x, P, w, spring, tau, out):
    """dx/dt = (qdot, qdd, y_d) of the PID-PBC closed loop on its model at x = (q, qdot, z1)
    into ``out``; (q, det K) into P's tail; returns ok (det K above the floor, dx finite)."""
    n = Mu.shape[0]
    s = int(P[0])
    m = n - s
    v = x[n : 2 * n]
    prepare(Mu, Cp, gp, spring, v, P, True, True, w)
    det = exact_torque(x[2 * n :], P, w, tau)
    qdd = out[n : 2 * n]
    acceleration(v, tau, s, w, qdd)
    at = HEAD + 3 * m * m + n
    total = 0.0
    for i in range(n):
        out[i] = v[i]
        P[at + i] = x[i]
        total += v[i] * v[i] + qdd[i] * qdd[i]
    yd = w[9]
    for i in range(m):
        out[2 * n + i] = yd[i]
        total += yd[i] * yd[i]
    P[at + n] = det
    return abs(det) > P[5] and abs(total) < np.inf


@_entry
def field(Mu, Cp, gp, x, P):
    """(dx/dt, ok) of :func:`_field_at` at one state (no springs)."""
    w, spring, tau = _scratch(Mu.shape[0], P)
    out = np.empty(x.shape[0])
    return out, _field_at(Mu, Cp, gp, x, P, w, spring, tau, out)


@_entry
def field_many(MU, C, G, X, P, out, ok):
    """:func:`field` at the rows of X (B, 2n + m), from Pinocchio's terms of each row (MU, C
    (B, n, n), G (B, n)), into out (B, 2n + m) and ok (B,)."""
    w, spring, tau = _scratch(MU.shape[1], P)
    for k in range(X.shape[0]):
        ok[k] = _field_at(MU[k], C[k], G[k], X[k], P, w, spring, tau, out[k])


@_entry
def gain_many(X, Y, P, K, det):
    """K(q_u) of eq. (15) [bark0] and det K at the rows of the stacks X = m_aa^-1 m_au
    (N, m, s) and Y = M^-1 G (N, n, m) (the gain-independent parts, e.g. Y of
    :func:`evaluate_many`), for the gains of P (:func:`pack`), into K (N, m, m) and det (N,)."""
    N, m = K.shape[0], K.shape[1]
    GY = np.empty((m, m))
    B = np.empty((m, m))
    none = np.empty((m, 0))
    for k in range(N):
        gamma_times(X[k], Y[k], P[3], P[3] - P[4], GY)
        gain(GY, P[2], P, HEAD + 2 * m * m, K[k])
        B[:, :] = K[k]
        det[k] = solve(B, none)


def evaluate_outputs(N: int, n: int, m: int) -> tuple[np.ndarray, ...]:
    """Arrays for :func:`evaluate_many`'s ``out`` at N states: tau (N, m), det K (N),
    y_d (N, m), K (N, m, m), Y (N, n, m), a (N, n), grad V (N, n), quad (N, 2), S (N, m)."""
    return (
        np.empty((N, m)),
        np.empty(N),
        np.empty((N, m)),
        np.empty((N, m, m)),
        np.empty((N, n, m)),
        np.empty((N, n)),
        np.empty((N, n)),
        np.empty((N, 2)),
        np.empty((N, m)),
    )


@_entry
def evaluate_many(MU, C, G, SPR, V, Z1, P, with_c, out):
    """Every term of the law at the rows of the stacks (MU, C (N, n, n) Pinocchio's; G (N, n);
    SPR, V (N, n), Z1 (N, m) paper order), into ``out`` = (tau (N, m), det K (N), y_d (N, m),
    K (N, m, m), Y = M^-1 G (N, n, m), a = M^-1 (-C qdot - grad V) (N, n), grad V (N, n),
    quad (N, 2), S (N, m)); without C (``with_c`` false, C a dummy) tau, a and S are NaN.

    quad holds the quadratic forms of the storage functions (eq. (6) [newstofun1]/2):
    1/2 qdot_u^T (m_uu - m_au^T X) qdot_u and 1/2 e^T m_aa e, e = X qdot_u + qdot_a.
    """
    tau, det, yd, K, Y, a, gv, quad, S = out
    N, n = V.shape
    s = int(P[0])
    m = n - s
    cancel = P[1] != 0.0
    w = workspace(n, s)
    M, wgv, R, XA, wyd, wK, wS = w[0], w[2], w[4], w[6], w[9], w[10], w[11]
    e = np.empty(m)
    for k in range(N):
        v = V[k]
        prepare(MU[k], C[k if with_c else 0], G[k], SPR[k], v, P, with_c, True, w)
        det[k] = exact_torque(Z1[k], P, w, tau[k])
        for i in range(n):
            gv[k, i] = wgv[i]
            acc = R[i, m]
            for j in range(m):
                Y[k, i, j] = R[i, j]
                if cancel:
                    acc -= R[i, j] * wgv[s + j]
            a[k, i] = acc if with_c else np.nan
        for i in range(m):
            yd[k, i] = wyd[i]
            S[k, i] = wS[i] if with_c else np.nan
            for j in range(m):
                K[k, i, j] = wK[i, j]
            if not with_c:
                tau[k, i] = np.nan
            acc = v[s + i]
            for j in range(s):
                acc += XA[i, j] * v[j]
            e[i] = acc
        hu = 0.0
        for i in range(s):
            for j in range(s):
                mus = M[i, j]
                for p in range(m):
                    mus -= M[s + p, i] * XA[p, j]
                hu += v[i] * mus * v[j]
        ha = 0.0
        for i in range(m):
            for j in range(m):
                ha += e[i] * M[s + i, s + j] * e[j]
        quad[k, 0], quad[k, 1] = 0.5 * hu, 0.5 * ha


# ---------------------------------------------------------------------- the LQR baseline
@_step
def _lqr_law(x, H, n, m, tau):
    """tau = tau* - K (x - x*), x* = (q*, 0), H from :func:`pack_lqr`, each row of
    K (x - x*) summed left to right over (q - q*, qdot)."""
    at_tau = 1 + n
    at_q = at_tau + m
    at_k = at_q + n
    for i in range(m):
        row = at_k + i * 2 * n
        acc = 0.0
        for j in range(n):
            acc += H[row + j] * (x[j] - H[at_q + j])
        for j in range(n):
            acc += H[row + n + j] * x[n + j]
        tau[i] = H[at_tau + i] - acc


@_entry
def lqr_torque(x, H):
    """The LQR's torque (m,) at x = (q, qdot) (2n,) in the paper's order."""
    n = x.shape[0] // 2
    m = n - int(H[0])
    tau = np.empty(m)
    _lqr_law(x, H, n, m, tau)
    return tau


@_step
def _lqr_field_at(Mu, Cp, gp, x, H, w, spring, tau, out):
    n = Mu.shape[0]
    s = int(H[0])
    _lqr_law(x, H, n, n - s, tau)
    gather(Mu, Cp, gp, spring, H, 1, True, w)
    acceleration(x[n : 2 * n], tau, s, w, out[n : 2 * n])
    ok = True
    for i in range(n):
        out[i] = x[n + i]
        if not (abs(out[i]) < np.inf and abs(out[n + i]) < np.inf):  # also catches NaN
            ok = False
    return ok


@_entry
def lqr_field(Mu, Cp, gp, x, H):
    """(dx/dt, ok) of the LQR closed loop on its model, x = (q, qdot): tau of
    :func:`_lqr_law`, qdd of :func:`acceleration` (no springs)."""
    w, spring, tau = _scratch(Mu.shape[0], H)
    out = np.empty(x.shape[0])
    return out, _lqr_field_at(Mu, Cp, gp, x, H, w, spring, tau, out)


@_entry
def lqr_field_many(MU, C, G, X, H, out, ok):
    """:func:`lqr_field` at the rows of X (B, 2n)."""
    w, spring, tau = _scratch(MU.shape[1], H)
    for k in range(X.shape[0]):
        ok[k] = _lqr_field_at(MU[k], C[k], G[k], X[k], H, w, spring, tau, out[k])
