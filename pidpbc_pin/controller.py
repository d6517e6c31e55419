"""The PID passivity-based controller of Romero, Donaire, Ortega (2018), for any robot of the class.

Everything here is computed generically from Pinocchio's M, C and grad V through
:class:`~pidpbc_pin.robot.Robot`; nothing is specialised by hand.

The PID acts on the weighted sum of the two passive outputs of Prop. 1 (eq. yd, yd1),

.. math::

    y_d = k_a y_a + k_u y_u = k_a \\dot q_a + (k_a - k_u)\\, m_{aa}^{-1} m_{au}(q_u) \\dot q_u
        =: \\Gamma(q_u) \\dot q,

    k_e u = -(K_P y_d + K_I z_1 + K_D \\dot y_d), \\qquad \\dot z_1 = y_d,
    \\qquad u = \\tau - \\nabla V_a(q_a)   \\quad\\text{(eq. pidcon1, utau)}.

**Exact derivative term.** Along the dynamics :math:`M \\ddot q = G\\tau - C\\dot q - \\nabla V`,
:math:`\\dot y_d = \\Gamma M^{-1} G u + \\Gamma \\ddot q_0 + \\dot\\Gamma \\dot q`, where
:math:`\\ddot q_0` is the acceleration with :math:`u = 0`. Hence the well-posed law (eq. bark)

.. math::

    K(q_u)\\, u = -K_P y_d - K_I z_1 - S(q, \\dot q), \\qquad
    K = k_e I_m + K_D \\Gamma M^{-1} G, \\qquad S = K_D (\\Gamma \\ddot q_0 + \\dot\\Gamma \\dot q).

With the block inverse of M one finds
:math:`\\Gamma M^{-1} G = k_a m_{aa}^{-1}
+ k_u m_{aa}^{-1} m_{au} (m^s_{uu})^{-1} m_{au}^\\top m_{aa}^{-1}`,
which is eq. bark0; S equals eq. bfS (both cross-checked in the tests). :math:`\\dot\\Gamma` uses
:math:`\\dot M = C + C^\\top` (Pinocchio's Christoffel-based C), so no numerical
differentiation is involved anywhere.

**Without cancellation of V_a** (Prop. 4, needs A8: :math:`V_a = s_a^\\top q_a + c_0`) the PID
acts on :math:`\\tau` itself, :math:`\\ddot q_0` keeps the whole :math:`\\nabla V`, and the
equilibrium :math:`\\tau = s_a` at rest requires the integrator to settle at
:math:`z_1^\\star = -k_e K_I^{-1} s_a` instead of 0; the initial condition of eq. z10 is shifted
by that constant so that the closed loop still regulates to exactly :math:`q^\\star`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from . import _kernels
from .errors import (
    ConfigurationError,
    EquilibriumError,
    GainError,
    NotInClassError,
    full_precision,
)
from .robot import Robot

__all__ = [
    "EQUILIBRIUM_TOLERANCE",
    "GainReport",
    "Gains",
    "MAX_GAIN_SAMPLES",
    "PIDPBC",
    "SINGULAR_GAIN_TOLERANCE",
]

#: Relative tolerance on |grad V_u(q_u*)| for an assignable equilibrium (Prop. 2, eq. nabvu1).
EQUILIBRIUM_TOLERANCE = 1e-8

#: Relative threshold under which |det K(q_u)| counts as singular in :meth:`PIDPBC.torque`.
SINGULAR_GAIN_TOLERANCE = 1e-12

#: Largest ``samples`` that :meth:`PIDPBC.check_gains` accepts (checked before allocating).
MAX_GAIN_SAMPLES = 100_000


def _gain_array(name: str, value: Any) -> np.ndarray:
    """A gain as a float64 array (0-d or 2-d), refusing bools, text and non-numbers."""
    if isinstance(value, (bool, np.bool_, str, bytes)) or value is None:
        raise GainError(
            f"gain {name} must be a real number or a square matrix of real numbers, got "
            f"{type(value).__name__} {value!r}"
        )
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise GainError(
            f"gain {name} must be a real number or a square matrix of real numbers, got "
            f"{value!r}"
        ) from exc
    if np.asarray(value).dtype.kind == "b":
        raise GainError(f"gain {name} must hold real numbers, not bools, got {value!r}")
    if arr.ndim not in (0, 2) or (arr.ndim == 2 and arr.shape[0] != arr.shape[1]):
        raise GainError(
            f"gain {name} has shape {arr.shape}; expected a scalar or a square (m, m) matrix"
        )
    if not np.all(np.isfinite(arr)):
        raise GainError(f"gain {name} has non-finite entries: {value!r}")
    return arr


def _as_matrix(name: str, value: Any, m: int) -> np.ndarray:
    arr = _gain_array(name, value)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(m)
    if arr.shape != (m, m):
        raise GainError(f"gain {name} has shape {arr.shape}; expected a scalar or ({m}, {m})")
    if not np.allclose(arr, arr.T, rtol=0, atol=1e-12 * max(1.0, float(np.abs(arr).max()))):
        raise GainError(f"gain {name} must be symmetric")
    return arr


def _scalar_gain(name: str, val: Any) -> float:
    """ke, ka, ku: a finite nonzero real number (not a bool, not text)."""
    if isinstance(val, (bool, np.bool_, str, bytes)) or not isinstance(
        val, (int, float, np.integer, np.floating)
    ):
        raise GainError(
            f"gain {name} must be a real number (int or float), got {type(val).__name__} {val!r}"
        )
    try:
        fval = float(val)
    except OverflowError as exc:
        raise GainError(f"gain {name} = {val!r} overflows a float64") from exc
    if not np.isfinite(fval) or fval == 0.0:
        raise GainError(f"gain {name} must be finite and nonzero, got {val!r}")
    return fval


def _flag(name: str, value: Any) -> bool:
    """A True/False option; refuses the strings and numbers that bool() would accept."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ConfigurationError(f"{name} must be True or False, got {type(value).__name__} {value!r}")


def _positive(name: str, value: Any, error: type[Exception] = ConfigurationError) -> float:
    """A finite, strictly positive real number."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise error(
            f"{name} must be a positive real number, got {type(value).__name__} {value!r}"
        )
    try:
        x = float(value)
    except OverflowError as exc:
        raise error(f"{name} = {value!r} overflows a float64") from exc
    if not (np.isfinite(x) and x > 0):
        raise error(f"{name} must be a finite positive number, got {value!r}")
    return x


def _state_vector(robot: Robot, value: Any, name: str, size: int | None = None) -> np.ndarray:
    """A finite float64 vector of ``size`` (default n) entries, refusing text and bools."""
    size = robot.n if size is None else size
    names = robot.coordinate_names if size == robot.n else None
    expected = f"{size} finite numbers" + (f" in the order {names}" if names else "")
    if isinstance(value, (str, bytes, bool, np.bool_)) or value is None:
        raise ConfigurationError(f"{name} must be {expected}, got {type(value).__name__} {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ConfigurationError(f"{name} must be {expected}, got {value!r}") from exc
    if np.asarray(value).dtype.kind == "b" or (
        isinstance(value, (list, tuple)) and any(isinstance(x, (bool, np.bool_)) for x in value)
    ):
        raise ConfigurationError(f"{name} must be {expected}, not bools, got {value!r}")
    return robot._check_vector(arr, name, size)


@dataclass(frozen=True)
class Gains:
    """Gains of the PID-PBC (eq. pidcon1, yd).

    Attributes:
        ke: the (sign-indefinite) gain k_e multiplying u, nonzero.
        ka: weight k_a of the passive output y_a, nonzero.
        ku: weight k_u of the passive output y_u, nonzero, different from ka.
        KP: proportional gain, scalar or (m, m), symmetric positive definite.
        KI: integral gain, scalar or (m, m), symmetric positive definite.
        KD: derivative gain, scalar or (m, m), symmetric positive semi-definite.

    Scalars for KP, KI, KD mean that multiple of the identity.
    """

    ke: float
    ka: float
    ku: float
    KP: Any = 1.0
    KI: Any = 1.0
    KD: Any = 0.0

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

    def matrices(self, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(KP, KI, KD) as (m, m) arrays, validated (KP, KI > 0, KD >= 0)."""
        KP = _as_matrix("KP", self.KP, m)
        KI = _as_matrix("KI", self.KI, m)
        KD = _as_matrix("KD", self.KD, m)
        for name, mat, strict in (("KP", KP, True), ("KI", KI, True), ("KD", KD, False)):
            w = np.linalg.eigvalsh(mat)
            scale = max(1.0, float(np.abs(w).max()))
            if strict and w[0] <= 0.0:
                raise GainError(
                    f"gain {name} must be positive definite (smallest eigenvalue {w[0]:.3g})"
                )
            if not strict and w[0] < -1e-12 * scale:
                raise GainError(
                    f"gain {name} must be positive semi-definite (smallest eigenvalue {w[0]:.3g})"
                )
        return KP, KI, KD

    def replace(self, **changes: Any) -> Gains:
        """A copy with some gains changed (for gain sweeps)."""
        values = {k: getattr(self, k) for k in ("ke", "ka", "ku", "KP", "KI", "KD")}
        values.update(changes)
        return Gains(**values)


@dataclass(frozen=True)
class _Terms:
    """Dynamic terms at one state, in the paper's order."""

    M: np.ndarray
    C: np.ndarray
    grad_V: np.ndarray
    X: np.ndarray  # m_aa^-1 m_au, (m, s)


class PIDPBC:
    """The PID-PBC of Romero et al. 2018 for a robot of the class.

    Args:
        robot: a robot passing A1-A4 and A6 (checked on construction unless
            ``check_class=False``).
        gains: the :class:`Gains`.
        q_star: desired equilibrium (n,), paper order (q_u*, q_a*); q_u* must satisfy
            grad V_u(q_u*) = 0 (eq. nabvu1), q_a* is arbitrary. ``"nearest"``: the
            assignable equilibrium found by a root find of grad V_u(q_u) = 0 started from
            ``q_star_guess`` (default q = 0), with q_a* taken from the guess; the result is
            :attr:`q_star` and :attr:`equilibrium_note` reports it (CAD files put q_u = 0 a
            few microradians off the equilibrium).
        cancel_potential: True: the preliminary feedback u = tau - grad V_a (eq. utau) of
            Prop. 3; False: no cancellation (Prop. 4), which requires A8.
        derivative: "exact" (eq. bark, the derivative evaluated exactly) or "filtered"
            (eq. appdif, an approximate differentiator with constants (a, b)).
        derivative_filter: (a, b) [1/s] of eq. appdif: the derivative is a (y_d - z_2) with
            dz_2/dt = b (y_d - z_2), i.e. the transfer a p / (p + b); a = b gives unit gain
            at low frequency.
        check_class: run :func:`~pidpbc_pin.check_assumptions` first and raise
            :class:`~pidpbc_pin.NotInClassError` if the robot is outside the class.
        equilibrium_tol: relative tolerance for eq. nabvu1: q* is accepted when
            :math:`|\\nabla V_u(q_u^\\star)| \\le` ``equilibrium_tol`` times the largest
            :math:`|\\nabla V(q)|` over 16 seeded samples of the default domain (the
            gravity-torque scale [N m or N]). Default :data:`EQUILIBRIUM_TOLERANCE` = 1e-8;
            a centre of mass a distance d off the axis of a pendulum of length l gives a
            residual of about d / l (1.6e-4 for 48 um on 0.3 m). A number in (0, 1).
        assumption_tol: relative tolerance of the class check
            (``check_assumptions(..., tolerance=assumption_tol)``), default ``None``:
            :data:`~pidpbc_pin.assumptions.TOL_EXACT`.
        q_star_guess: start of the root find when ``q_star="nearest"`` (n,).

    Raises:
        NotInClassError: robot outside the class, or A8 fails when cancel_potential=False.
        EquilibriumError: q_u* is not assignable; the message gives the residual and the
            nearest assignable q_u* (and q*) found, printed with full precision so that
            passing it back is accepted; or ``"nearest"`` found no root.
        GainError: invalid gains, or K(q_u*) singular (A5 fails at the equilibrium).
    """

    def __init__(
        self,
        robot: Robot,
        gains: Gains,
        q_star: Any,
        cancel_potential: bool = True,
        derivative: str = "exact",
        *,
        derivative_filter: tuple[float, float] = (100.0, 100.0),
        check_class: bool = True,
        equilibrium_tol: float = EQUILIBRIUM_TOLERANCE,
        assumption_tol: float | None = None,
        q_star_guess: Any = None,
        _report: Any = None,
    ) -> None:
        if not isinstance(robot, Robot):
            raise ConfigurationError(
                f"robot must be a pidpbc_pin.Robot (from Robot.from_urdf or load_model), got "
                f"{type(robot).__name__} {robot!r:.60}"
            )
        if not isinstance(gains, Gains):
            raise GainError(
                f"gains must be a pidpbc_pin.Gains, got {type(gains).__name__} {gains!r:.60}"
            )
        if not isinstance(derivative, str) or derivative not in ("exact", "filtered"):
            raise ConfigurationError(
                f"derivative must be 'exact' or 'filtered', got {derivative!r}"
            )
        cancel_potential = _flag("cancel_potential", cancel_potential)
        check_class = _flag("check_class", check_class)
        equilibrium_tol = _positive("equilibrium_tol", equilibrium_tol)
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
        a, b = (_positive(f"derivative_filter {k}", x, GainError)
                for k, x in zip("ab", derivative_filter, strict=True))
        self.robot = robot
        self.gains = gains
        self.cancel_potential = bool(cancel_potential)
        self.derivative = derivative
        n, s, m = robot.n, robot.s, robot.m
        self._n, self._s, self._m = n, s, m
        self.KP, self.KI, self.KD = gains.matrices(m)
        for mat in (self.KP, self.KI, self.KD):
            mat.setflags(write=False)
        self.filter_a, self.filter_b = a, b
        from .assumptions import check_tolerance

        self.equilibrium_tol = check_tolerance(
            equilibrium_tol, "equilibrium_tol", EQUILIBRIUM_TOLERANCE
        )
        self.assumption_tol = (
            None
            if assumption_tol is None
            else check_tolerance(assumption_tol, "assumption_tol", EQUILIBRIUM_TOLERANCE)
        )
        self._grad_scale: float | None = None

        self.report = _report
        if check_class:
            self._check_class()

        q_star, self.equilibrium_note = self._resolve_q_star(q_star, q_star_guess)
        self.q_star = q_star.copy()
        self.q_star.setflags(write=False)
        self._VN_star = robot.coupling_potential(q_star[:s]) if s else np.zeros(m)
        # grad V_a at the equilibrium: s_a under A8 (constant).
        self._s_a = robot.potential_gradient(q_star)[s:].copy()
        if self.cancel_potential:
            self._z1_eq = np.zeros(m)
        else:
            self._z1_eq = -gains.ke * np.linalg.solve(self.KI, self._s_a)
        self._z1_eq.setflags(write=False)
        self._zero_n = np.zeros(n)
        self._det_floor = SINGULAR_GAIN_TOLERANCE * abs(gains.ke) ** m
        self._kparams, self._kgains = _kernels.pack(
            s, self.cancel_potential, gains.ke, gains.ka, gains.ku, self.KP, self.KI, self.KD
        )
        if self.derivative == "exact":
            detK = self.det_gain(q_star)
            if abs(detK) <= SINGULAR_GAIN_TOLERANCE * abs(gains.ke) ** m:
                raise GainError(
                    f"det K(q_u*) = {detK:.3g}: the gains make the control law singular at the "
                    "equilibrium (A5 fails); change ke, ka, ku or KD"
                )

    # ------------------------------------------------------------------ basics
    def __repr__(self) -> str:
        g = self.gains
        return (
            f"PIDPBC({self.robot.name!r}, ke={g.ke:g}, ka={g.ka:g}, ku={g.ku:g}, "
            f"q_star={np.array2string(self.q_star, precision=4)}, "
            f"cancel_potential={self.cancel_potential}, derivative={self.derivative!r})"
        )

    @property
    def z1_equilibrium(self) -> np.ndarray:
        """Integrator value at the equilibrium: 0, or -k_e K_I^-1 s_a without cancellation."""
        return self._z1_eq

    def _check_class(self) -> None:
        """A1-A4 and A6 (and A8 without cancellation) on 64 seeded samples, or raise."""
        if self.report is None:
            from .assumptions import check_assumptions

            self.report = check_assumptions(
                self.robot, samples=64, seed=0, tolerance=self.assumption_tol
            )
        self.report.raise_if_not_in_class()
        a8 = self.report["A8"]
        if not self.cancel_potential and not a8.holds:
            raise NotInClassError(
                "A8",
                a8.residual,
                a8.tolerance,
                a8.worst_q,
                "the variant without cancellation of V_a (Prop. 4) needs an affine "
                "V_a(q_a); use cancel_potential=True",
            )

    def _resolve_q_star(self, q_star: Any, guess: Any) -> tuple[np.ndarray, str]:
        """(q*, note): the given q* checked by eq. nabvu1, or the root found for "nearest"."""
        robot = self.robot
        s = robot.s
        if isinstance(q_star, str):
            if q_star != "nearest":
                raise ConfigurationError(
                    f"q_star must be {robot.n} numbers (order {list(robot.coordinate_names)}) "
                    f"or 'nearest', got {q_star!r:.60}"
                )
            start = (
                np.zeros(robot.n) if guess is None else _state_vector(robot, guess, "q_star_guess")
            )
            found = self._nearest_equilibrium(start)
            if found is None:
                raise EquilibriumError(
                    "q_star='nearest': the root find of grad V_u(q_u) = 0 from q_u = "
                    f"{full_precision(start[:s])} did not converge to an assignable "
                    "equilibrium; give another q_star_guess"
                )
            q = np.concatenate([found, start[s:]])
            residual = float(np.linalg.norm(robot.potential_gradient(q)[:s]))
            note = (
                f"q* = nearest assignable equilibrium from the guess {full_precision(start)}: "
                f"q* = {full_precision(q)} (|grad V_u(q_u*)| = {residual:.3g}, tolerance "
                f"{self.equilibrium_tol * self._gradient_scale():.3g})"
            )
            return q, note
        if guess is not None:
            raise ConfigurationError("q_star_guess is only used with q_star='nearest'")
        q = _state_vector(robot, q_star, "q_star")
        self._check_equilibrium(q)
        return q, "q* given"

    def _check_equilibrium(self, q_star: np.ndarray) -> None:
        robot = self.robot
        s = robot.s
        grad = robot.potential_gradient(q_star)[:s]
        scale = self._gradient_scale()
        residual = float(np.linalg.norm(grad))
        if residual <= self.equilibrium_tol * scale:
            return
        nearest = self._nearest_equilibrium(q_star)
        raise EquilibriumError(
            f"q_u* = {full_precision(q_star[:s])} is not an assignable "
            "equilibrium (Prop. 2 needs grad V_u(q_u*) = 0)",
            residual=residual,
            tolerance=self.equilibrium_tol * scale,
            nearest=nearest,
            q_a=q_star[s:],
        )

    def _gradient_scale(self) -> float:
        """Largest |grad V(q)| over 16 seeded samples of the default domain [N m or N]."""
        if self._grad_scale is None:
            robot = self.robot
            lo, hi = robot.default_domain()
            rng = np.random.default_rng(0)
            vals = [
                np.linalg.norm(robot.potential_gradient(rng.uniform(lo, hi))) for _ in range(16)
            ]
            self._grad_scale = max(max(vals), 1e-12)
        return self._grad_scale

    def _nearest_equilibrium(self, q_star: np.ndarray) -> np.ndarray | None:
        """Root of grad V_u(q_u, q_a*) = 0 from q_u*, by ``scipy.optimize.root`` (hybr)
        with the analytical Hessian; ``None`` unless it meets the tolerance."""
        from scipy.optimize import root

        robot = self.robot
        s = robot.s
        qa = q_star[s:]

        def fun(qu: np.ndarray) -> np.ndarray:
            return robot.potential_gradient(np.concatenate([qu, qa]))[:s]

        def jac(qu: np.ndarray) -> np.ndarray:
            return robot.potential_hessian(np.concatenate([qu, qa]))[:s, :s]

        try:
            sol = root(fun, q_star[:s], jac=jac, method="hybr", options={"xtol": 1e-15})
        except Exception:  # pragma: no cover - scipy failure modes
            return None
        if not np.all(np.isfinite(sol.x)):
            return None
        x = np.asarray(sol.x, dtype=float)
        if np.linalg.norm(fun(x)) <= self.equilibrium_tol * self._gradient_scale():
            return x
        return None

    # ------------------------------------------------------------------ dynamic terms
    def _terms(self, q: np.ndarray, v: np.ndarray) -> _Terms:
        robot = self.robot
        model, data = robot.model, robot.data
        qp = robot._configuration(q)
        M = pin.crba(model, data, qp)
        M = np.triu(M) + np.triu(M, 1).T
        C = np.array(pin.computeCoriolisMatrix(model, data, qp, robot._to_tangent(v)))
        M = robot._perm_matrix(M)
        C = robot._perm_matrix(C)
        grad_V = robot._potential_gradient(q, qp)
        s = self._s
        X = np.linalg.solve(M[s:, s:], M[s:, :s])
        return _Terms(M, C, grad_V, X)

    def _gamma(self, X: np.ndarray) -> np.ndarray:
        g = self.gains
        return np.hstack([(g.ka - g.ku) * X, g.ka * np.eye(self._m)])

    def y_d(self, q: Any, v: Any) -> np.ndarray:
        """y_d = k_a qdot_a + (k_a - k_u) m_aa^-1 m_au(q_u) qdot_u (eq. yd1), (m,)."""
        q = self.robot._check_vector(q)
        v = self.robot._check_vector(v, "v")
        X = self.robot.coupling_matrix(q)
        return self._gamma(X) @ v

    def nonlinear_gain(self, q: Any) -> np.ndarray:
        """K(q_u) of eq. bark0, (m, m).

        .. math::

            K = k_e I_m + k_a K_D m_{aa}^{-1}
                + k_u K_D m_{aa}^{-1} m_{au} (m^s_{uu})^{-1} m_{au}^\\top m_{aa}^{-1},

        computed as :math:`k_e I + K_D \\Gamma M^{-1} G` (the same matrix; both are tested).
        """
        q = self.robot._check_vector(q)
        M = self.robot.mass_matrix(q)
        s = self._s
        X = np.linalg.solve(M[s:, s:], M[s:, :s])
        g = self.gains
        return _kernels.gain_numpy(M, X, s, g.ke, g.ka, g.ku, self.KD)

    def det_gain(self, q: Any) -> float:
        """det K(q_u): A5 asks it to stay away from 0."""
        return float(np.linalg.det(self.nonlinear_gain(q)))

    def derivative_drift(self, q: Any, v: Any) -> np.ndarray:
        """S(q, qdot) of eq. bfS: the part of K_D dy_d/dt that does not depend on u, (m,)."""
        q = self.robot._check_vector(q)
        v = self.robot._check_vector(v, "v")
        t = self._terms(q, v)
        g = self.gains
        return _kernels.drift_numpy(
            t.M, t.C, t.grad_V, t.X, v, self._s, g.ka, g.ku, self.KD, self.cancel_potential
        )

    def input_u(self, q: Any, tau: Any) -> np.ndarray:
        """The PID's input signal: u = tau - grad V_a(q_a) (eq. utau), or tau (Prop. 4)."""
        tau = np.asarray(tau, dtype=float)
        if not self.cancel_potential:
            return tau.copy()
        return tau - self.robot.potential_gradient(q)[self._s :]

    # ------------------------------------------------------------------ the control law
    def torque(self, q: Any, v: Any, z1: Any, z2: Any = None) -> np.ndarray:
        """Actuated forces tau (m,) [N] or [N m] of the PID-PBC.

        ``derivative="exact"``: solves :math:`K(q_u) u = -K_P y_d - K_I z_1 - S` (eq. bark),
        then :math:`\\tau = u + \\nabla V_a` (or :math:`\\tau = u` without cancellation).
        ``derivative="filtered"``: :math:`k_e u = -K_P y_d - K_I z_1 - K_D a (y_d - z_2)`
        (eq. appdif), z2 required.

        Raises:
            GainError: K(q_u) singular at this state (A5 violated), naming q and det K.
        """
        robot = self.robot
        q = robot._check_vector(q)
        v = robot._check_vector(v, "v")
        z1 = robot._check_vector(z1 if type(z1) is np.ndarray else np.atleast_1d(z1), "z1", self._m)
        if self.derivative == "exact":
            tau, detK, _ = self._torque_exact(q, v, z1)
            self._check_det(q, detK)
            return tau
        z2 = None if z2 is None else robot._check_vector(np.atleast_1d(z2), "z2", self._m)
        return self._torque_filtered(q, v, z1, z2)

    def _torque_filtered(
        self, q: np.ndarray, v: np.ndarray, z1: np.ndarray, z2: np.ndarray | None
    ) -> np.ndarray:
        """Eq. appdif: k_e u = -K_P y_d - K_I z1 - K_D a (y_d - z2)."""
        if z2 is None:
            raise ConfigurationError("derivative='filtered' needs the filter state z2")
        t = self._terms(q, v)
        yd = self._gamma(t.X) @ v
        u = -(self.KP @ yd + self.KI @ z1 + self.KD @ (self.filter_a * (yd - z2))) / self.gains.ke
        return u + t.grad_V[self._s :] if self.cancel_potential else u

    def _check_det(self, q: np.ndarray, detK: float) -> None:
        if not (abs(detK) > self._det_floor):  # also catches NaN
            self._raise_singular(q, detK)

    def _raise_singular(self, q: np.ndarray, detK: float) -> None:
        raise GainError(
            f"K(q_u) is singular at q = {np.array2string(q, precision=4)} "
            f"(det K = {detK:.3g}): A5 fails there"
        )

    def evaluate(
        self, q: Any, v: Any, z1: Any, z2: Any = None
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """(tau, y_d, det K) in one pass over the dynamics: what a simulator needs each step.

        det K is ``nan`` for the filtered derivative (no K to invert).
        """
        robot = self.robot
        q = robot._check_vector(q)
        v = robot._check_vector(v, "v")
        z1 = robot._check_vector(np.atleast_1d(z1), "z1", self._m)
        if self.derivative == "filtered":
            z2 = None if z2 is None else robot._check_vector(np.atleast_1d(z2), "z2", self._m)
            tau = self._torque_filtered(q, v, z1, z2)
            return tau, self.y_d(q, v), float("nan")
        tau, detK, yd = self._torque_exact(q, v, z1)
        self._check_det(q, detK)
        return tau, yd, float(detK)

    def _torque_exact(
        self, q: np.ndarray, v: np.ndarray, z1: np.ndarray, *, compiled: bool = True
    ) -> tuple[np.ndarray, float, np.ndarray]:
        """(tau, det K, y_d) of eq. bark from one call each of crba, Coriolis and gravity."""
        robot = self.robot
        model, data = robot.model, robot.data
        qp = robot._configuration(q)
        Mu = pin.crba(model, data, qp)
        C = pin.computeCoriolisMatrix(model, data, qp, robot._to_tangent(v))
        gp = pin.computeGeneralizedGravity(model, data, qp)
        spring = robot._k * (q - robot._rest) if robot._has_springs else self._zero_n
        kernel = _kernels.torque_exact_compiled
        if compiled and kernel is not None:
            return kernel(Mu, C, gp, spring, robot._idx, v, z1, self._kparams, self._kgains)
        g = self.gains
        return _kernels.torque_exact_numpy(
            Mu,
            C,
            gp,
            spring,
            robot._idx,
            v,
            z1,
            self._s,
            g.ke,
            g.ka,
            g.ku,
            self.KP,
            self.KI,
            self.KD,
            self.cancel_potential,
        )

    def controller_rates(
        self, q: Any, v: Any, z1: Any, z2: Any = None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """(dz1/dt, dz2/dt): dz1/dt = y_d (eq. pidcon1), dz2/dt = b (y_d - z2) (eq. appdif)."""
        yd = self.y_d(q, v)
        if self.derivative == "filtered":
            if z2 is None:
                raise ConfigurationError("derivative='filtered' needs the filter state z2")
            return yd, self.filter_b * (yd - np.asarray(z2, dtype=float))
        return yd, None

    # ------------------------------------------------------------------ equilibrium assignment
    def integrator_from_q(self, q: Any) -> np.ndarray:
        """Static form of the integrator (eq. z11 with z1(0) of eq. z10), (m,).

        .. math::

            z_1(q) = k_a (q_a - q_a^\\star) + (k_a - k_u) [V_N(q_u) - V_N(q_u^\\star)] + z_1^\\star,

        with :math:`z_1^\\star = 0` with cancellation and :math:`-k_e K_I^{-1} s_a` without.
        """
        q = self.robot._check_vector(q)
        s = self._s
        g = self.gains
        VN = self.robot.coupling_potential(q[:s])
        return g.ka * (q[s:] - self.q_star[s:]) + (g.ka - g.ku) * (VN - self._VN_star) + self._z1_eq

    def initial_integrator(self, q0: Any) -> np.ndarray:
        """z1(0) of eq. z10 that assigns the equilibrium q* (Prop. 2), (m,).

        Without cancellation of V_a the value is shifted by :math:`-k_e K_I^{-1} s_a`
        (see :attr:`z1_equilibrium`).
        """
        return self.integrator_from_q(q0)

    def initial_filter_state(self, q0: Any, v0: Any) -> np.ndarray | None:
        """z2(0) = y_d(0) for the filtered derivative (the estimate starts at 0); else None."""
        if self.derivative != "filtered":
            return None
        return self.y_d(q0, v0)

    def static_torque(self, q: Any, v: Any, z2: Any = None) -> np.ndarray:
        """Torque of the static state feedback where z1 = :meth:`integrator_from_q` (q)."""
        return self.torque(q, v, self.integrator_from_q(q), z2)

    def with_setpoint(self, q_star: Any) -> PIDPBC:
        """The same controller for another equilibrium (validated; gains unchanged)."""
        return type(self)(
            self.robot,
            self.gains,
            q_star,
            self.cancel_potential,
            self.derivative,
            derivative_filter=(self.filter_a, self.filter_b),
            check_class=self.report is not None,
            equilibrium_tol=self.equilibrium_tol,
            assumption_tol=self.assumption_tol,
            _report=self.report,
        )._in_form(self.form)

    def integrator_jump(self, q_star_new: Any) -> np.ndarray:
        """Change of z1 at a set-point change q* -> q*' (m,).

        The PID's equilibrium is fixed by the constant kappa of eq. z11, set once through
        z1(0). A new set point therefore needs z1 to jump by

        .. math::

            \\Delta z_1 = -k_a (q_a^{\\star\\prime} - q_a^\\star)
                - (k_a - k_u)[V_N(q_u^{\\star\\prime}) - V_N(q_u^\\star)]
                + (z_1^{\\star\\prime} - z_1^\\star),

        so that the integrator form keeps z1 = :meth:`integrator_from_q` of the new
        controller (the static form needs no jump).
        """
        new = self.with_setpoint(q_star_new)
        s = self._s
        g = self.gains
        return (
            -g.ka * (new.q_star[s:] - self.q_star[s:])
            - (g.ka - g.ku) * (new._VN_star - self._VN_star)
            + (new._z1_eq - self._z1_eq)
        )

    # ------------------------------------------------------------------ Lyapunov terms
    def desired_inertia(self, q: Any) -> np.ndarray:
        """M_d(q_u) of eq. mdph, (n, n).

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

    def desired_potential(self, q: Any) -> float:
        """V_d(q) of eq. vdph [J-like units of k_e k_u V]:

        .. math::

            V_d = k_e k_u V_u(q_u) + \\tfrac12 \\| k_a (q_a - q_a^\\star)
                  + (k_a - k_u)[V_N(q_u) - V_N(q_u^\\star)] \\|^2_{K_I}.
        """
        q = self.robot._check_vector(q)
        s = self._s
        g = self.gains
        w = self.integrator_from_q(q) - self._z1_eq
        return g.ke * g.ku * self.robot.unactuated_potential(q[:s]) + 0.5 * float(w @ self.KI @ w)

    def lyapunov(self, q: Any, v: Any) -> float:
        """H_d(q, qdot) = 1/2 qdot^T M_d qdot + V_d(q) (eq. tilhd with eq. vdph)."""
        v = self.robot._check_vector(v, "v")
        return 0.5 * float(v @ self.desired_inertia(q) @ v) + self.desired_potential(q)

    def storage(self, q: Any, v: Any, z1: Any) -> float:
        """U(q, qdot, z1) of eq. u; along the closed loop dU/dt = -|y_d|^2_{K_P} (eq. dotu).

        .. math::

            U = k_e [k_a H_a + k_u H_u] + \\tfrac12 \\|y_d\\|^2_{K_D} + \\tfrac12 \\|z_1\\|^2_{K_I}.

        Without cancellation the storage functions of Prop. 4 (eq. newstofun1a/2a) are used,
        with :math:`V_a(q_a) = V(0, q_a) - V(0, 0)` and :math:`V_0 = s_a^\\top V_N(q_u)` (see
        docs/paper-notes.md on the sign of eq. V0); then U - H_d is a constant.
        """
        robot = self.robot
        q = robot._check_vector(q)
        v = robot._check_vector(v, "v")
        z1 = robot._check_vector(np.atleast_1d(z1), "z1", self._m)
        g = self.gains
        H_u, H_a = robot.storage_functions(q, v)
        if not self.cancel_potential:
            s = self._s
            V0 = float(self._s_a @ robot.coupling_potential(q[:s]))
            H_u = H_u - V0
            H_a = H_a + robot.actuated_potential(q[s:]) + V0
        yd = self.y_d(q, v)
        return (
            g.ke * (g.ka * H_a + g.ku * H_u)
            + 0.5 * float(yd @ self.KD @ yd)
            + 0.5 * float(z1 @ self.KI @ z1)
        )

    # ------------------------------------------------------------------ gain conditions
    def check_gains(self, samples: int = 256, domain: Any = None, seed: int = 0) -> GainReport:
        """Check A5, A7 and the sign condition of Lemma 1 on seeded samples of a domain.

        * **A5**: det K(q_u) keeps one sign and stays away from 0: residual
          :math:`\\min |\\det K| / |k_e|^m` must exceed the tolerance and det K must not change
          sign (a sign change means a zero crossing on a connected domain).
        * **A7**: M_d(q_u) > 0 on every sample (residual: smallest eigenvalue over largest) and
          V_d with an isolated minimum at q*: the Hessian at q*,
          :math:`k_e k_u \\nabla^2 V_u(q_u^\\star) \\oplus 0 + J^\\top K_I J` with
          :math:`J = [(k_a-k_u) m_{aa}^{-1} m_{au}(q_u^\\star),\\; k_a I]`, positive definite, and
          V_d(q) > V_d(q*) on every sample.
        * **Lemma 1**: sign(k_e) = sign(k_a) = sign(k_u) (eq. sigcon), which gives the
          passivity (L2-stability) argument of Sec. 3.
        * **filter** (``derivative="filtered"`` only): with :math:`e = y_d - z_2`,
          :math:`\\dot e = -(bI + \\tfrac{a}{k_e}(K(q_u) - k_e I))\\, e + \\dots`, a fast mode
          that decays only if :math:`\\min \\mathrm{Re\\,eig}(bI + \\tfrac{a}{k_e}(K - k_e I)) > 0`
          (residual: that minimum over b). For a = b: K/k_e must have eigenvalues with
          positive real parts, which the Sec. 6.2 gains (K < 0 < k_e) violate at every
          bandwidth. A5 is reported but not required.

        Returns a :class:`GainReport` (the same form as the checker's report).
        """
        from .assumptions import AssumptionResult, _check_samples, _check_seed, _resolve_domain

        robot = self.robot
        g = self.gains
        s, m = self._s, self._m
        samples = _check_samples(samples)
        if samples > MAX_GAIN_SAMPLES:
            raise ConfigurationError(
                f"samples = {samples} exceeds the limit MAX_GAIN_SAMPLES = {MAX_GAIN_SAMPLES} "
                "of check_gains (each sample costs a few quadratures of V_N)"
            )
        seed = _check_seed(seed)
        box = _resolve_domain(robot, domain)
        qs = np.random.default_rng(seed).uniform(box[0], box[1], size=(samples, robot.n))

        results = []
        # A5
        dets = np.array([self.det_gain(q) for q in qs])
        scale = abs(g.ke) ** m
        margin = float(np.min(np.abs(dets)) / scale)
        worst = qs[int(np.argmin(np.abs(dets)))]
        same_sign = bool(np.all(dets > 0) or np.all(dets < 0))
        tol = 1e-6
        msg = (
            f"det K in [{dets.min():.4g}, {dets.max():.4g}] on the samples; min |det K|/|ke|^m"
            f" = {margin:.3g}"
        )
        if not same_sign:
            msg += "; det K changes sign, so it crosses 0 inside the domain"
        if self.derivative == "filtered":
            msg += " (not needed by the filtered derivative, which inverts no K; see 'filter')"
            holds5 = True
        else:
            holds5 = same_sign and margin > tol
        results.append(
            AssumptionResult(
                "A5",
                "det K(q_u) != 0 (well-posedness)",
                holds5,
                margin,
                tol,
                worst,
                msg,
                sense=">=",
            )
        )
        if self.derivative == "filtered":
            # Fast mode of the approximate differentiator: with e = y_d - z2,
            # de/dt = -(b I + (a/k_e)(K(q_u) - k_e I)) e + (slow terms); it must decay.
            a, b = self.filter_a, self.filter_b
            lam = np.array(
                [
                    np.linalg.eigvals(
                        b * np.eye(m) + (a / g.ke) * (self.nonlinear_gain(q) - g.ke * np.eye(m))
                    ).real.min()
                    for q in qs
                ]
            )
            fmargin = float(lam.min() / b)
            results.append(
                AssumptionResult(
                    "filter",
                    "fast mode of the filtered derivative (eq. appdif) decays",
                    bool(fmargin > 0),
                    fmargin,
                    0.0,
                    qs[int(np.argmin(lam))],
                    f"min Re eig(b I + (a/ke)(K - ke I))/b = {fmargin:.3g} with (a, b) = "
                    f"({a:g}, {b:g}); for a = b this asks K(q_u)/ke to have eigenvalues with "
                    "positive real parts",
                    sense=">=",
                )
            )
        # A7: M_d > 0
        ratios = []
        for q in qs:
            w = np.linalg.eigvalsh(self.desired_inertia(q))
            ratios.append(w[0] / max(abs(w[-1]), 1e-300))
        ratios_a = np.array(ratios)
        i_worst = int(np.argmin(ratios_a))
        md_ok = bool(ratios_a.min() > 0)
        # A7: V_d isolated minimum at q*
        X = robot.coupling_matrix(self.q_star)
        J = np.hstack([(g.ka - g.ku) * X, g.ka * np.eye(m)])
        H = J.T @ self.KI @ J
        Hv = robot.potential_hessian(self.q_star)
        H[:s, :s] += g.ke * g.ku * Hv[:s, :s]
        wH = np.linalg.eigvalsh(H)
        hess_ok = bool(wH[0] > 1e-12 * max(abs(wH[-1]), 1e-300))
        Vd_star = self.desired_potential(self.q_star)
        Vd = np.array([self.desired_potential(q) for q in qs])
        below = Vd < Vd_star - 1e-12 * max(1.0, abs(Vd_star))
        vd_global = not bool(np.any(below))
        holds7 = md_ok and hess_ok
        msg7 = (
            f"min eig(M_d)/max eig(M_d) = {ratios_a.min():.3g} over the samples; "
            f"Hessian of V_d at q* has eigenvalues in [{wH[0]:.4g}, {wH[-1]:.4g}]"
        )
        if vd_global:
            msg7 += "; V_d(q) > V_d(q*) on every sample"
        else:
            msg7 += f"; V_d(q) < V_d(q*) on {int(below.sum())} samples (minimum only local)"
        worst7 = qs[i_worst] if not md_ok else (None if hess_ok else self.q_star.copy())
        results.append(
            AssumptionResult(
                "A7",
                "M_d(q_u) > 0 and V_d with an isolated minimum at q*",
                holds7,
                float(min(ratios_a.min(), wH[0] / max(abs(wH[-1]), 1e-300))),
                0.0,
                worst7,
                msg7,
                sense=">=",
            )
        )
        signs = {np.sign(g.ke), np.sign(g.ka), np.sign(g.ku)}
        results.append(
            AssumptionResult(
                "Lemma1",
                "sign(ke) = sign(ka) = sign(ku) (eq. sigcon, passivity of the loop)",
                len(signs) == 1,
                0.0 if len(signs) == 1 else 1.0,
                0.0,
                None,
                f"ke = {g.ke:g}, ka = {g.ka:g}, ku = {g.ku:g}",
                structural=True,
            )
        )
        return GainReport(
            results=tuple(results),
            samples=len(qs),
            seed=seed,
            domain=box,
            robot_name=robot.name,
            coordinate_names=robot.coordinate_names,
            controller=repr(self),
        )

    # ------------------------------------------------------------------ the engine's protocol
    #: how the integrator enters the law in simulations: ``"integrator"`` (z1 integrated,
    #: eq. pidcon1) or ``"static"`` (z1 of eq. z11 from q); see :meth:`with_form`.
    form: str = "integrator"
    #: name of the stop condition of :meth:`stop_margin` (the engine's ``Trajectory.status``).
    stop_name = "det K(q_u)"
    stop_reason = "the control law (eq. bark) becomes singular (A5 fails along the motion)"

    def __getstate__(self) -> dict[str, Any]:
        # the simulation caches (a closure, the last det K) are rebuilt after unpickling
        state = dict(self.__dict__)
        for key in ("_law", "_last_det", "control_unchecked", "_sampled_fast"):
            state.pop(key, None)
        return state

    def _in_form(self, form: str) -> PIDPBC:
        self.form = form
        return self

    def with_form(self, form: str) -> PIDPBC:
        """The same law with z1 integrated (``"integrator"``) or from eq. z11 (``"static"``)."""
        if form not in ("integrator", "static"):
            raise ConfigurationError(f"form must be 'integrator' or 'static', got {form!r}")
        import copy

        new = copy.copy(self)
        # the caches are bound to the form
        for key in ("_law", "_last_det", "control_unchecked", "_sampled_fast"):
            new.__dict__.pop(key, None)
        return new._in_form(form)

    @property
    def stop_status(self) -> str | None:
        """``"singular_gain"``; ``None`` for the filtered derivative, which inverts no K."""
        return None if self.derivative == "filtered" else "singular_gain"

    @property
    def state_size(self) -> int:
        """Size of xi: (z1[, z2]) in the integrator form, () or (z2) in the static form."""
        k = self._m if self.form == "integrator" else 0
        return k + (self._m if self.derivative == "filtered" else 0)

    def initial_state(self, q0: Any, v0: Any, *, z1: Any = None, z2: Any = None) -> np.ndarray:
        """xi(0): z1(0) of eq. z10 (or ``z1``) and z2(0) = y_d(0) (or ``z2``) as they apply."""
        robot, m = self.robot, self._m
        parts = []
        if self.form == "integrator":
            if z1 is None:
                parts.append(self.initial_integrator(q0))
            else:
                parts.append(robot._check_vector(np.atleast_1d(np.asarray(z1, float)), "z1_0", m))
        elif z1 is not None:
            raise ConfigurationError(
                "z1_0 cannot be given with form='static': the static form sets z1 from q "
                "(eq. z11)"
            )
        if self.derivative == "filtered":
            if z2 is None:
                parts.append(self.initial_filter_state(q0, v0))
            else:
                parts.append(robot._check_vector(np.atleast_1d(np.asarray(z2, float)), "z2_0", m))
        elif z2 is not None:
            raise ConfigurationError("z2_0 is given but the controller uses derivative='exact'")
        return np.concatenate(parts) if parts else np.zeros(0)

    def _parts(self, q: np.ndarray, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        m = self._m
        if self.form == "integrator":
            z1 = xi[:m]
            z2 = xi[m:] if self.derivative == "filtered" else None
        else:
            z1 = self.integrator_from_q(q)
            z2 = xi if self.derivative == "filtered" else None
        return z1, z2

    def control(self, q: Any, v: Any, xi: Any) -> tuple[np.ndarray, np.ndarray]:
        """(tau, dxi/dt) of the protocol: tau of :meth:`evaluate`, dz1/dt = y_d (eq.
        pidcon1), dz2/dt = b (y_d - z2) (eq. appdif)."""
        if self.form == "integrator" and self.derivative == "exact" and self._plain_evaluate:
            robot = self.robot
            return self.control_unchecked(
                robot._check_vector(q), robot._check_vector(v, "v"),
                robot._check_vector(xi, "xi", self._m),
            )
        z1, z2 = self._parts(q, xi)
        tau, yd, _ = self.evaluate(q, v, z1, z2)
        if z2 is None:
            return tau, (yd if self.form == "integrator" else np.zeros(0))
        dz2 = self.filter_b * (yd - z2)
        return tau, (np.concatenate([yd, dz2]) if self.form == "integrator" else dz2)

    def control_unchecked(
        self, q: np.ndarray, v: np.ndarray, xi: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`control` for arguments the engine guarantees (finite float64 vectors of the
        right sizes): the hot path of a simulation, the torque kernel once."""
        law = self.__dict__.get("_law")
        if law is None:
            # the closure shadows this method on the instance from now on
            law = self.__dict__["_law"] = self.__dict__["control_unchecked"] = self._make_law()
        return law(q, v, xi)

    def _make_law(self) -> Any:
        """The closure behind :meth:`control_unchecked`, with every lookup done once."""
        if not (self.form == "integrator" and self.derivative == "exact"
                and self._plain_evaluate):
            return self.control
        robot = self.robot
        kernel = _kernels.torque_exact_compiled
        if kernel is None or not robot._plain_config or robot._has_springs:

            def law(q: np.ndarray, v: np.ndarray, xi: np.ndarray) -> Any:
                tau, detK, yd = self._torque_exact(q, v, xi)
                self._check_det(q, detK)
                self._last_det = (q.copy(), detK)
                return tau, yd

            return law
        model, data, idx, zero = robot.model, robot.data, robot._idx, self._zero_n
        inv = None if robot._identity_order else robot._inv_idx
        params, gains, floor = self._kparams, self._kgains, self._det_floor
        crba, coriolis = pin.crba, pin.computeCoriolisMatrix
        gravity = pin.computeGeneralizedGravity

        def law(q: np.ndarray, v: np.ndarray, xi: np.ndarray) -> Any:
            qp, vp = (q, v) if inv is None else (q[inv], v[inv])
            Mu = crba(model, data, qp)
            C = coriolis(model, data, qp, vp)
            tau, detK, yd = kernel(Mu, C, gravity(model, data, qp), zero, idx, v, xi, params,
                                   gains)
            if not (abs(detK) > floor):  # also catches NaN
                self._raise_singular(q, detK)
            self._last_det = (q.copy(), detK)
            return tau, yd

        return law

    @property
    def _plain_evaluate(self) -> bool:
        # a subclass that overrides evaluate() is reached through it
        plain = self.__dict__.get("_plain")
        if plain is None:
            plain = self.__dict__["_plain"] = type(self).evaluate is PIDPBC.evaluate
        return plain

    def stop_margin(self, q: Any, v: Any, xi: Any) -> float:
        """det K(q_u) (the engine stops where it falls, relative to its initial value).

        An adaptive integrator asks for it at the end point of each step, where the last
        :meth:`control` call already computed det K: that value is reused.
        """
        last = self.__dict__.get("_last_det")
        if last is not None and type(q) is np.ndarray and bool((last[0] == q).all()):
            return last[1]
        return self.det_gain(q)

    def state_jump(self, new: PIDPBC, xi: Any) -> np.ndarray:
        """xi right after switching to ``new`` (another set point): z1 jumps by
        :meth:`integrator_jump` in the integrator form; z2 and the static form do not jump."""
        xi = np.array(xi, dtype=float)
        if self.form == "integrator":
            s, g = self._s, self.gains
            xi[: self._m] += (
                -g.ka * (new.q_star[s:] - self.q_star[s:])
                - (g.ka - g.ku) * (new._VN_star - self._VN_star)
                + (new._z1_eq - self._z1_eq)
            )
        return xi

    def sampled_update(
        self, q: Any, v: Any, xi: Any, period: float, memory: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A tick of the sampled-data PID: Tustin's rule on the integrator and the filter.

        .. math::

            z_{1,k} = z_{1,k-1} + \\tfrac T2 (y_{d,k-1} + y_{d,k}), \\qquad
            z_{2,k} = \\frac{(1 - a) z_{2,k-1} + a (y_{d,k-1} + y_{d,k})}{1 + a},
            \\ a = \\tfrac{bT}2,

        (the static form takes z1 of eq. z11 at the measured q); ``memory`` is
        :math:`y_{d,k-1}` (``None`` at the first tick). Returns (tau_k, xi_k, y_{d,k}).
        """
        m, T = self._m, float(period)
        xi = np.asarray(xi, dtype=float)
        if self.derivative == "exact" and self._plain_evaluate:
            return self._sampled_exact(q, v, xi, T, memory)
        y_k = np.asarray(self.y_d(q, v), dtype=float)
        parts = []
        if self.form == "integrator":
            z1 = xi[:m] if memory is None else xi[:m] + 0.5 * T * (memory + y_k)
            parts.append(z1)
        else:
            z1 = np.asarray(self.integrator_from_q(q), dtype=float)
        z2 = None
        if self.derivative == "filtered":
            z2 = xi[-m:]
            if memory is not None:
                a = 0.5 * self.filter_b * T
                z2 = ((1 - a) * z2 + a * (memory + y_k)) / (1 + a)
            parts.append(z2)
        tau, _, detK = self.evaluate(q, v, z1, z2)
        self._last_det = (np.array(q, dtype=float), float(detK))  # for stop_margin
        return tau, (np.concatenate(parts) if parts else np.zeros(0)), y_k

    def _sampled_exact(self, q: Any, v: Any, xi: np.ndarray, T: float, memory: Any
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`sampled_update` of the exact derivative: y_d comes from the kernel (it does
        not depend on z1), the torque from a second call at the updated z1."""
        robot, m = self.robot, self._m
        q = robot._check_vector(q)
        v = robot._check_vector(v, "v")
        if self.form == "integrator":
            z_prev = robot._check_vector(np.ascontiguousarray(xi[:m]), "xi", m)
            fast = self._sampled_law()
            if fast is not None:
                return fast(q, v, z_prev, T, memory)
            tau, detK, y_k = self._torque_exact(q, v, z_prev)
            if memory is not None:
                tau, detK, _ = self._torque_exact(q, v, z_prev + 0.5 * T * (memory + y_k))
                z_prev = z_prev + 0.5 * T * (memory + y_k)
            new_xi = z_prev
        else:
            tau, detK, y_k = self._torque_exact(q, v, self.integrator_from_q(q))
            new_xi = np.zeros(0)
        self._check_det(q, detK)
        self._last_det = (q.copy(), float(detK))  # for stop_margin
        return tau, new_xi, y_k

    def sampled_update_unchecked(
        self, q: np.ndarray, v: np.ndarray, xi: np.ndarray, period: float, memory: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`sampled_update` for arguments the engine guarantees (finite float64
        vectors of the right sizes): the hot path of a sampled-data run."""
        fast = self._sampled_law()
        if fast is None:
            return self.sampled_update(q, v, xi, period, memory)
        return fast(q, v, xi, float(period), memory)

    def _sampled_law(self) -> Any:
        """A tick of the exact-derivative integrator form from one pass over the dynamics
        (``pin.crba``, Coriolis, gravity) and two calls of the compiled kernel: the first
        gives :math:`y_{d,k}` (independent of z1), the second tau at Tustin's updated z1.
        ``None`` where that path does not apply (no Numba, springs, nq != nv, a subclass
        overriding :meth:`evaluate`, static form, filtered derivative). Cached."""
        law = self.__dict__.get("_sampled_fast", False)
        if law is not False:
            return law
        robot = self.robot
        kernel = _kernels.torque_exact_compiled
        if (kernel is None or not robot._plain_config or robot._has_springs
                or self.form != "integrator" or self.derivative != "exact"
                or not self._plain_evaluate):
            self.__dict__["_sampled_fast"] = None
            return None
        model, data, idx, zero = robot.model, robot.data, robot._idx, self._zero_n
        inv = None if robot._identity_order else robot._inv_idx
        params, gains, floor = self._kparams, self._kgains, self._det_floor
        crba, coriolis = pin.crba, pin.computeCoriolisMatrix
        gravity = pin.computeGeneralizedGravity

        def law(q: np.ndarray, v: np.ndarray, z: np.ndarray, T: float, memory: Any
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            qp, vp = (q, v) if inv is None else (q[inv], v[inv])
            Mu = crba(model, data, qp)
            C = coriolis(model, data, qp, vp)
            g = gravity(model, data, qp)
            tau, detK, y_k = kernel(Mu, C, g, zero, idx, v, z, params, gains)
            if memory is not None:
                z = z + 0.5 * T * (memory + y_k)
                tau, detK, _ = kernel(Mu, C, g, zero, idx, v, z, params, gains)
            if not (abs(detK) > floor):  # also catches NaN
                self._raise_singular(q, detK)
            self._last_det = (q.copy(), float(detK))  # for stop_margin
            return tau, z, y_k

        self.__dict__["_sampled_fast"] = law
        return law

    def dissipation_rate(self, q: Any, v: Any, xi: Any, xi_dot: Any) -> float:
        """|y_d|^2_{K_P}, the rate of decrease of U along the closed loop (eq. dotu)."""
        if xi_dot is not None and self.form == "integrator":
            yd = np.asarray(xi_dot)[: self._m]
        else:
            yd = self.y_d(q, v)
        return float(yd @ self.KP @ yd)

    def auxiliary_states(self, sampled: bool) -> int:
        """How many auxiliary states the engine integrates for :meth:`diagnostics`: V_N(q_u)
        (m,) on the continuous static form (which evaluates eq. z11 anyway); none on the
        continuous integrator form, where z1 itself integrates y_d and V_N follows from it,
        nor with sampled data, where one quadrature per recorded sample is cheaper than one
        more state in every step."""
        return self._m if (self.form == "static" and not sampled) else 0

    def auxiliary_initial(self, q0: Any, v0: Any) -> np.ndarray:
        """V_N(q_u(0)) (one quadrature, :meth:`Robot.coupling_potential`)."""
        return self.robot.coupling_potential(np.asarray(q0, dtype=float)[: self._s])

    def auxiliary_rate(self, q: Any, v: Any, xi: Any, xi_dot: Any) -> np.ndarray:
        """dV_N/dt = m_aa^-1 m_au(q_u) qdot_u (eq. dotvn), at the true state.

        In the continuous integrator form it is read off dz1/dt = y_d:
        :math:`(y_d - k_a \\dot q_a)/(k_a - k_u)`, no extra Pinocchio call.
        """
        s, g = self._s, self.gains
        if xi_dot is not None and self.form == "integrator":
            return (xi_dot[: self._m] - g.ka * v[s:]) * (1.0 / (g.ka - g.ku))
        return self.robot.coupling_matrix(q) @ v[:s]

    def diagnostics(
        self, q: np.ndarray, v: np.ndarray, xi: np.ndarray, tau: np.ndarray,
        aux: np.ndarray | None = None, period: float = 0.0,
    ) -> dict[str, np.ndarray | None]:
        """The signals recorded for each sample (rows): z1, z2, u, y_d, K, det_K, H_d, U.

        One ``pin.crba``, one ``pin.computeGeneralizedGravity`` and one or two
        ``pin.computePotentialEnergy`` a sample; the rest vectorised over the samples.
        ``aux`` is V_N(q_u) integrated along the motion (:meth:`auxiliary_rate`); without it
        V_N follows from the integrated z1 (continuous integrator form, ``period`` = 0) or
        is computed by quadrature per sample (sampled data: Tustin's z1 is not exact). z1 is
        the integrator of xi (integrator form) or eq. z11 at q (static form); H_d is eq.
        tilhd with eq. vdph, U eq. u
        (the same formulas as :meth:`lyapunov` and :meth:`storage`, which the tests compare).
        """
        from ._diagnostics import pidpbc_diagnostics

        return pidpbc_diagnostics(self, q, v, xi, tau, aux, period)

    # ------------------------------------------------------------------ linearisation
    def linearize(self) -> Any:
        """Tangent linearisation of the closed loop at (q*, 0, z1*[, 0]) (analytical).

        State (q, qdot, z1), plus z2 with the filtered derivative; both variants, whatever
        the simulation :attr:`form` (``.reduced()`` is the static form). See
        :func:`pidpbc_pin.analysis.linearize.closed_loop_linearization` for the derivation
        from Pinocchio's ABA and gravity derivatives. Returns a
        :class:`~pidpbc_pin.analysis.linearize.Linearization`.
        """
        from .analysis.linearize import closed_loop_linearization

        return closed_loop_linearization(self)

    def poles(self) -> np.ndarray:
        """Closed-loop poles [1/s]: eigenvalues of :meth:`linearize` on the level set of the
        integrator's invariant (eq. z11) that z1(0) of eq. z10 selects, i.e. without the m
        structural zeros; 2n of them (2n + m with the filtered derivative), by decreasing
        real part. The decay rate is ``-poles().real.max()``."""
        return self.linearize().poles()

    # ------------------------------------------------------------------ pickling
    #: arrays made read-only on construction; pickling drops the flag, unpickling sets it
    _READ_ONLY = ("q_star", "KP", "KI", "KD", "_z1_eq")

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Unpickling (e.g. in the workers of :func:`~pidpbc_pin.simulate_many`): the
        attributes as sent (the robot rebuilds its own buffers, see ``Robot.__setstate__``),
        so that the copy computes the same torques bit for bit without re-running the
        constructor's assumption checks; the read-only arrays stay read-only."""
        self.__dict__.update(state)
        for name in self._READ_ONLY:
            arr = self.__dict__.get(name)
            if isinstance(arr, np.ndarray):
                arr.setflags(write=False)

    # ------------------------------------------------------------------ control loop
    def discrete(
        self,
        dt: float,
        *,
        torque_limits: Any = None,
        anti_windup: str | None = "conditional",
    ) -> Any:
        """A stateful stepper for a control loop of period dt [s]: ``tau = stepper.step(q, v)``.

        The engine's sampled-data controller (``simulate(..., control_period=dt)``: Tustin
        update of z1, held torque) one tick at a time, with its own Pinocchio data, optional
        saturation ``torque_limits`` and anti-windup; see
        :class:`~pidpbc_pin.discrete.DiscretePIDPBC`.
        """
        from .discrete import DiscretePIDPBC

        return DiscretePIDPBC(self, dt, torque_limits=torque_limits, anti_windup=anti_windup)


@dataclass(frozen=True, repr=False)
class GainReport:
    """Result of :meth:`PIDPBC.check_gains`: A5, A7 and the sign condition of Lemma 1.

    Attributes:
        results: :class:`~pidpbc_pin.assumptions.AssumptionResult` for "A5", "A7", "Lemma1".
        samples, seed, domain: the seeded samples of the box (lower, upper) they rest on.
        robot_name, coordinate_names: the robot and its coordinate order.
        controller: description of the controller checked.
    """

    results: tuple[Any, ...]
    samples: int
    seed: int
    domain: tuple[np.ndarray, np.ndarray]
    robot_name: str
    coordinate_names: tuple[str, ...]
    controller: str

    def __getitem__(self, name: str) -> Any:
        for r in self.results:
            if r.name == name:
                return r
        raise KeyError(
            f"no condition {name!r}; checked: " + ", ".join(r.name for r in self.results)
        )

    def __iter__(self) -> Any:
        return iter(self.results)

    def __repr__(self) -> str:
        verdicts = " ".join(f"{r.name}={'yes' if r.holds else 'no'}" for r in self.results)
        return (
            f"GainReport({self.robot_name!r}, lyapunov_stable={self.lyapunov_stable}, "
            f"{verdicts}, samples={self.samples}, seed={self.seed})"
        )

    @property
    def lyapunov_stable(self) -> bool:
        """A5 and A7 hold on the samples: Prop. 3 gives a stable equilibrium."""
        return bool(self["A5"].holds and self["A7"].holds)

    def _footer(self) -> str:
        from .assumptions import domain_text

        box = domain_text(self.coordinate_names, self.domain)
        return (
            f"A5 and A7 (Prop. 3, Lyapunov stability): {'yes' if self.lyapunov_stable else 'no'}."
            f"\nEvidence on {self.samples} seeded samples (seed {self.seed}) of the domain {box}; "
            "not a proof."
        )

    def __str__(self) -> str:
        lines = [f"Gain conditions of Romero et al. 2018 for {self.controller}"]
        for r in self.results:
            worst = (
                "-" if r.worst_q is None else np.array2string(np.asarray(r.worst_q), precision=3)
            )
            lines.append(
                f"  {r.name:<7} {'yes' if r.holds else 'NO ':<4} residual {r.residual:<10.3g} "
                f"worst q {worst:<20} {r.message}"
            )
        return "\n".join(lines + ["", self._footer()])

    def _repr_html_(self) -> str:
        import html

        esc = html.escape
        rows = "".join(
            f"<tr><td title='{esc(r.description)}'>{esc(r.name)}</td>"
            f"<td style='color:{'#1a7f37' if r.holds else '#cf222e'}'>"
            f"{'yes' if r.holds else 'no'}</td>"
            f"<td>{r.residual:.3g}</td><td>{esc(r.message)}</td></tr>"
            for r in self.results
        )
        foot = "".join(f"<p>{esc(x)}</p>" for x in self._footer().split("\n"))
        return (
            f"<div class='pidpbc-gains'><p>Gain conditions for {esc(self.controller)}</p>"
            "<table><thead><tr><th>condition</th><th>holds</th><th>residual</th><th>message"
            f"</th></tr></thead><tbody>{rows}</tbody></table>{foot}</div>"
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable summary."""
        lo, hi = self.domain
        return {
            "controller": self.controller,
            "robot": self.robot_name,
            "coordinates": list(self.coordinate_names),
            "samples": self.samples,
            "seed": self.seed,
            "domain": {"lower": [float(x) for x in lo], "upper": [float(x) for x in hi]},
            "lyapunov_stable": self.lyapunov_stable,
            "results": [r.to_dict() for r in self.results],
        }
