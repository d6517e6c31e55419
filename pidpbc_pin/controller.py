"""The PID passivity-based controller of Romero, Donaire, Ortega (2018), for any robot of the class.

Everything here is computed generically from Pinocchio's M, C and grad V through
:class:`~pidpbc_pin.robot.Robot`; nothing is specialised by hand.

The PID acts on the weighted sum of the two passive outputs of Prop. 1 (eq. (12) [yd], (13) [yd1]),

.. math::

    y_d = k_a y_a + k_u y_u = k_a \\dot q_a + (k_a - k_u)\\, m_{aa}^{-1} m_{au}(q_u) \\dot q_u
        =: \\Gamma(q_u) \\dot q,

    k_e u = -(K_P y_d + K_I z_1 + K_D \\dot y_d), \\qquad \\dot z_1 = y_d,
    \\qquad u = \\tau - \\nabla V_a(q_a)   \\quad\\text{(eq. (11) [pidcon1], (4) [utau])}.

**Exact derivative term.** Along the dynamics :math:`M \\ddot q = G\\tau - C\\dot q - \\nabla V`,
:math:`\\dot y_d = \\Gamma M^{-1} G u + \\Gamma \\ddot q_0 + \\dot\\Gamma \\dot q`, where
:math:`\\ddot q_0` is the acceleration with :math:`u = 0`. Hence the well-posed law (eq. (14)
[bark])

.. math::

    K(q_u)\\, u = -K_P y_d - K_I z_1 - S(q, \\dot q), \\qquad
    K = k_e I_m + K_D \\Gamma M^{-1} G, \\qquad S = K_D (\\Gamma \\ddot q_0 + \\dot\\Gamma \\dot q).

With the block inverse of M one finds
:math:`\\Gamma M^{-1} G = k_a m_{aa}^{-1}
+ k_u m_{aa}^{-1} m_{au} (m^s_{uu})^{-1} m_{au}^\\top m_{aa}^{-1}`,
which is eq. (15) [bark0]; S equals eq. (16) [bfS] (both cross-checked in the tests).
:math:`\\dot\\Gamma` uses
:math:`\\dot M = C + C^\\top` (Pinocchio's Christoffel-based C), so no numerical
differentiation is involved anywhere.

**Without cancellation of V_a** (Prop. 4, needs A8: :math:`V_a = s_a^\\top q_a + c_0`) the PID
acts on :math:`\\tau` itself, :math:`\\ddot q_0` keeps the whole :math:`\\nabla V`, and the
equilibrium :math:`\\tau = s_a` at rest requires the integrator to settle at
:math:`z_1^\\star = -k_e K_I^{-1} s_a` instead of 0; the initial condition of eq. (26) [z10] is
shifted
by that constant so that the closed loop still regulates to exactly :math:`q^\\star`.

**Rooms.** This module holds :class:`Gains` and :class:`PIDPBC`'s parameters, the
equilibrium assignment (eqs. (24)-(26) [z11, nabvu1, z10]), M_d, V_d, H_d, U and the torque,
all through :mod:`pidpbc_pin.law`. The gain conditions A5, A7 and Lemma 1 are
:mod:`pidpbc_pin.gains` (:meth:`PIDPBC.check_gains` calls it); what the simulation engine
calls of a controller (its state, the compiled field and tick, the stop condition, the
recorded signals) is the base :class:`~pidpbc_pin._engine_adapter.EngineAdapter`; the
linearisation, its poles and the stepper are :mod:`pidpbc_pin.linearization` and
:mod:`pidpbc_pin.discrete` behind one-line methods. None of them imports this module.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from . import _equilibrium, law, validation
from . import gains as gain_checks
from ._engine_adapter import EngineAdapter
from ._equilibrium import EQUILIBRIUM_TOLERANCE
from ._pidpbc_like import PidPbcLike
from .assumptions import AssumptionReport, check_assumptions
from .discrete import DiscretePIDPBC
from .errors import ConfigurationError, EquilibriumError, GainError, NotInClassError, full_precision
from .gains import A5_MARGIN, HESSIAN_RTOL, RHP_POLE_RTOL, VD_RTOL, GainReport
from .law import SINGULAR_GAIN_TOLERANCE
from .linearization import Linearization, closed_loop_linearization
from .protocols import ComplexArray, DomainLike, FloatArray, SeedLike, TorqueLimits
from .robot import Robot, require_robot

__all__ = [
    "A5_MARGIN",
    "CLASS_CHECK_SAMPLES",
    "EQUILIBRIUM_TOLERANCE",
    "GAIN_BOUND",
    "GAIN_SYMMETRY_RTOL",
    "GainReport",
    "Gains",
    "HESSIAN_RTOL",
    "PIDPBC",
    "RHP_POLE_RTOL",
    "ROOT_XTOL",
    "SINGULAR_GAIN_TOLERANCE",
    "VD_RTOL",
]


#: Relative tolerance of the symmetry of a gain matrix and of the semi-definiteness of K_D
#: (relative to its largest entry or eigenvalue, at least 1).
GAIN_SYMMETRY_RTOL = 1e-12

#: Largest magnitude of a gain (an entry of K_P, K_I, K_D, or k_e, k_a, k_u), and of the
#: inverse of k_e, k_a, k_u and of the smallest eigenvalue of K_P and K_I. The law and its
#: Lyapunov terms multiply up to three gains (e.g. :math:`(k_a - k_u)^2 K_D` in K(q_u), eq.
#: (15) [bark0]; :math:`y_d^\top K_D y_d` in H_d) with squares of states up to
#: ``max_state_norm`` (1e4), and divide by k_e and K_I: within 1e50 these stay below
#: 1e160, far from float64's 1.8e308 even through a matrix factorisation, while
#: K_P = 1e300 overflows at once (its square is inf) after minutes of a run that cannot
#: progress.
GAIN_BOUND = 1e50

#: Number of seeded samples of the class check run on construction (A1-A4, A6, A8).
CLASS_CHECK_SAMPLES = 64

#: ``xtol`` of the root find of grad V_u(q_u) = 0 (``scipy.optimize.root``, hybr) for
#: ``q_star="nearest"`` and :func:`~pidpbc_pin.equilibria`; the result must still meet
#: :data:`EQUILIBRIUM_TOLERANCE`.
ROOT_XTOL = 1e-15


def _gain_array(name: str, value: object) -> FloatArray:
    """A gain as a float64 array (0-d or 2-d), refusing bools, text and non-numbers."""
    what = f"gain {name} must be a real number or a square matrix of real numbers, got"
    if isinstance(value, (bool, np.bool_, str, bytes)) or value is None:
        raise GainError(f"{what} {type(value).__name__} {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise GainError(f"{what} {value!r}") from exc
    if np.asarray(value).dtype.kind == "b":
        raise GainError(f"gain {name} must hold real numbers, not bools, got {value!r}")
    if arr.ndim not in (0, 2) or (arr.ndim == 2 and arr.shape[0] != arr.shape[1]):
        raise GainError(
            f"gain {name} has shape {arr.shape}; expected a scalar or a square (m, m) matrix"
        )
    if not np.all(np.isfinite(arr)):
        raise GainError(f"gain {name} has non-finite entries: {value!r}")
    big = float(np.abs(arr).max()) if arr.size else 0.0
    if big > GAIN_BOUND:
        raise GainError(
            f"gain {name} has an entry of magnitude {big:.3g}, above the bound "
            f"{GAIN_BOUND:g} (GAIN_BOUND): products of gains in the law would overflow float64"
        )
    return arr


def _as_matrix(name: str, value: object, m: int, definite: bool) -> FloatArray:
    """A gain matrix (m, m) (a scalar: that multiple of I), symmetric and positive definite
    (``definite``: K_P, K_I) or semi-definite (K_D)."""
    arr = _gain_array(name, value)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(m)
    if arr.shape != (m, m):
        raise GainError(f"gain {name} has shape {arr.shape}; expected a scalar or ({m}, {m})")
    atol = GAIN_SYMMETRY_RTOL * max(1.0, float(np.abs(arr).max()))
    if not np.allclose(arr, arr.T, rtol=0, atol=atol):
        raise GainError(f"gain {name} must be symmetric")
    w = np.linalg.eigvalsh(arr)
    if definite and w[0] <= 0.0:
        raise GainError(f"gain {name} must be positive definite (smallest eigenvalue {w[0]:.3g})")
    if definite and w[0] < 1.0 / GAIN_BOUND:
        raise GainError(
            f"gain {name} has smallest eigenvalue {w[0]:.3g}, below "
            f"{1.0 / GAIN_BOUND:g} (1 / GAIN_BOUND): its inverse would overflow float64"
        )
    if not definite and w[0] < -GAIN_SYMMETRY_RTOL * max(1.0, float(np.abs(w).max())):
        raise GainError(
            f"gain {name} must be positive semi-definite (smallest eigenvalue {w[0]:.3g})"
        )
    return arr


def _scalar_gain(name: str, val: object) -> float:
    """ke, ka, ku: a finite nonzero real number (not a bool, not text)."""
    fval = validation.real(f"gain {name}", val, "a real number (int or float)", GainError)
    if not np.isfinite(fval) or fval == 0.0:
        raise GainError(f"gain {name} must be finite and nonzero, got {val!r}")
    if not 1.0 / GAIN_BOUND <= abs(fval) <= GAIN_BOUND:
        raise GainError(
            f"gain {name} = {fval:.3g} is outside {1.0 / GAIN_BOUND:g} <= |{name}| <= "
            f"{GAIN_BOUND:g} (GAIN_BOUND): the law multiplies and divides by it, and would "
            "overflow float64"
        )
    return fval


def _resolve_q_star(
    robot: Robot, q_star: object, guess: object, tol: float
) -> tuple[FloatArray, str]:
    """(q*, note) of :class:`PIDPBC`: the given q* checked by eq. (25) [nabvu1] (relative
    tolerance ``tol``), or the root found for "nearest"."""
    s = robot.s
    if isinstance(q_star, str):
        if q_star != "nearest":
            try:
                validation.state_vector(robot, q_star, "q_star")
            except ConfigurationError as exc:
                raise ConfigurationError(f"{exc}; the only string accepted is 'nearest'") from None
        guess = np.zeros(robot.n) if guess is None else guess
        start = validation.state_vector(robot, guess, "q_star_guess")
        found = _nearest_equilibrium(robot, start, tol)
        if found is None:
            raise EquilibriumError(
                "q_star='nearest': the root find of grad V_u(q_u) = 0 from q_u = "
                f"{full_precision(start[:s])} did not converge to an assignable "
                "equilibrium, nor did it from any start of the multi-start search within "
                "the joint limits (pp.equilibria lists none); give another q_star_guess"
            )
        q = np.concatenate([found.q_u, start[s:]])
        return q, (
            f"q* = nearest assignable equilibrium from the guess {full_precision(start)}: "
            f"q* = {full_precision(q)}, {found.phrase} (|grad V_u(q_u*)| = "
            f"{found.residual:.3g}, tolerance {tol * robot.gradient_scale():.3g})"
        )
    if guess is not None:
        raise ConfigurationError("q_star_guess is only used with q_star='nearest'")
    q = validation.state_vector(robot, q_star, "q_star")
    _check_equilibrium(robot, q, tol)
    return q, "q* given"


def _check_equilibrium(robot: Robot, q_star: FloatArray, tol: float) -> None:
    """Eq. (25) [nabvu1] at q*, or the EquilibriumError naming the nearest assignable q*."""
    s, scale = robot.s, robot.gradient_scale()
    residual = float(np.linalg.norm(robot.potential_gradient(q_star)[:s]))
    if residual <= tol * scale:
        return
    nearest = _nearest_equilibrium(robot, q_star, tol)
    raise EquilibriumError(
        f"q_u* = {full_precision(q_star[:s])} is not an assignable "
        "equilibrium (Prop. 2 needs grad V_u(q_u*) = 0)",
        residual=residual,
        tolerance=tol * scale,
        nearest=None if nearest is None else nearest.q_u,
        q_a=q_star[s:],
    )


def _nearest_equilibrium(
    robot: Robot, q_star: FloatArray, tol: float
) -> _equilibrium.Stationary | None:
    """The assignable q_u* nearest to q_star[:s] at q_a = q_star[s:]
    (:func:`pidpbc_pin._equilibrium.nearest`: the root find from q_u*, ``hybr`` with the
    analytical Hessian, and the seeded multi-start search of the joint limits), with its
    type; ``None`` when no root meets the tolerance."""
    tol_abs = tol * robot.gradient_scale()
    found = _equilibrium.nearest(robot, q_star, tol_abs=tol_abs, xtol=ROOT_XTOL)
    return None if found is None else found[0]


def _filter_constants(derivative_filter: Sequence[float]) -> tuple[float, float]:
    """(a, b) [1/s] of eq. (17) [appdif], each a positive number (GainError otherwise)."""
    if isinstance(derivative_filter, (str, bytes)) or not hasattr(derivative_filter, "__len__"):
        raise GainError(
            "derivative_filter must be a pair (a, b) of positive numbers [1/s], got "
            f"{type(derivative_filter).__name__} {derivative_filter!r}"
        )
    if len(derivative_filter) != 2:
        raise GainError(
            f"derivative_filter must be a pair (a, b) [1/s]; got {len(derivative_filter)} "
            f"values {derivative_filter!r}"
        )
    a, b = (
        validation.positive(f"derivative_filter {k}", x, GainError)
        for k, x in zip("ab", derivative_filter, strict=True)
    )
    return a, b


@dataclass(frozen=True)
class Gains:
    """Gains of the PID-PBC (eq. (11) [pidcon1], (12) [yd]).

    Attributes:
        ke: the (sign-indefinite) gain k_e multiplying u, nonzero.
        ka: weight k_a of the passive output y_a, nonzero.
        ku: weight k_u of the passive output y_u, nonzero, different from ka.
        KP: proportional gain, scalar or (m, m), symmetric positive definite.
        KI: integral gain, scalar or (m, m), symmetric positive definite.
        KD: derivative gain, scalar or (m, m), symmetric positive semi-definite.

    Scalars for KP, KI, KD mean that multiple of the identity. Every gain is bounded by
    :data:`GAIN_BOUND` (1e50) in magnitude, and ke, ka, ku and the smallest eigenvalue of
    KP, KI are at least its inverse: beyond, the law's arithmetic overflows float64
    (GainError naming the gain and the bound).
    """

    ke: float
    ka: float
    ku: float
    KP: ArrayLike = 1.0
    KI: ArrayLike = 1.0
    KD: ArrayLike = 0.0

    def __post_init__(self) -> None:
        for name in ("ke", "ka", "ku"):
            object.__setattr__(self, name, _scalar_gain(name, getattr(self, name)))
        for name in ("KP", "KI", "KD"):
            arr = _gain_array(name, getattr(self, name))
            if arr.ndim == 0:
                object.__setattr__(self, name, float(arr))
        if self.ka == self.ku:
            raise GainError(
                f"gains ka and ku must differ (ka = ku = {self.ka}): then y_d = ka qdot_a and "
                "the unactuated coordinates drop out of the controller"
            )

    def matrices(self, m: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(KP, KI, KD) as (m, m) arrays, validated (KP, KI > 0, KD >= 0)."""
        KP, KI, KD = (_as_matrix(k, getattr(self, k), m, k != "KD") for k in ("KP", "KI", "KD"))
        return KP, KI, KD

    def replace(self, **changes: Any) -> Gains:
        """A copy with some gains changed (for gain sweeps)."""
        return dataclasses.replace(self, **changes)

    def output_matrix(self, X: FloatArray) -> FloatArray:
        """:math:`\\Gamma = [(k_a - k_u) X,\\ k_a I_m]` (m, n), the matrix of
        :math:`y_d = \\Gamma(q_u) \\dot q` (eq. (13) [yd1]) for :math:`X = m_{aa}^{-1} m_{au}(q_u)`
        (m, s); at q* it is also the Jacobian of z1 of eq. (24) [z11] with respect to q."""
        m = X.shape[0]
        return np.hstack([(self.ka - self.ku) * X, self.ka * np.eye(m)])


class PIDPBC(EngineAdapter):
    """The PID-PBC of Romero et al. 2018 for a robot of the class.

    Args:
        robot: a robot passing A1-A4 and A6 (checked on construction unless
            ``check_class=False``).
        gains: the :class:`Gains`.
        q_star: desired equilibrium (n,), paper order (q_u*, q_a*); q_u* must satisfy
            grad V_u(q_u*) = 0 (eq. (25) [nabvu1]), q_a* is arbitrary. ``"nearest"``: the
            assignable equilibrium found by a root find of grad V_u(q_u) = 0 started from
            ``q_star_guess`` (default q = 0), with q_a* taken from the guess: the root the
            root find reaches from the guess or, when nearer, one of those a seeded
            multi-start search within the joint limits lists (the search of
            :func:`~pidpbc_pin.equilibria`; continuous joints modulo 2 pi); the result is
            :attr:`q_star` and :attr:`equilibrium_note` reports it with its type (minimum,
            maximum or saddle of V_u: hanging, upright...). CAD files put q_u = 0 or pi a
            few microradians off the equilibrium.
        cancel_potential: True: the preliminary feedback u = tau - grad V_a (eq. (4) [utau]) of
            Prop. 3; False: no cancellation (Prop. 4), which requires A8.
        derivative: "exact" (eq. (14) [bark], the derivative evaluated exactly) or "filtered"
            (eq. (17) [appdif], an approximate differentiator with constants (a, b)).
        derivative_filter: (a, b) [1/s] of eq. (17) [appdif]: the derivative is a (y_d - z_2) with
            dz_2/dt = b (y_d - z_2), i.e. the transfer a p / (p + b); a = b gives unit gain
            at low frequency.
        check_class: run :func:`~pidpbc_pin.check_assumptions` first and raise
            :class:`~pidpbc_pin.NotInClassError` if the robot is outside the class.
        equilibrium_tol: relative tolerance for eq. (25) [nabvu1]: q* is accepted when
            :math:`|\\nabla V_u(q_u^\\star)| \\le` ``equilibrium_tol`` times the largest
            :math:`|\\nabla V(q)|` over 16 seeded samples of the default domain
            (:meth:`Robot.gradient_scale`, the gravity-torque scale [N m or N]). Default
            :data:`EQUILIBRIUM_TOLERANCE` = 1e-8;
            a centre of mass a distance d off the axis of a pendulum of length l gives a
            residual of about d / l (1.6e-4 for 48 um on 0.3 m). A number in (0, 1).
        assumption_tol: relative tolerance of the class check
            (``check_assumptions(..., tolerance=assumption_tol)``), default ``None``:
            :data:`~pidpbc_pin.assumptions.TOL_EXACT`.
        q_star_guess: where to look when ``q_star="nearest"`` (n,) [rad or m]: the guess of
            q_u* and the q_a* taken; ``[3.14, 0]`` picks the upright state of a pendulum
            that hangs at 0.

    Attributes:
        q_star: the equilibrium q* (n,), read-only.
        coupling_potential_star: :math:`V_N(q_u^\\star)` (m,), read-only: the constant of
            eq. (24) [z11] at the set point.
        potential_slope: :math:`s_a = \\nabla V_a(q_a^\\star)` (m,) [N] or [N m], read-only
            (the slope of the affine V_a of A8, which the integrator balances without
            cancellation).
        z1_equilibrium: integrator value at the equilibrium (m,), read-only: 0, or
            :math:`-k_e K_I^{-1} s_a` without cancellation.
        law_parameters: the parameter array of :mod:`pidpbc_pin.law`'s entry points
            (:func:`law.pack <pidpbc_pin.law.pack>`).

    Raises:
        NotInClassError: robot outside the class, or A8 fails when cancel_potential=False.
        EquilibriumError: q_u* is not assignable; the message gives the residual and the
            nearest assignable q_u* (and q*) found, printed with full precision so that
            passing it back is accepted; or ``"nearest"`` found no root.
        GainError: invalid gains, or K(q_u*) singular (A5 fails at the equilibrium).

    Warns:
        GainWarning: the gains fail A5 or A7 at q*, or leave a pole of the linearised
            closed loop (:meth:`poles`) in the right half plane; the warning names the
            condition and the pole (e.g. "+22.8 1/s"). Checked at q* only (about 0.4 ms);
            :meth:`check_gains` checks a domain.
    """

    gains: Gains

    def __init__(
        self,
        robot: Robot,
        gains: Gains,
        q_star: ArrayLike | Literal["nearest"],
        cancel_potential: bool = True,
        derivative: str = "exact",
        *,
        derivative_filter: tuple[float, float] = (100.0, 100.0),
        check_class: bool = True,
        equilibrium_tol: float = EQUILIBRIUM_TOLERANCE,
        assumption_tol: float | None = None,
        q_star_guess: ArrayLike | None = None,
        _report: AssumptionReport | None = None,
    ) -> None:
        self._set_arguments(robot, gains, cancel_potential, derivative, derivative_filter)
        self.equilibrium_tol = validation.tolerance(
            equilibrium_tol, "equilibrium_tol", EQUILIBRIUM_TOLERANCE
        )
        self.assumption_tol = validation.tolerance(assumption_tol, "assumption_tol", None)
        # the construction's named steps, in order
        self.report = _report
        if validation.flag("check_class", check_class):
            self.report = self.check_class()
        self._assign_equilibrium(q_star, q_star_guess)
        if _report is None:
            gain_checks.warn_if_not_stabilising(self)

    def _set_arguments(
        self,
        robot: object,
        gains: object,
        cancel_potential: object,
        derivative: object,
        derivative_filter: Sequence[float],
    ) -> None:
        """Step 1 of the construction: the arguments checked and stored; no Pinocchio call."""
        robot = require_robot(robot)
        if not isinstance(gains, Gains):
            raise GainError(
                f"gains must be a pidpbc_pin.Gains, got {type(gains).__name__} {gains!r:.60}"
            )
        if not isinstance(derivative, str) or derivative not in ("exact", "filtered"):
            raise ConfigurationError(
                f"derivative must be 'exact' or 'filtered', got {derivative!r}"
            )
        self.cancel_potential = validation.flag("cancel_potential", cancel_potential)
        self.filter_a, self.filter_b = _filter_constants(derivative_filter)
        self.robot = robot
        self.gains = gains
        self.derivative = derivative
        self._n, self._s, self._m = n, s, m = robot.n, robot.s, robot.m
        self.KP, self.KI, self.KD = gains.matrices(m)
        for mat in (self.KP, self.KI, self.KD):
            mat.setflags(write=False)
        self._zero_n = np.zeros(n)
        self._det_floor = gain_checks.det_floor(gains.ke, m)
        self.law_parameters = law.pack(
            s,
            self.cancel_potential,
            gains.ke,
            gains.ka,
            gains.ku,
            self._det_floor,
            self.filter_a,
            self.KP,
            self.KI,
            self.KD,
            robot.velocity_index,
        )

    def _assign_equilibrium(self, q_star: object, guess: object) -> None:
        """Steps 3 and 4 (and a set-point change): q* resolved (:func:`_resolve_q_star`, the
        given q* checked by eq. (25) [nabvu1] or the root found for ``"nearest"``) and stored,
        with what eq. (24) [z11] needs there: V_N(q_u*) (one quadrature), s_a = grad V_a(q_a*)
        and the integrator's equilibrium z1*; then K(q_u*) checked non-singular
        (:func:`pidpbc_pin.gains.require_well_posed`)."""
        s, robot = self._s, self.robot
        q, self.equilibrium_note = _resolve_q_star(robot, q_star, guess, self.equilibrium_tol)
        self.q_star = q.copy()
        self.coupling_potential_star = robot.coupling_potential(q[:s])  # s >= 1
        # grad V_a at the equilibrium: s_a under A8 (constant).
        self.potential_slope = robot.potential_gradient(q)[s:].copy()
        if self.cancel_potential:
            self.z1_equilibrium = np.zeros(self._m)
        else:
            self.z1_equilibrium = -self.gains.ke * np.linalg.solve(self.KI, self.potential_slope)
        for name in ("q_star", "coupling_potential_star", "potential_slope", "z1_equilibrium"):
            getattr(self, name).setflags(write=False)
        gain_checks.require_well_posed(self)

    # ------------------------------------------------------------------ basics
    def __repr__(self) -> str:
        g = self.gains
        return (
            f"PIDPBC({self.robot.name!r}, ke={g.ke:g}, ka={g.ka:g}, ku={g.ku:g}, "
            f"q_star={np.array2string(self.q_star, precision=4)}, "
            f"cancel_potential={self.cancel_potential}, derivative={self.derivative!r})"
        )

    def check_class(self) -> AssumptionReport:
        """Step 2 of the construction (unless ``check_class=False``): the robot's class.

        :func:`~pidpbc_pin.check_assumptions` on :data:`CLASS_CHECK_SAMPLES` seeded samples
        of the default domain (seed 0, tolerance ``assumption_tol``), or the report the
        controller already holds (a set-point change reuses it). Returns the
        :class:`~pidpbc_pin.AssumptionReport`.

        Raises:
            NotInClassError: one of A1-A4, A6 fails, or A8 without cancellation of V_a.
        """
        report = self.report
        if report is None:
            report = check_assumptions(
                self.robot, samples=CLASS_CHECK_SAMPLES, seed=0, tolerance=self.assumption_tol
            )
        report.raise_if_not_in_class()
        a8 = report["A8"]
        if not self.cancel_potential and not a8.holds:
            raise NotInClassError(
                "A8",
                a8.residual,
                a8.tolerance,
                a8.worst_q,
                "the variant without cancellation of V_a (Prop. 4) needs an affine "
                "V_a(q_a); use cancel_potential=True",
            )
        return report

    # ------------------------------------------------------------------ dynamic terms
    def y_d(self, q: ArrayLike, v: ArrayLike) -> FloatArray:
        """y_d = k_a qdot_a + (k_a - k_u) m_aa^-1 m_au(q_u) qdot_u (eq. (13) [yd1]), (m,):
        :func:`pidpbc_pin.law.output`."""
        return self._law_terms(q, v, with_c=False)[2][0]

    def nonlinear_gain(self, q: ArrayLike) -> FloatArray:
        """K(q_u) of eq. (15) [bark0], (m, m): :func:`pidpbc_pin.law.drift_and_gain`.

        .. math::

            K = k_e I_m + k_a K_D m_{aa}^{-1}
                + k_u K_D m_{aa}^{-1} m_{au} (m^s_{uu})^{-1} m_{au}^\\top m_{aa}^{-1},

        computed as :math:`k_e I + K_D \\Gamma M^{-1} G` (the same matrix; both are tested).
        """
        return self._law_terms(q, self._zero_n, with_c=False)[3][0]

    def det_gain(self, q: ArrayLike) -> float:
        """det K(q_u): A5 asks it to stay away from 0."""
        return float(np.linalg.det(self.nonlinear_gain(q)))

    def derivative_drift(self, q: ArrayLike, v: ArrayLike) -> FloatArray:
        """S(q, qdot) of eq. (16) [bfS]: the part of K_D dy_d/dt that does not depend on u, (m,)
        (:func:`pidpbc_pin.law.drift_and_gain`)."""
        return self._law_terms(q, v)[8][0]

    def _law_terms(self, q: ArrayLike, v: ArrayLike, with_c: bool = True) -> tuple[FloatArray, ...]:
        """Every term of the law at one state and z1 = 0, as stacks of one row:
        :func:`pidpbc_pin.law.evaluate_many`'s (tau, det K, y_d, K, M^-1 G, a, grad V, quad,
        S); without C (``with_c`` false) tau, a and S are NaN."""
        robot = self.robot
        q = robot.check_vector(q)
        v = robot.check_vector(v, "v")
        Mu, C, gp, spring = robot.pinocchio_terms(q, v)
        out = law.evaluate_outputs(1, self._n, self._m)
        z1 = np.zeros((1, self._m))
        law.load()
        law.evaluate_many(
            Mu[None], C[None], gp[None], spring[None], v[None], z1, self.law_parameters, with_c, out
        )
        return out

    def input_u(self, q: ArrayLike, tau: ArrayLike) -> FloatArray:
        """The PID's input signal: u = tau - grad V_a(q_a) (eq. (4) [utau]), or tau (Prop. 4)."""
        tau = np.array(tau, dtype=float)
        return tau - self.robot.potential_gradient(q)[self._s :] if self.cancel_potential else tau

    # ------------------------------------------------------------------ the control law
    def torque(
        self, q: ArrayLike, v: ArrayLike, z1: ArrayLike, z2: ArrayLike | None = None
    ) -> np.ndarray:
        """Actuated forces tau (m,) [N] or [N m] of the PID-PBC.

        ``derivative="exact"``: solves :math:`K(q_u) u = -K_P y_d - K_I z_1 - S` (eq. (14) [bark]),
        then :math:`\\tau = u + \\nabla V_a` (or :math:`\\tau = u` without cancellation).
        ``derivative="filtered"``: :math:`k_e u = -K_P y_d - K_I z_1 - K_D a (y_d - z_2)`
        (eq. (17) [appdif]), z2 required.

        Raises:
            GainError: K(q_u) singular at this state (A5 violated), naming q and det K.
        """
        return EngineAdapter.evaluate(self, q, v, z1, z2)[0]  # PIDPBC's own law

    def check_det(self, q: np.ndarray, detK: float) -> None:
        """Raise :class:`~pidpbc_pin.GainError` naming q when det K(q_u) = ``detK`` is below
        :data:`SINGULAR_GAIN_TOLERANCE` |k_e|^m (or NaN): A5 fails at this state."""
        if not (abs(detK) > self._det_floor):  # also catches NaN
            self._raise_singular(q, detK)

    def _raise_singular(self, q: np.ndarray, detK: float) -> None:
        raise GainError(
            f"K(q_u) is singular at q = {np.array2string(q, precision=4)} "
            f"(det K = {detK:.3g}): A5 fails there"
        )

    def _torque_exact(
        self, q: np.ndarray, v: np.ndarray, z1: np.ndarray
    ) -> tuple[np.ndarray, float, np.ndarray]:
        """(tau, det K, y_d) of eq. (14) [bark] from one call each of crba, Coriolis and
        gravity (:func:`pidpbc_pin.law.torque`)."""
        Mu, C, gp, spring = self.robot.pinocchio_terms(q, v)
        law.load()
        return law.torque(Mu, C, gp, spring, v, z1, self.law_parameters)

    # ------------------------------------------------------------------ equilibrium assignment
    def initial_integrator(self, q: ArrayLike) -> FloatArray:
        """z1(0) of eq. (26) [z10] that assigns the equilibrium q* (Prop. 2), (m,); at any q, the
        static form of the integrator (eq. (24) [z11]), which the integrator keeps along the
        closed loop.

        .. math::

            z_1(q) = k_a (q_a - q_a^\\star) + (k_a - k_u) [V_N(q_u) - V_N(q_u^\\star)] + z_1^\\star,

        with :math:`z_1^\\star = 0` with cancellation and :math:`-k_e K_I^{-1} s_a` without
        (see :attr:`z1_equilibrium`).
        """
        q = self.robot.check_vector(q)
        s, g = self._s, self.gains
        VN = self.robot.coupling_potential(q[:s])
        return (
            g.ka * (q[s:] - self.q_star[s:])
            + (g.ka - g.ku) * (VN - self.coupling_potential_star)
            + self.z1_equilibrium
        )

    def static_torque(self, q: ArrayLike, v: ArrayLike, z2: ArrayLike | None = None) -> FloatArray:
        """Torque of the static state feedback where z1 = :meth:`initial_integrator` (q)."""
        return self.torque(q, v, self.initial_integrator(q), z2)

    def with_setpoint(
        self, q_star: ArrayLike | Literal["nearest"], *, q_star_guess: ArrayLike | None = None
    ) -> PIDPBC:
        """The same controller for another equilibrium (validated; gains unchanged);
        ``"nearest"`` with ``q_star_guess`` as in :class:`PIDPBC`."""
        new: PIDPBC = self.with_form(self.form)  # a copy without the caches bound to q*
        new._assign_equilibrium(q_star, q_star_guess)
        return new

    def integrator_jump(self, q_star_new: ArrayLike) -> FloatArray:
        """Change of z1 at a set-point change q* -> q*' (m,).

        The PID's equilibrium is fixed by the constant kappa of eq. (24) [z11], set once through
        z1(0). A new set point therefore needs z1 to jump by

        .. math::

            \\Delta z_1 = -k_a (q_a^{\\star\\prime} - q_a^\\star)
                - (k_a - k_u)[V_N(q_u^{\\star\\prime}) - V_N(q_u^\\star)]
                + (z_1^{\\star\\prime} - z_1^\\star),

        so that the integrator form keeps z1 = :meth:`initial_integrator` of the new
        controller (the static form needs no jump).
        """
        return self._z1_shift(self.with_setpoint(q_star_new))

    def _z1_shift(self, new: PidPbcLike) -> FloatArray:
        """:meth:`integrator_jump` to the controller ``new`` (also the engine's state_jump)."""
        s, g = self._s, self.gains
        return (
            -g.ka * (new.q_star[s:] - self.q_star[s:])
            - (g.ka - g.ku) * (new.coupling_potential_star - self.coupling_potential_star)
            + (new.z1_equilibrium - self.z1_equilibrium)
        )

    # ------------------------------------------------------------------ Lyapunov terms
    def desired_inertia(self, q: ArrayLike) -> FloatArray:
        """M_d(q_u) of eq. (32) [mdph], (n, n).

        .. math::

            M_d = \\begin{bmatrix} A &
            k_e k_a m_{au}^\\top + k_a(k_a-k_u) m_{au}^\\top m_{aa}^{-1} K_D
            \\\\ k_e k_a m_{au} + k_a(k_a-k_u) K_D m_{aa}^{-1} m_{au} & k_e k_a m_{aa} + k_a^2 K_D
            \\end{bmatrix},

            A = k_e k_u m^s_{uu} + k_e k_a m_{au}^\\top m_{aa}^{-1} m_{au}
                + (k_a-k_u)^2 m_{au}^\\top m_{aa}^{-1} K_D m_{aa}^{-1} m_{au}.
        """
        g = self.gains
        m_uu, m_au, m_aa = self.robot.mass_blocks(q)
        X = np.linalg.solve(m_aa, m_au)
        mus = m_uu - m_au.T @ X
        KD = self.KD
        A = g.ke * g.ku * mus + g.ke * g.ka * (m_au.T @ X) + (g.ka - g.ku) ** 2 * (X.T @ KD @ X)
        B = g.ke * g.ka * m_au + g.ka * (g.ka - g.ku) * (KD @ X)
        D = g.ke * g.ka * m_aa + g.ka**2 * KD
        return np.block([[A, B.T], [B, D]])

    def desired_potential(self, q: ArrayLike) -> float:
        """V_d(q) of eq. (34) [vdph] [J-like units of k_e k_u V]:

        .. math::

            V_d = k_e k_u V_u(q_u) + \\tfrac12 \\| k_a (q_a - q_a^\\star)
                  + (k_a - k_u)[V_N(q_u) - V_N(q_u^\\star)] \\|^2_{K_I}.
        """
        q = self.robot.check_vector(q)
        s, g = self._s, self.gains
        w = self.initial_integrator(q) - self.z1_equilibrium
        return g.ke * g.ku * self.robot.unactuated_potential(q[:s]) + 0.5 * float(w @ self.KI @ w)

    def lyapunov(self, q: ArrayLike, v: ArrayLike) -> float:
        """H_d(q, qdot) = 1/2 qdot^T M_d qdot + V_d(q) (eq. (33) [tilhd] with eq. (34) [vdph])."""
        v = self.robot.check_vector(v, "v")
        return 0.5 * float(v @ self.desired_inertia(q) @ v) + self.desired_potential(q)

    def storage(self, q: ArrayLike, v: ArrayLike, z1: ArrayLike) -> float:
        """U(q, qdot, z1) of eq. (28) [u]; along the closed loop dU/dt = -|y_d|^2_{K_P} (eq. (29)
        [dotu]).

        .. math::

            U = k_e [k_a H_a + k_u H_u] + \\tfrac12 \\|y_d\\|^2_{K_D} + \\tfrac12 \\|z_1\\|^2_{K_I}.

        Without cancellation the storage functions of Prop. 4 (eq. (36) [newstofun1a]/2a) are used,
        with :math:`V_a(q_a) = V(0, q_a) - V(0, 0)` and :math:`V_0 = s_a^\\top V_N(q_u)` (see
        docs/paper-notes.md on the sign of eq. (38) [V0]); then U - H_d is a constant.
        """
        robot = self.robot
        q = robot.check_vector(q)
        v = robot.check_vector(v, "v")
        z1 = robot.check_vector(np.atleast_1d(z1), "z1", self._m)
        g = self.gains
        H_u, H_a = robot.storage_functions(q, v)
        if not self.cancel_potential:
            V0 = float(self.potential_slope @ robot.coupling_potential(q[: self._s]))
            H_u = H_u - V0
            H_a = H_a + robot.actuated_potential(q[self._s :]) + V0
        yd = self.y_d(q, v)
        return (
            g.ke * (g.ka * H_a + g.ku * H_u)
            + 0.5 * float(yd @ self.KD @ yd)
            + 0.5 * float(z1 @ self.KI @ z1)
        )

    # ------------------------------------------------------------------ gain conditions
    def check_gains(
        self, samples: int = 256, domain: DomainLike = None, seed: SeedLike = 0
    ) -> GainReport:
        """A5, A7 and the sign condition of Lemma 1 on ``samples`` seeded samples of a domain
        (default: the box centred on q*): :func:`pidpbc_pin.gains.check_gains`."""
        return gain_checks.check_gains(self, samples, domain, seed)

    # ------------------------------------------------------------------ linearisation
    def linearize(self) -> Linearization:
        """Tangent linearisation of the closed loop at (q*, 0, z1*[, 0]), state (q, qdot, z1
        [, z2]) whatever the :attr:`form` (``.reduced()`` is the static form):
        :func:`pidpbc_pin.linearization.closed_loop_linearization`."""
        return closed_loop_linearization(self)

    def poles(self) -> ComplexArray:
        """Closed-loop poles [1/s], by decreasing real part: :meth:`Linearization.poles
        <pidpbc_pin.linearization.Linearization.poles>` of :meth:`linearize` (the level set of
        eq. (24) [z11] that z1(0) selects: 2n poles, 2n + m filtered). The decay rate is
        ``-poles().real.max()``."""
        return self.linearize().poles()

    # ------------------------------------------------------------------ control loop
    def discrete(
        self,
        dt: float,
        *,
        torque_limits: TorqueLimits = None,
        anti_windup: str | None = "conditional",
    ) -> DiscretePIDPBC:
        """A stepper for a control loop of period dt [s], ``tau = stepper.step(q, v)``, with
        optional saturation and anti-windup: :class:`~pidpbc_pin.discrete.DiscretePIDPBC`."""
        return DiscretePIDPBC(self, dt, torque_limits=torque_limits, anti_windup=anti_windup)
