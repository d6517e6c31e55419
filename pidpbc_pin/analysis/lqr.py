"""The LQR baseline: infinite-horizon linear-quadratic regulator on the tangent linearisation.

With the plant linearised at the equilibrium (q*, 0) with its holding torque
:math:`\\tau^\\star = \\nabla V_a(q^\\star)` (:func:`~pidpbc_pin.linearization.linearize`),
the controller is

.. math::

    \\tau = \\tau^\\star - K (x - x^\\star), \\qquad x = (q, \\dot q),
    \\quad x^\\star = (q^\\star, 0), \\qquad K = R^{-1} B^\\top P,

with P the stabilising solution of the continuous algebraic Riccati equation (CARE)

.. math::

    A^\\top P + P A - P B R^{-1} B^\\top P + Q = 0

(``scipy.linalg.solve_continuous_are``). The feed-forward :math:`\\tau^\\star` makes (q*, 0) an
equilibrium of the nonlinear closed loop, so it regulates to exactly q* (no offset from
gravity on an incline, unlike a pure state feedback). It minimises
:math:`\\int_0^\\infty \\delta x^\\top Q\\, \\delta x + \\delta\\tau^\\top R\\, \\delta\\tau\\, dt`
for the linearisation, and :math:`(x - x^\\star)^\\top P (x - x^\\star)` is a quadratic Lyapunov
function of the nonlinear closed loop near q*.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .. import _kernels, law
from .._lazy import LazyModule, lazy_type
from ..errors import ConfigurationError, GainError, UnstabilisableError
from ..iosys import controller_iosystem
from ..protocols import FloatArray
from ..robot import Robot
from .linearize import Linearization, linearize

#: scipy.linalg (0.5-0.7 s to import), loaded with the first Riccati solve
_linalg = LazyModule("scipy.linalg")

if TYPE_CHECKING:
    from control import NonlinearIOSystem
else:
    NonlinearIOSystem = lazy_type("control", "NonlinearIOSystem")

__all__ = ["LQR", "UnstabilisableError", "bryson_weights"]

#: ``field(x) -> (dx/dt, ok)`` of :meth:`LQR.model_field`
_Field = Callable[[np.ndarray], tuple[np.ndarray, bool]]
#: the controller state rate of a static feedback (read-only, shared)
_NO_STATE = np.zeros(0)
_NO_STATE.setflags(write=False)
#: the members that hold the LQR's law: a subclass overriding one keeps its own everywhere
_LAW_MEMBERS = ("control", "torque", "error")
#: caches rebuilt after unpickling (a closure over Pinocchio's data cannot be pickled)
_CACHES = ("_field", "_pack", "_plain")

#: Relative threshold under which the smallest singular value of a PBH matrix counts as 0.
RANK_TOLERANCE = 1e-9
#: Relative distance to the imaginary axis under which an eigenvalue counts as on it (a
#: defective eigenvalue, e.g. a double integrator's 0, is computed only to ~sqrt(eps)).
AXIS_TOLERANCE = 1e-6


def _fmt(z: complex) -> str:
    z = complex(z)
    return f"{z.real:.4g}" if abs(z.imag) <= 1e-12 * max(1.0, abs(z)) else f"{z:.4g}"


def _weight(name: str, value: ArrayLike, size: int, strict: bool) -> np.ndarray:
    """A weight matrix from a scalar, a diagonal (size,) or a (size, size) array, checked."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 or arr.shape == (size,):  # a diagonal
        arr = np.diag(np.broadcast_to(arr, (size,)))
    if arr.shape != (size, size):
        raise ConfigurationError(
            f"weight {name} has shape {np.shape(value)}; expected a scalar, ({size},) for a "
            f"diagonal or ({size}, {size})"
        )
    if not np.all(np.isfinite(arr)):
        raise GainError(f"weight {name} has non-finite entries")
    scale = max(1.0, float(np.abs(arr).max()))
    if (asym := float(np.abs(arr - arr.T).max())) > 1e-12 * scale:
        raise GainError(f"weight {name} must be symmetric (max |{name} - {name}^T| = {asym:.3g})")
    arr = 0.5 * (arr + arr.T)
    w = float(np.linalg.eigvalsh(arr)[0])
    if w <= 1e-14 * scale if strict else w < -1e-12 * scale:
        kind = "positive definite" if strict else "positive semi-definite"
        raise GainError(f"weight {name} must be {kind} (smallest eigenvalue {w:.3g})")
    arr.setflags(write=False)
    return arr


def bryson_weights(
    robot: Robot, q_max: ArrayLike, v_max: ArrayLike, tau_max: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """Bryson's rule: Q = diag(1/q_max^2, 1/v_max^2), R = diag(1/tau_max^2).

    Args:
        robot: the robot (for the sizes n and m).
        q_max: acceptable deviation per coordinate, scalar or (n,) [rad] or [m].
        v_max: acceptable velocity per coordinate, scalar or (n,) [rad/s] or [m/s].
        tau_max: acceptable torque per actuator, scalar or (m,) [N m] or [N].

    Returns:
        (Q, R) for :class:`LQR`.
    """
    parts = []
    n, m = robot.n, robot.m
    for name, val, size in (("q_max", q_max, n), ("v_max", v_max, n), ("tau_max", tau_max, m)):
        try:
            arr = np.asarray(val, dtype=float)
        except (TypeError, ValueError, OverflowError):  # text, ragged lists: refused below
            arr = np.full(size, np.nan)
        arr = np.full(size, arr) if arr.ndim == 0 else arr
        if arr.shape != (size,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise ConfigurationError(
                f"{name} = {val!r}: expected a positive scalar or {size} positive numbers"
            )
        parts.append(1.0 / arr**2)
    return np.diag(np.concatenate(parts[:2])), np.diag(parts[2])


def _dominant_states(w: np.ndarray, names: tuple[str, ...]) -> tuple[str, ...]:
    mag = np.abs(w)
    return tuple(names[i] for i in np.flatnonzero(mag >= 0.3 * mag.max()))


def _check_stabilisable(lin: Linearization, Q: np.ndarray) -> None:
    """PBH tests at every eigenvalue of A with Re >= 0 (reachability from B) and on the
    imaginary axis (observability through Q): the CARE has a stabilising solution iff both
    pass."""
    A, B = lin.A, lin.B
    scale = max(1.0, float(np.abs(A).max()), float(np.abs(B).max()))
    w, V = np.linalg.eigh(Q)
    Qh = (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T  # Q^(1/2), Q >= 0
    for lam in np.linalg.eigvals(A):
        if lam.real < -AXIS_TOLERANCE * scale:
            continue
        shifted = A - lam * np.eye(len(A))
        U, sv, _ = np.linalg.svd(np.hstack([shifted, B]))
        if sv[-1] <= RANK_TOLERANCE * scale:
            states = _dominant_states(U[:, -1], lin.state_names)
            raise UnstabilisableError(
                f"the linearisation at q* = {np.array2string(lin.q_star, precision=4)} is not "
                f"stabilisable: the mode with eigenvalue {_fmt(lam)} (Re >= 0 up to rounding), in "
                f"{', '.join(states)}, cannot be moved by the inputs "
                f"({', '.join(lin.input_names)}); no LQR (no linear feedback) stabilises q*",
                lam,
                states,
            )
        _, sv, Vh = np.linalg.svd(np.vstack([shifted, Qh]))
        if abs(lam.real) <= AXIS_TOLERANCE * scale and sv[-1] <= RANK_TOLERANCE * scale:
            states = _dominant_states(Vh[-1].conj(), lin.state_names)
            raise UnstabilisableError(
                f"weight Q does not see the mode with eigenvalue {_fmt(lam)} on the imaginary "
                f"axis (in {', '.join(states)}): the Riccati equation has no stabilising "
                "solution; put weight on those states",
                lam,
                states,
            )


class LQR:
    """LQR state feedback on the tangent linearisation at q*, with the holding torque.

    .. math::

        \\tau = \\tau^\\star - K\\,(x - x^\\star), \\qquad K = R^{-1}B^\\top P,
        \\qquad A^\\top P + PA - PBR^{-1}B^\\top P + Q = 0.

    **Default weights: Q = I_2n, R = I_m** in SI units ([rad] or [m], [rad/s] or [m/s], [N m]
    or [N]). The textbook choice, which needs no scale that a URDF may not carry (velocity
    and effort limits are often placeholders: the bundled models say 1000), and treats an
    error of 1 rad like one of 1 m. It is a fair untuned baseline: unlike PID-PBC gains it
    cannot be infeasible. For scaled weights use :func:`bryson_weights`.

    Args:
        robot: the :class:`~pidpbc_pin.Robot` (the nominal model).
        q_star: equilibrium (n,) in the paper's order; grad V_u(q_u*) must vanish.
        Q: state weight, scalar, (2n,) diagonal or (2n, 2n), symmetric positive semi-definite.
        R: input weight, scalar, (m,) diagonal or (m, m), symmetric positive definite.

    Attributes:
        robot, q_star, tau_star: the model, the set point, the holding torque grad V_a(q*).
        Q, R, P, K: the weights, the CARE solution (2n, 2n) and the gain (m, 2n).
        linearization: the plant's :class:`~pidpbc_pin.linearization.Linearization`.

    The engine's controller protocol: ``state_size`` 0, ``initial_state`` and ``control``
    (tau, empty), set-point changes through :meth:`with_setpoint` (a new CARE at the
    new equilibrium), ``control_unchecked`` for the hot loop and :meth:`model_field`, the
    closed loop on the model in one compiled call. Angles of continuous joints enter x - x*
    unwrapped, as everywhere in the library's minimal coordinates.

    Raises:
        EquilibriumError: q* is not an equilibrium of the plant for any torque.
        ConfigurationError: wrong shapes.
        GainError: weights not symmetric or not (semi-)definite;
            :class:`UnstabilisableError` (a GainError) when a mode with Re >= 0 cannot be
            reached from the inputs, naming it.

    >>> import numpy as np, pidpbc_pin as pp
    >>> lqr = pp.LQR(pp.load_model("cart_pendulum_incline"), np.zeros(2))
    >>> lqr.K.shape, bool(np.all(lqr.poles().real < 0))
    ((1, 4), True)
    """

    def __init__(
        self,
        robot: Robot,
        q_star: ArrayLike,
        Q: ArrayLike | None = None,
        R: ArrayLike | None = None,
    ) -> None:
        lin = linearize(robot, q_star)
        self.robot, self.linearization = robot, lin
        self.q_star, self.tau_star = lin.q_star, lin.tau_star
        self.Q = _weight("Q", 1.0 if Q is None else Q, 2 * robot.n, strict=False)
        self.R = _weight("R", 1.0 if R is None else R, robot.m, strict=True)
        _check_stabilisable(lin, self.Q)
        try:
            P = _linalg.solve_continuous_are(lin.A, lin.B, self.Q, self.R)
        except (np.linalg.LinAlgError, ValueError) as exc:  # the PBH tests missed a case
            raise GainError(
                f"the Riccati equation has no stabilising solution for these weights: {exc}"
            ) from exc
        self.P = 0.5 * (P + P.T)
        self.K = np.linalg.solve(self.R, lin.B.T @ self.P)
        for a in (self.P, self.K):
            a.setflags(write=False)

    def __getstate__(self) -> dict[str, object]:
        # the compiled-law caches (a closure over the robot's data) are rebuilt on first use
        return {k: v for k, v in self.__dict__.items() if k not in _CACHES}

    def __repr__(self) -> str:
        return (
            f"LQR({self.robot.name!r}, q_star={np.array2string(self.q_star, precision=4)}, "
            f"decay_rate={self.decay_rate():.4g})"
        )

    # ------------------------------------------------------------------ the protocol
    #: 0: a static state feedback.
    state_size = 0

    def initial_state(self, q0: ArrayLike, v0: ArrayLike) -> np.ndarray:
        """The (empty) controller state."""
        return np.zeros(0)

    def control(
        self, q: ArrayLike, v: ArrayLike, xi: ArrayLike | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(tau (m,) [N] or [N m], empty state rate): the engine's controller protocol."""
        return self.torque(q, v), np.zeros(0)

    def control_unchecked(
        self, q: FloatArray, v: FloatArray, xi: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """:meth:`control` without the argument checks, for the engine's hot loop: q, v
        finite float64 vectors (n,). The same numbers as :meth:`control` (the compiled law,
        :func:`pidpbc_pin.law.lqr_torque`, or :meth:`control` itself in a subclass that
        overrides the law); the empty state rate is a shared read-only array."""
        if not self._plain:
            return self.control(q, v, xi)
        return law.lqr_torque(np.concatenate((q, v)), self._pack), _NO_STATE

    def with_setpoint(self, q_star: ArrayLike) -> LQR:
        """The LQR with the same weights at another equilibrium (linearisation and CARE
        solved anew there)."""
        return type(self)(self.robot, q_star, self.Q, self.R)

    def state_jump(self, new: object, xi: ArrayLike) -> np.ndarray:
        """No controller state to carry across a set-point change."""
        return np.zeros(0)

    # ------------------------------------------------------------------ the law
    def error(self, q: ArrayLike, v: ArrayLike) -> np.ndarray:
        """x - x* = (q - q*, qdot), (2n,)."""
        q = self.robot.check_vector(q)
        v = self.robot.check_vector(v, "v")
        return np.concatenate([q - self.q_star, v])

    def torque(self, q: ArrayLike, v: ArrayLike) -> np.ndarray:
        """tau = tau* - K (x - x*), (m,) [N] or [N m].

        By the compiled law that :meth:`model_field` evaluates too
        (:func:`pidpbc_pin.law.lqr_torque`: each row of K (x - x*) summed left to right);
        where a subclass overrides :meth:`error`, by NumPy's ``K @ (x - x*)``.
        """
        if type(self).error is not LQR.error:
            return self.tau_star - self.K @ self.error(q, v)
        x = np.concatenate((self.robot.check_vector(q), self.robot.check_vector(v, "v")))
        return law.lqr_torque(x, self._pack)

    def poles(self) -> np.ndarray:
        """Eigenvalues of A - B K [1/s], by decreasing real part."""
        lin = self.linearization
        w = np.linalg.eigvals(lin.A - lin.B @ self.K)
        return w[np.lexsort((w.imag, -w.real))]

    def decay_rate(self) -> float:
        """-max Re of :meth:`poles` [1/s]."""
        return float(-np.max(self.poles().real))

    def closed_loop(self) -> Linearization:
        """The linear closed loop A - B K (B: a torque disturbance at the actuators)."""
        lin = self.linearization
        return replace(
            lin,
            A=lin.A - lin.B @ self.K,
            invariant=None,
            invariant_states=(),
            description=f"LQR closed loop on {self.robot.name!r}",
        )

    # ------------------------------------------------------------------ Lyapunov function
    def lyapunov(self, q: ArrayLike, v: ArrayLike) -> float:
        """V(x) = (x - x*)^T P (x - x*), the CARE's quadratic Lyapunov function."""
        e = self.error(q, v)
        return float(e @ self.P @ e)

    def lyapunov_rate(self, q: ArrayLike, v: ArrayLike) -> float:
        """dV/dt = 2 (x - x*)^T P f(x) along the **nonlinear** closed loop on the nominal
        model, f(x) = (qdot, qdd(q, qdot, tau(q, qdot))) by ``pin.aba``. Near x* it tends
        to -(x - x*)^T (Q + K^T R K)(x - x*)."""
        e = self.error(q, v)
        qv, vv = e[: self.robot.n] + self.q_star, e[self.robot.n :]
        f = np.concatenate([vv, self.robot.forward_dynamics(qv, vv, self.torque(qv, vv))])
        return float(2.0 * e @ self.P @ f)

    # ------------------------------------------------------------------ the fused closed loop
    def model_field(self) -> _Field | None:
        """The closed loop on the controller's own model as one compiled pass (cached):
        ``field(x) -> (dx/dt, ok)`` for x = (q, qdot) (2n,) in the paper's order
        (``state_size`` is 0),

        .. math::

            \\dot x = \\big(\\dot q,\\; M^{-1}(G\\tau - C\\dot q - \\nabla V)\\big),
            \\qquad \\tau = \\tau^\\star - K (x - x^\\star),

        from one call each of ``pin.crba``, ``pin.computeCoriolisMatrix`` and
        ``pin.computeGeneralizedGravity`` and a factorisation of M
        (:func:`pidpbc_pin.law.lqr_field`, its acceleration the PID-PBC's,
        :func:`pidpbc_pin.law.acceleration`; no ``pin.aba``, with which it agrees to
        rounding). ``ok`` is ``False`` where an entry of dx/dt is not
        finite (the engine then redoes the evaluation on its checked path, which names the
        cause). Unchecked: x must be a float64 vector of that size. Like the robot's
        Pinocchio data, the field serves one thread at a time.
        ``field.many(X) -> (dX/dt, ok)`` is the same at the rows of X (B, 2n).

        ``None`` where it does not apply: springs, continuous joints (nq != nv),
        or a subclass overriding the law (:meth:`control`, :meth:`torque` or
        :meth:`error`). The law has no saturation, integral action or stop condition, so
        the field is all of it: torque limits, disturbances and damping are the plant's,
        and there the engine does not take the field.
        """
        return self._field

    @functools.cached_property
    def _plain(self) -> bool:
        """Whether the class keeps the LQR's own law (no member of it overridden)."""
        cls = type(self)
        return all(getattr(cls, k) is getattr(LQR, k) for k in _LAW_MEMBERS)

    @functools.cached_property
    def _pack(self) -> np.ndarray:
        """The parameters of the compiled law (:func:`pidpbc_pin.law.pack_lqr`); the law
        compiled (:func:`pidpbc_pin.law.load`)."""
        law.load()
        r = self.robot
        return law.pack_lqr(r.s, r.velocity_index, self.tau_star, self.q_star, self.K)

    @functools.cached_property
    def _field(self) -> _Field | None:
        robot = self.robot
        if robot.has_continuous_joints or robot.has_springs or not self._plain:
            return None
        return _kernels.pinocchio_field(robot, law.lqr_field, self._pack, many=law.lqr_field_many)

    def to_iosystem(self, name: str | None = None) -> NonlinearIOSystem:
        """The static feedback as a ``control.NonlinearIOSystem``
        (:func:`pidpbc_pin.iosys.controller_iosystem`): inputs ``q_<joint>``, ``v_<joint>``,
        no state, outputs ``tau_<joint>``."""
        return controller_iosystem(self, name=name)
