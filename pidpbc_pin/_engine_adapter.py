"""The PID-PBC as the engine's controller: the members :func:`~pidpbc_pin.simulate`, the
sampled-data loop, the stepper and the recorder call (the protocol of
:mod:`pidpbc_pin.simulation.protocol`), apart from the law itself.

:class:`EngineAdapter` is a mixin of :class:`~pidpbc_pin.PIDPBC`: the controller's class
holds the law's parameters, the equilibrium assignment and the Lyapunov terms
(:mod:`pidpbc_pin.controller`); this one turns them into what the engine asks of any
controller, so that a reader of either finds one job in it:

* the state xi = (z1[, z2]) of the PID (eq. (11) [pidcon1], eq. (17) [appdif]) and its two
  forms, z1 integrated or from eq. (24) [z11] (:meth:`~EngineAdapter.with_form`);
* ``control`` and its unchecked hot path, the closed-loop field of the controller's own
  model (:meth:`~EngineAdapter.model_field`) and the sampled-data tick with Tustin's rule
  (:meth:`~EngineAdapter.sampled_update`), each built once as a closure over the compiled law
  of :mod:`pidpbc_pin.law` (``_make_law``, ``_field``, ``_sampled_fast``) and
  cached on the instance (dropped on pickling and on a change of form);
* the stop condition det K(q_u) (A5 along the motion), the jump of z1 at a set-point change,
  the auxiliary state V_N(q_u), the recorded signals (:mod:`pidpbc_pin._diagnostics`),
  pickling (the caches dropped, the read-only arrays kept read-only) and the
  python-control system (:mod:`pidpbc_pin.iosys`).

Two mixins, one the base of the other: :class:`SampledTick` (``evaluate``, which the engine
calls each step, and the sampled-data tick) and :class:`EngineAdapter` (the rest of the
protocol). Mixins rather than an object the controller holds: the engine's protocol is a set
of methods on the controller itself (``ctrl.control``, ``ctrl.model_field()``...), which a
held object would have to forward one by one. They read the controller's parameters as
attributes (``_Host``, declared for the type checker only) and never import
:mod:`pidpbc_pin.controller`, which imports them. Whether a subclass of
:class:`~pidpbc_pin.PIDPBC` overrides ``evaluate`` (then the compiled paths step aside and
the subclass's law is called) is read against :class:`SampledTick`'s own.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, TypeAlias, TypeVar

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from . import _kernels, law
from ._diagnostics import SignalBatch, pidpbc_diagnostics
from ._lazy import lazy_type
from ._pidpbc_like import PidPbcLike
from .errors import ConfigurationError, GainError
from .iosys import controller_iosystem
from .protocols import FloatArray
from .robot import Robot

__all__ = ["EngineAdapter", "SampledTick"]

#: ``control_unchecked(q, v, xi) -> (tau, xi_dot)``
Law: TypeAlias = Callable[[FloatArray, FloatArray, FloatArray], tuple[FloatArray, FloatArray]]
#: ``field(x) -> (dx/dt, ok)`` of :meth:`EngineAdapter.model_field`
Field: TypeAlias = Callable[[FloatArray], tuple[FloatArray, bool]]
#: ``tick(q, v, z1_prev, T, y_prev) -> (tau_k, z1_k, y_k)`` of a sampled-data tick
Tick: TypeAlias = Callable[
    [FloatArray, FloatArray, FloatArray, float, "FloatArray | None"],
    tuple[FloatArray, FloatArray, FloatArray],
]

#: ``(M upper triangle, C, gravity, spring force)``: the dynamics terms the compiled law takes
_Terms: TypeAlias = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]

#: the simulation caches on an instance, bound to its form and rebuilt after unpickling
_CACHES = ("_law", "_last_det", "control_unchecked", "_sampled_fast", "_field")

_A = TypeVar("_A", bound="EngineAdapter")


if TYPE_CHECKING:
    from control import NonlinearIOSystem

    class _Host(PidPbcLike, Protocol):
        """What the mixin reads of the controller it is part of (:class:`~pidpbc_pin.PIDPBC`):
        a :class:`PidPbcLike` and the private members below."""

        _m: int
        _s: int
        _n: int
        _det_floor: float

        def y_d(self, q: ArrayLike, v: ArrayLike) -> FloatArray: ...
        def _raise_singular(self, q: np.ndarray, detK: float) -> None: ...
        def _z1_shift(self, new: PidPbcLike) -> FloatArray: ...
        def _torque_exact(
            self, q: np.ndarray, v: np.ndarray, z1: np.ndarray
        ) -> tuple[np.ndarray, float, np.ndarray]: ...

else:
    _Host = object
    NonlinearIOSystem = lazy_type("control", "NonlinearIOSystem")


class SampledTick(_Host):
    """The law as the engine evaluates it, :meth:`evaluate`, and the sampled-data tick of
    :class:`~pidpbc_pin.PIDPBC` (``simulate(..., control_period=T)`` and
    :class:`~pidpbc_pin.DiscretePIDPBC`): Tustin's rule on z1 and z2, the torque held over
    the period. The base of :class:`EngineAdapter`."""

    #: how the integrator enters the law in simulations: ``"integrator"`` (z1 integrated,
    #: eq. (11) [pidcon1]) or ``"static"`` (z1 of eq. (24) [z11] from q); see :meth:`with_form`.
    form: str = "integrator"

    def evaluate(
        self, q: ArrayLike, v: ArrayLike, z1: ArrayLike, z2: ArrayLike | None = None
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """(tau, y_d, det K) in one pass over the dynamics: what a simulator needs each step.

        The exact derivative (eq. (14) [bark]) raises :class:`~pidpbc_pin.GainError` where
        K(q_u) is singular (:meth:`check_det`); det K is ``nan`` for the filtered derivative
        (eq. (17) [appdif], :func:`pidpbc_pin.law.filtered`; no K to invert), which needs z2.
        """
        robot, m = self.robot, self._m
        q = robot.check_vector(q)
        v = robot.check_vector(v, "v")
        z1 = robot.check_vector(z1 if type(z1) is np.ndarray else np.atleast_1d(z1), "z1", m)
        if self.derivative == "exact":
            tau, detK, yd = self._torque_exact(q, v, z1)
            self.check_det(q, detK)
            return tau, yd, float(detK)
        if z2 is None:
            raise ConfigurationError("derivative='filtered' needs the filter state z2")
        z2 = robot.check_vector(np.atleast_1d(z2), "z2", m)
        Mu, _, gp, spring = robot.pinocchio_terms(q, v)
        law.load()
        tau, yd = law.filtered(Mu, gp, spring, v, z1, z2, self.law_parameters)
        return tau, yd, float("nan")

    @property
    def plain_evaluate(self) -> bool:
        """True where :meth:`evaluate` is PIDPBC's own (the compiled law of
        :mod:`pidpbc_pin.law`), False for a subclass that overrides it: the compiled paths
        then step aside, and the diagnostics evaluate the law sample by sample through
        :meth:`control`."""
        return type(self).evaluate is SampledTick.evaluate

    @property
    def _compiled(self) -> bool:
        """The compiled law of :mod:`pidpbc_pin.law` serves the engine: the integrator form
        of the exact derivative, with PIDPBC's own :meth:`evaluate`."""
        return self.form == "integrator" and self.derivative == "exact" and self.plain_evaluate

    @property
    def _pinocchio_only(self) -> bool:
        """The compiled law takes Pinocchio's terms as they are: no springs, nq = nv."""
        return not (self.robot.has_continuous_joints or self.robot.has_springs)

    def _parts(self, q: ArrayLike, xi: FloatArray) -> tuple[FloatArray, FloatArray | None]:
        """(z1, z2) of xi: z1 integrated or eq. (24) [z11] at q; z2 of the filtered derivative."""
        m, integrator = self._m, self.form == "integrator"
        z1 = xi[:m] if integrator else self.initial_integrator(q)
        return z1, ((xi[m:] if integrator else xi) if self.derivative == "filtered" else None)

    @staticmethod
    def tustin(z: np.ndarray, y_prev: np.ndarray, y: np.ndarray, period: float) -> np.ndarray:
        """Tustin's (trapezoidal) rule for :math:`\\dot z_1 = y_d` (eq. (11) [pidcon1]) over one
        control period T [s]:

        .. math::

            z_{1,k} = z_{1,k-1} + \\tfrac T2 (y_{d,k-1} + y_{d,k}).

        The one update of the integrator behind :meth:`sampled_update` and
        :class:`~pidpbc_pin.discrete.DiscretePIDPBC` (the paper's integrator and the applied
        one of its anti-windup); the compiled tick of the fast path
        (:func:`pidpbc_pin.law.tick`) does the same arithmetic. Returns a new array.
        """
        return z + 0.5 * period * (y_prev + y)

    def sampled_update(
        self, q: ArrayLike, v: ArrayLike, xi: ArrayLike, period: float, memory: FloatArray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A tick of the sampled-data PID: Tustin's rule on the integrator and the filter.

        .. math::

            z_{1,k} = z_{1,k-1} + \\tfrac T2 (y_{d,k-1} + y_{d,k}), \\qquad
            z_{2,k} = \\frac{(1 - a) z_{2,k-1} + a (y_{d,k-1} + y_{d,k})}{1 + a},
            \\ a = \\tfrac{bT}2,

        (the static form takes z1 of eq. (24) [z11] at the measured q); ``memory`` is
        :math:`y_{d,k-1}` (``None`` at the first tick). Returns (tau_k, xi_k, y_{d,k}).
        """
        m, T = self._m, float(period)
        xi = np.asarray(xi, dtype=float)
        fast = self._sampled_fast
        if fast is not None:  # the compiled tick (integrator form, exact derivative)
            robot = self.robot
            z_prev = robot.check_vector(np.ascontiguousarray(xi[:m]), "xi", m)
            if memory is not None:  # the compiled tick takes a float64 vector
                memory = np.ascontiguousarray(memory, dtype=float)
            return fast(robot.check_vector(q), robot.check_vector(v, "v"), z_prev, T, memory)
        integrator, filtered = self.form == "integrator", self.derivative == "filtered"
        z1, z2 = self._parts(q, xi)
        # y_{d,k} does not depend on (z1, z2): the law at the previous state gives it
        tau, y_k, detK = self.evaluate(q, v, z1, z2)
        if memory is not None and (integrator or filtered):
            if integrator:
                z1 = self.tustin(z1, memory, y_k, T)
            if z2 is not None:
                a = 0.5 * self.filter_b * T
                z2 = ((1 - a) * z2 + a * (memory + y_k)) / (1 + a)
            tau, _, detK = self.evaluate(q, v, z1, z2)
        self._last_det = (np.array(q, dtype=float), float(detK))  # for stop_margin
        kept = [z for z, on in ((z1, integrator), (z2, filtered)) if on and z is not None]
        return tau, (np.concatenate(kept) if kept else np.zeros(0)), y_k

    def sampled_update_unchecked(
        self,
        q: np.ndarray,
        v: np.ndarray,
        xi: np.ndarray,
        period: float,
        memory: FloatArray | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`sampled_update` for arguments the engine guarantees (finite float64
        vectors of the right sizes): the hot path of a sampled-data run."""
        fast = self._sampled_fast
        if fast is None:
            return self.sampled_update(q, v, xi, period, memory)
        return fast(q, v, xi, float(period), memory)

    @functools.cached_property
    def _sampled_fast(self) -> Tick | None:
        """A tick of the exact-derivative integrator form from one pass over the dynamics
        (``pin.crba``, Coriolis, gravity) and one compiled call (:func:`pidpbc_pin.law.tick`):
        the compiled torque at the first tick, then the compiled tick (the kernel at
        z_{k-1} for y_k, independent of z1, :meth:`tustin`, the kernel at z_k). ``None``
        where that path does not apply (springs, nq != nv, a subclass overriding
        :meth:`evaluate`, static form, filtered derivative). Cached."""
        if not (self._compiled and self._pinocchio_only):
            return None
        law.load()
        kernel, tick, terms = law.torque, law.tick, _pinocchio_calls(self.robot)
        P, floor = self.law_parameters, self._det_floor

        def fast_tick(
            q: np.ndarray, v: np.ndarray, z: np.ndarray, T: float, memory: FloatArray | None
        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            if memory is None:  # the first tick: no update
                tau, detK, y_k = kernel(*terms(q, v), v, z, P)
            else:
                tau, detK, z, y_k = tick(*terms(q, v), v, z, memory, 0.5 * T, P)
            if not (abs(detK) > floor):  # also catches NaN
                self._raise_singular(q, detK)
            self._last_det = (q.copy(), float(detK))  # for stop_margin
            return tau, z, y_k

        return fast_tick


class EngineAdapter(SampledTick):
    """The engine's protocol of :class:`~pidpbc_pin.PIDPBC` (see the module's docstring)."""

    #: name of the stop condition of :meth:`stop_margin` (the engine's ``Trajectory.status``).
    stop_name = "det K(q_u)"
    stop_reason = "the control law (eq. (14) [bark]) becomes singular (A5 fails along the motion)"

    def __getstate__(self) -> dict[str, object]:
        # the simulation caches (a closure, the last det K) are rebuilt after unpickling;
        # pickling drops NumPy's read-only flag, so the read-only arrays are named
        state = {k: v for k, v in self.__dict__.items() if k not in _CACHES}
        frozen = [
            k for k, v in state.items() if isinstance(v, np.ndarray) and not v.flags.writeable
        ]
        return {**state, "_read_only": tuple(frozen)}

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Unpickling (e.g. in the workers of :func:`~pidpbc_pin.simulate_many`): the
        attributes as sent (the robot rebuilds its own buffers, see ``Robot.__setstate__``),
        so that the copy computes the same torques bit for bit without re-running the
        constructor's assumption checks; the arrays that were read-only stay read-only."""
        frozen = state.pop("_read_only", ())
        self.__dict__.update(state)
        for name in frozen:
            state[name].setflags(write=False)

    def with_form(self: _A, form: str) -> _A:
        """The same law with z1 integrated (``"integrator"``) or from eq. (24) [z11]
        (``"static"``)."""
        if form not in ("integrator", "static"):
            raise ConfigurationError(f"form must be 'integrator' or 'static', got {form!r}")
        new = copy.copy(self)
        for key in _CACHES:  # the caches are bound to the form
            new.__dict__.pop(key, None)
        new.form = form
        return new

    @property
    def stop_status(self) -> str | None:
        """``"singular_gain"``; ``None`` for the filtered derivative, which inverts no K."""
        return None if self.derivative == "filtered" else "singular_gain"

    @property
    def state_size(self) -> int:
        """Size of xi: (z1[, z2]) in the integrator form, () or (z2) in the static form."""
        return self._m * ((self.form == "integrator") + (self.derivative == "filtered"))

    def initial_state(
        self,
        q0: ArrayLike,
        v0: ArrayLike,
        *,
        z1: ArrayLike | None = None,
        z2: ArrayLike | None = None,
    ) -> FloatArray:
        """xi(0): z1(0) of eq. (26) [z10] (or ``z1``) and z2(0) = y_d(0) (or ``z2``) as they
        apply."""
        if z1 is not None and self.form == "static":
            raise ConfigurationError(
                "z1_0 cannot be given with form='static': the static form sets z1 from q "
                "(eq. (24) [z11])"
            )
        if z2 is not None and self.derivative == "exact":
            raise ConfigurationError("z2_0 is given but the controller uses derivative='exact'")
        robot, m = self.robot, self._m
        parts = [np.zeros(0)]
        if self.form == "integrator":
            z1_0 = self.initial_integrator(q0) if z1 is None else np.atleast_1d(z1)
            parts.append(robot.check_vector(z1_0, "z1_0", m))
        if self.derivative == "filtered":  # the filtered derivative has a filter state
            z2_0 = self.y_d(q0, v0) if z2 is None else np.atleast_1d(z2)
            parts.append(robot.check_vector(z2_0, "z2_0", m))
        return np.concatenate(parts)

    def initial_filter_state(self, q0: ArrayLike, v0: ArrayLike) -> FloatArray | None:
        """z2(0) = y_d(0) for the filtered derivative (the estimate starts at 0); else None."""
        return self.y_d(q0, v0) if self.derivative == "filtered" else None

    def control(self, q: ArrayLike, v: ArrayLike, xi: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(tau, dxi/dt) of the protocol: tau of :meth:`evaluate`, dz1/dt = y_d (eq.
        (11) [pidcon1]), dz2/dt = b (y_d - z2) (eq. (17) [appdif])."""
        if self._compiled:
            robot = self.robot
            return self.control_unchecked(
                robot.check_vector(q),
                robot.check_vector(v, "v"),
                robot.check_vector(xi, "xi", self._m),
            )
        # evaluate checks what _parts slices out of xi
        z1, z2 = self._parts(q, np.asarray(xi, dtype=float))
        tau, yd, _ = self.evaluate(q, v, z1, z2)
        rates = [yd] if self.form == "integrator" else []
        if z2 is not None:
            rates.append(self.filter_b * (yd - z2))
        return tau, (np.concatenate(rates) if rates else np.zeros(0))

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

    def model_field(self) -> Field | None:
        """The closed loop on the controller's own model as one compiled pass (cached):
        ``field(x) -> (dx/dt, ok)`` for x = (q, qdot, z1) (2n + m,) in the paper's order,

        .. math::

            \\dot x = (\\dot q,\\; M^{-1}(G\\tau - C\\dot q - \\nabla V),\\; y_d),

        with tau and y_d of eq. (14) [bark] and eq. (13) [yd1] from one call each of
        ``pin.crba``, ``pin.computeCoriolisMatrix`` and ``pin.computeGeneralizedGravity``
        (:func:`pidpbc_pin.law.field`); the acceleration solves with the M the law already holds
        (:func:`pidpbc_pin.law.acceleration`), so no ``pin.aba``. ``ok`` is ``False`` where det
        K(q_u) is not above :data:`SINGULAR_GAIN_TOLERANCE` |k_e|^m or an entry is not finite (the
        engine then redoes the evaluation on its checked path, which names the cause).
        Unchecked: x must be a float64 vector of that size (a non-finite one gives ``ok``
        false). Like the robot's Pinocchio data, the field serves one thread at a time.
        ``field.many(X) -> (dX/dt, ok)`` is the same at the rows of X (B, 2n + m): the
        values of ``field`` row after row (:func:`pidpbc_pin.law.field_many`, the same
        compiled steps), at less cost a row (the engine's dense output takes it).

        ``None`` where it does not apply: springs or nq != nv, the static form,
        the filtered derivative, or a subclass overriding :meth:`evaluate`.
        """
        return self._field

    def _make_law(self) -> Law:
        """The closure behind :meth:`EngineAdapter.control_unchecked`: the compiled torque
        (:func:`pidpbc_pin.law.torque`) with det K checked and kept for the stop condition, or
        ``control`` itself where the compiled law does not serve."""
        if not self._compiled:
            return self.control
        law.load()
        # (q, v) -> (M upper triangle, C, gravity, spring force) for the compiled law
        terms = _pinocchio_calls(self.robot) if self._pinocchio_only else self.robot.pinocchio_terms
        kernel, P, floor = law.torque, self.law_parameters, self._det_floor

        def fast_law(q: np.ndarray, v: np.ndarray, xi: np.ndarray) -> tuple[FloatArray, FloatArray]:
            tau, detK, yd = kernel(*terms(q, v), v, xi, P)
            if not (abs(detK) > floor):  # also catches NaN
                self._raise_singular(q, detK)
            self._last_det = (q.copy(), detK)
            return tau, yd

        return fast_law

    @functools.cached_property
    def _field(self) -> Field | None:
        """The closure of :meth:`EngineAdapter.model_field` (:func:`pidpbc_pin._kernels.
        pinocchio_field` over :func:`pidpbc_pin.law.field`), ``None`` where it does not apply."""
        if not (self._compiled and self._pinocchio_only):
            return None
        n, pack = self._n, self.law_parameters.copy()  # its own tail for (q, det K)
        at = len(pack) - n - 1
        # where the kernel leaves (q, det K) of its last call, for stop_margin
        last = (pack[at : at + n], pack[at + n :].reshape(()))
        note = (self.__dict__, "_last_det", last)
        law.load()
        return _kernels.pinocchio_field(self.robot, law.field, pack, note, law.field_many)

    @property
    def plain_sampled_update(self) -> bool:
        """True where the sampled-data tick (:meth:`evaluate`, :meth:`sampled_update`,
        :meth:`sampled_update_unchecked`) is PIDPBC's own: the stepper then reuses the tick's
        Pinocchio terms for its clamp."""
        return all(
            getattr(type(self), name) is getattr(EngineAdapter, name)
            for name in ("evaluate", "sampled_update", "sampled_update_unchecked")
        )

    def stop_margin(self, q: ArrayLike, v: ArrayLike, xi: ArrayLike) -> float:
        """det K(q_u) (the engine stops where it falls, relative to its initial value).

        An adaptive integrator asks for it at the end point of each step, where the last
        :meth:`control` call already computed det K: that value is reused.
        """
        last = self.__dict__.get("_last_det")
        if last is not None and type(q) is np.ndarray and bool((last[0] == q).all()):
            return float(last[1])
        fast = self._stop_margin_from_law(q, v, xi)
        return self.det_gain(q) if fast is None else fast

    def _stop_margin_from_law(self, q: ArrayLike, v: ArrayLike, xi: ArrayLike) -> float | None:
        """det K(q_u) as the simulation's own control law computes it (one kernel call, about
        a tenth of :meth:`det_gain`), where that law is built and the arguments are what it
        takes; ``None`` otherwise, or where K(q_u) is singular (the law raises there).

        The engine asks for it inside a step, where the stop event is located (Brent's method
        on the dense output): the same det K as at the ends of the steps, at less cost.
        """
        law = self.__dict__.get("_law")
        m, n = self._m, self.robot.n
        if (
            law is None
            or law == self.control
            or not all(
                type(a) is np.ndarray and a.dtype == np.float64 and a.shape == (k,)
                for a, k in ((q, n), (v, n), (xi, m))
            )
        ):
            return None
        try:
            law(q, v, xi)  # the compiled law keeps (q, det K) in _last_det
        except GainError:
            return None
        return float(self._last_det[1])

    def state_jump(self: _A, new: _A, xi: ArrayLike) -> FloatArray:
        """xi right after switching to ``new`` (another set point): z1 jumps by
        :meth:`~pidpbc_pin.PIDPBC.integrator_jump` in the integrator form; z2 and the static
        form do not jump."""
        out: FloatArray = np.array(xi, dtype=float)
        if self.form == "integrator":
            out[: self._m] += self._z1_shift(new)
        return out

    def dissipation_rate(
        self, q: ArrayLike, v: ArrayLike, xi: ArrayLike, xi_dot: ArrayLike | None
    ) -> float:
        """|y_d|^2_{K_P}, the rate of decrease of U along the closed loop (eq. (29) [dotu])."""
        if xi_dot is not None and self.form == "integrator":
            yd = np.asarray(xi_dot)[: self._m]
        else:
            yd = self.y_d(q, v)
        return float(yd @ self.KP @ yd)

    def auxiliary_states(self, sampled: bool) -> int:
        """How many auxiliary states the engine integrates for :meth:`diagnostics`: V_N(q_u)
        (m,) on the continuous static form (which evaluates eq. (24) [z11] anyway); none on the
        continuous integrator form, where z1 itself integrates y_d and V_N follows from it,
        nor with sampled data, where one quadrature per recorded sample is cheaper than one
        more state in every step."""
        return self._m if (self.form == "static" and not sampled) else 0

    def auxiliary_initial(self, q0: ArrayLike, v0: ArrayLike) -> FloatArray:
        """V_N(q_u(0)) (one quadrature, :meth:`Robot.coupling_potential`)."""
        return self.robot.coupling_potential(np.asarray(q0, dtype=float)[: self._s])

    def auxiliary_rate(
        self, q: FloatArray, v: FloatArray, xi: FloatArray, xi_dot: FloatArray | None
    ) -> FloatArray:
        """dV_N/dt = m_aa^-1 m_au(q_u) qdot_u (eq. (22) [dotvn]), at the true state.

        In the continuous integrator form it is read off dz1/dt = y_d:
        :math:`(y_d - k_a \\dot q_a)/(k_a - k_u)`, no extra Pinocchio call.
        """
        s, g = self._s, self.gains
        if xi_dot is not None and self.form == "integrator":
            return (xi_dot[: self._m] - g.ka * v[s:]) * (1.0 / (g.ka - g.ku))
        return self.robot.coupling_matrix(q) @ v[:s]

    def diagnostics(
        self,
        q: FloatArray,
        v: FloatArray,
        xi: FloatArray,
        tau: FloatArray,
        aux: FloatArray | None = None,
        period: float = 0.0,
    ) -> dict[str, FloatArray | None]:
        """The signals recorded for each sample (rows): z1, z2, u, y_d, K, det_K, H_d, U.

        One ``pin.crba``, one ``pin.computeGeneralizedGravity`` and one or two
        ``pin.computePotentialEnergy`` a sample; the rest vectorised over the samples.
        ``aux`` is V_N(q_u) integrated along the motion (:meth:`auxiliary_rate`); without it
        V_N follows from the integrated z1 (continuous integrator form, ``period`` = 0) or
        is computed by quadrature per sample (sampled data: Tustin's z1 is not exact). z1 is
        the integrator of xi (integrator form) or eq. (24) [z11] at q (static form); H_d is eq.
        (33) [tilhd] with eq. (34) [vdph], U eq. (28) [u]
        (the same formulas as :meth:`lyapunov` and :meth:`storage`, which the tests compare).
        """
        return pidpbc_diagnostics(self, q, v, xi, tau, aux, period)

    def signal_batch(
        self,
        q: np.ndarray,
        v: np.ndarray,
        xi: np.ndarray,
        aux: np.ndarray | None = None,
        period: float = 0.0,
    ) -> SignalBatch:
        """The recorded signals at the samples (rows) of one constant-set-point segment, each
        evaluated on request from one pass of Pinocchio calls a sample: ``torque()`` (the law
        of :meth:`control`), ``acceleration(force)`` of the model and ``values(names, tau)``
        (the fields of :meth:`diagnostics`); see :class:`pidpbc_pin._diagnostics.SignalBatch`.
        """
        return SignalBatch(self, q, v, xi, aux, period)

    def controller_rates(
        self, q: ArrayLike, v: ArrayLike, z1: ArrayLike, z2: ArrayLike | None = None
    ) -> tuple[FloatArray, FloatArray | None]:
        """(dz1/dt, dz2/dt): dz1/dt = y_d (eq. (11) [pidcon1]), dz2/dt = b (y_d - z2) (eq. (17)
        [appdif])."""
        yd = self.y_d(q, v)
        if self.derivative == "filtered":
            if z2 is None:
                raise ConfigurationError("derivative='filtered' needs the filter state z2")
            return yd, self.filter_b * (yd - np.asarray(z2, dtype=float))
        return yd, None

    def to_iosystem(self, name: str | None = None) -> NonlinearIOSystem:
        """The law as a ``control.NonlinearIOSystem``
        (:func:`pidpbc_pin.iosys.controller_iosystem`): inputs ``q_<joint>``, ``v_<joint>``;
        states ``z1_<joint>`` (eq. (11) [pidcon1]; and ``z2_<joint>`` of eq. (17) [appdif]
        for the filtered derivative); outputs ``tau_<joint>``."""
        groups = (("z1", self.form == "integrator"), ("z2", self.derivative == "filtered"))
        return controller_iosystem(self, states=[g for g, on in groups if on], name=name)


# ---------------------------------------------------------------------------- the closures
def _pinocchio_calls(robot: Robot) -> Callable[[np.ndarray, np.ndarray], _Terms]:
    """(q, v) -> (M upper triangle, C, gravity, zero spring force) from one call each of
    ``pin.crba``, ``pin.computeCoriolisMatrix`` and ``pin.computeGeneralizedGravity`` on the
    robot's data, every lookup done once (q, v in the paper's order, mapped to Pinocchio's;
    no springs, nq = nv)."""
    model, data, inv = robot.model, robot.data, robot.tangent_index
    crba, coriolis, gravity = pin.crba, pin.computeCoriolisMatrix, pin.computeGeneralizedGravity
    zero = np.zeros(robot.n)

    def terms(q: np.ndarray, v: np.ndarray) -> _Terms:
        qp, vp = (q, v) if inv is None else (q[inv], v[inv])
        return crba(model, data, qp), coriolis(model, data, qp, vp), gravity(model, data, qp), zero

    return terms
