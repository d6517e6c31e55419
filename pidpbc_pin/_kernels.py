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
of a 2-DOF robot, so the same algorithm is compiled with Numba (a dependency) in
:mod:`pidpbc_pin._kernels_numba`, imported on the first read of ``torque_exact_compiled``
(``HAVE_NUMBA`` says whether that worked; where Numba cannot be imported the NumPy path
serves, with a warning). The NumPy functions
:func:`gain_numpy` and :func:`drift_numpy` also serve ``PIDPBC.nonlinear_gain`` and
``PIDPBC.derivative_drift``; both paths are tested to agree.

The compiled module also holds the fused closed-loop vector field of ``PIDPBC.model_field``
(``closed_loop_field_compiled``): the same law, then the acceleration
:math:`\\ddot q = M^{-1}(G\\tau - C\\dot q - \\nabla V)` from the LU factors of M that
:math:`[Y \\mid \\ddot q_0] = M^{-1}[G \\mid r]` made, so that one evaluation of the
closed loop needs crba, the Coriolis matrix and gravity once each and no ``pin.aba``; and
that acceleration alone (``model_acceleration_compiled``), with which the engine's checked
evaluation reproduces the fused one bit for bit. For the LQR baseline (``LQR.model_field``),
``lqr_field_compiled`` evaluates :math:`\\tau = \\tau^\\star - K(x - x^\\star)` and that same
acceleration in one call, and ``lqr_torque_compiled`` the law alone, in the same arithmetic.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .robot import symmetrize_upper

__all__ = [
    "HAVE_NUMBA",
    "closed_loop_field_compiled",
    "closed_loop_field_many_compiled",
    "drift_numpy",
    "gain_numpy",
    "lqr_field_compiled",
    "lqr_field_many_compiled",
    "lqr_torque_compiled",
    "model_acceleration_compiled",
    "pack",
    "pack_field",
    "pack_lqr",
    "torque_exact_compiled",
    "torque_exact_numpy",
]

# Bound by _load_compiled on the first read of any (through __getattr__): whether Numba's
# kernels loaded, and those kernels, or None without Numba:
# torque_exact_compiled (M_upper, C, g, spring_grad, idx, v, z1, params, gains) -> (tau,
# det K, y_d); closed_loop_field_compiled (M_upper, C, g, x, pack) -> (dx/dt, ok), the fused
# vector field of the closed loop on the model (pack from pack_field); and
# model_acceleration_compiled (M_upper, C, g, spring_grad, idx, v, tau, s) -> qdd, the
# model's forward dynamics by LU of M (the arithmetic of the fused field); for the LQR
# baseline, lqr_torque_compiled (x, pack) -> tau and lqr_field_compiled (M_upper, C, g, x,
# pack) -> (dx/dt, ok), pack from pack_lqr; closed_loop_field_many_compiled and
# lqr_field_many_compiled (MU, C, G, X, pack, out, ok): those two fields at the rows of X.
HAVE_NUMBA: bool
torque_exact_compiled: Callable[..., tuple[np.ndarray, float, np.ndarray]] | None
closed_loop_field_compiled: Callable[..., tuple[np.ndarray, bool]] | None
model_acceleration_compiled: Callable[..., np.ndarray] | None
lqr_torque_compiled: Callable[..., np.ndarray] | None
lqr_field_compiled: Callable[..., tuple[np.ndarray, bool]] | None
closed_loop_field_many_compiled: Callable[..., None] | None
lqr_field_many_compiled: Callable[..., None] | None
_COMPILED = (
    "HAVE_NUMBA",
    "closed_loop_field_compiled",
    "closed_loop_field_many_compiled",
    "lqr_field_compiled",
    "lqr_field_many_compiled",
    "lqr_torque_compiled",
    "model_acceleration_compiled",
    "torque_exact_compiled",
)


def gain_numpy(
    M: np.ndarray, X: np.ndarray, s: int, ke: float, ka: float, ku: float, KD: np.ndarray
) -> np.ndarray:
    """K(q_u) = k_e I + K_D Gamma M^-1 G (eq. (15) [bark0]), M in the paper's order, X = m_aa^-1
    m_au."""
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
    """S = K_D (Gamma qdd_0 + Gammadot qdot) (eq. (16) [bfS], or its Prop. 4 counterpart).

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
    M = symmetrize_upper(M_upper)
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


def _load_compiled() -> None:
    """Import the Numba kernel (:mod:`pidpbc_pin._kernels_numba`) and set the two names.

    Without a working Numba the NumPy path serves, with a warning: it is an order of magnitude
    slower (about 20x per torque of the 2-DOF inclined cart-pendulum).
    """
    global HAVE_NUMBA, torque_exact_compiled, closed_loop_field_compiled
    global model_acceleration_compiled
    global lqr_torque_compiled, lqr_field_compiled
    global closed_loop_field_many_compiled, lqr_field_many_compiled
    try:
        from . import _kernels_numba
    except (ImportError, OSError) as exc:  # numba missing or broken
        import warnings

        warnings.warn(
            f"Numba could not be imported ({exc}); the torque law runs on its NumPy path, "
            "an order of magnitude slower. Reinstall numba (a dependency of pidpbc_pin) to "
            "fix this.",
            RuntimeWarning,
            stacklevel=3,
        )
        HAVE_NUMBA, torque_exact_compiled = False, None
        closed_loop_field_compiled = model_acceleration_compiled = None
        lqr_torque_compiled = lqr_field_compiled = None
        closed_loop_field_many_compiled = lqr_field_many_compiled = None
    else:
        HAVE_NUMBA, torque_exact_compiled = True, _kernels_numba.torque_exact_packed
        closed_loop_field_compiled = _kernels_numba.closed_loop_field
        model_acceleration_compiled = _kernels_numba.model_acceleration
        lqr_torque_compiled = _kernels_numba.lqr_torque_packed
        lqr_field_compiled = _kernels_numba.lqr_field
        closed_loop_field_many_compiled = _kernels_numba.closed_loop_field_many
        lqr_field_many_compiled = _kernels_numba.lqr_field_many


def __getattr__(name: str) -> Any:
    # the compiled names are set on first read: Numba's import costs a few tenths of a
    # second, paid at the first torque evaluation rather than at import.
    if name in _COMPILED:
        _load_compiled()
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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


def pack_field(
    s: int,
    cancel: bool,
    ke: float,
    ka: float,
    ku: float,
    det_floor: float,
    KP: np.ndarray,
    KI: np.ndarray,
    KD: np.ndarray,
    idx: np.ndarray,
) -> np.ndarray:
    """The one parameter array of ``closed_loop_field_compiled`` (each argument of a Numba
    call costs about 0.1 us to dispatch):

    ``[s, cancel, ke, ka, ku, det_floor, K_P, K_I, K_D (row by row), idx, q, det K]``, the
    last n + 1 entries (zeros here) being where the kernel leaves the q and det K of its last
    call.
    """
    n = len(idx)
    head = [float(s), 1.0 if cancel else 0.0, ke, ka, ku, det_floor]
    parts = [np.array(head, dtype=float)]
    parts += [np.ascontiguousarray(g, dtype=float).reshape(-1) for g in (KP, KI, KD)]
    parts += [np.asarray(idx, dtype=float), np.zeros(n + 1)]
    return np.concatenate(parts)


def pack_lqr(
    s: int, idx: np.ndarray, tau_star: np.ndarray, q_star: np.ndarray, K: np.ndarray
) -> np.ndarray:
    """The one parameter array of ``lqr_torque_compiled`` and ``lqr_field_compiled``:
    ``[s, idx (n), tau* (m), q* (n), K (m, 2n) row by row]`` (``idx``: the Pinocchio index
    of each coordinate, :attr:`~pidpbc_pin.Robot.velocity_index`)."""
    head = np.array([float(s)])
    parts = [head, np.asarray(idx, dtype=float), np.asarray(tau_star, dtype=float)]
    parts += [np.asarray(q_star, dtype=float), np.ascontiguousarray(K, dtype=float).reshape(-1)]
    return np.concatenate(parts)


#: A fused field: x -> (dx/dt, ok).
Field = Callable[[np.ndarray], tuple[np.ndarray, bool]]
#: The same field at the rows of X (B, dim): X -> (dX/dt (B, dim), ok (B,)).
FieldMany = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def pinocchio_field(
    robot: Any,
    kernel: Callable[..., tuple[np.ndarray, bool]],
    pack: np.ndarray,
    note: tuple[dict[str, Any], str, object] | None = None,
    many: Callable[..., None] | None = None,
) -> Field:
    """``field(x) = kernel(M_upper, C, g, x, pack)`` for a fused closed-loop kernel
    (``closed_loop_field_compiled``, ``lqr_field_compiled``): x = (q, qdot, ...) in the
    paper's order, M_upper, C and g from one call each of ``pin.crba``,
    ``pin.computeCoriolisMatrix`` and ``pin.computeGeneralizedGravity`` on the robot's data,
    at (q, qdot) in Pinocchio's order (one gather where the orders differ). ``note`` =
    (mapping, key, value): ``mapping[key] = value`` at every call (the PID-PBC marks that
    its last det K is the kernel's). The robot needs nq = nv (no continuous joints).

    With ``many`` (the kernel's row loop, ``closed_loop_field_many_compiled``...), the field
    also has ``field.many`` (:data:`FieldMany`): the same values at the rows of a stack of
    states, each Pinocchio function mapped over the rows (:mod:`pidpbc_pin._mapped`) and the
    kernel run over them in one compiled call, bit for bit ``field`` row after row at about
    three quarters of its cost (the dense output's extra stages take it).
    """
    import pinocchio as pin

    n, model, data = robot.n, robot.model, robot.data
    crba, coriolis = pin.crba, pin.computeCoriolisMatrix
    gravity = pin.computeGeneralizedGravity
    book, key, value = ({}, "", None) if note is None else note
    inv = robot.tangent_index
    perm = None if inv is None else np.concatenate([inv, n + inv])
    if perm is None:  # Pinocchio's order is the paper's
        n2 = 2 * n

        def field_plain(x: np.ndarray) -> tuple[np.ndarray, bool]:
            q = x[:n]
            Mu = crba(model, data, q)
            C = coriolis(model, data, q, x[n:n2])
            book[key] = value
            return kernel(Mu, C, gravity(model, data, q), x, pack)

        field: Field = field_plain
    else:

        def field_permuted(x: np.ndarray) -> tuple[np.ndarray, bool]:
            xp = x[perm]  # (q, qdot) in Pinocchio's order
            qp = xp[:n]
            Mu = crba(model, data, qp)
            C = coriolis(model, data, qp, xp[n:])
            book[key] = value
            return kernel(Mu, C, gravity(model, data, qp), x, pack)

        field = field_permuted
    if many is not None:
        field.many = _field_many(robot, many, pack, perm, (book, key, value))  # type: ignore[attr-defined]
    return field


def _field_many(
    robot: Any,
    many: Callable[..., None],
    pack: np.ndarray,
    perm: np.ndarray | None,
    note: tuple[dict[str, Any], str, object],
) -> FieldMany:
    """The ``field.many`` of :func:`pinocchio_field`."""
    import pinocchio as pin

    from ._mapped import calls, crba_calls, stack

    n, model, data = robot.n, robot.model, robot.data
    coriolis, gravity = pin.computeCoriolisMatrix, pin.computeGeneralizedGravity
    book, key, value = note

    def field_many(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        B = X.shape[0]
        XP = X[:, : 2 * n] if perm is None else X[:, perm]  # (q, qdot), Pinocchio's order
        Q, V = list(XP[:, :n]), list(XP[:, n:])
        MU = stack(crba_calls(model, data, Q), (B, n, n))
        C = stack(calls(coriolis, model, data, Q, V), (B, n, n))
        G = stack(calls(gravity, model, data, Q), (B, n))
        out, ok = np.empty_like(X), np.empty(B, dtype=np.bool_)
        book[key] = value
        many(MU, C, G, X, pack, out, ok)
        return out, ok

    return field_many
