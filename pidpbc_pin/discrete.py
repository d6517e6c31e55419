"""The PID-PBC as a stateful stepper for a real control loop of period dt.

``stepper = ctrl.discrete(dt)`` returns a :class:`DiscretePIDPBC`. A robot loop measures
(q, qdot) at each tick :math:`t_k = k\\,dt`, calls ``tau = stepper.step(q, v)`` and holds tau
until the next tick (zero-order hold). Each tick does what the engine's sampled-data mode
(``simulate(..., control_period=dt)``) does at its ticks, on the same inputs, through the
same code (:meth:`PIDPBC.sampled_update <pidpbc_pin.controller.PIDPBC.sampled_update>`):

.. math::

    y_{d,k} = k_a \\dot q_{a,k} + (k_a - k_u)\\, m_{aa}^{-1} m_{au}(q_{u,k})\\, \\dot q_{u,k}
    \\quad\\text{(eq. (13) [yd1])},

    z_{1,k} = z_{1,k-1} + \\tfrac{dt}{2}\\,(y_{d,k-1} + y_{d,k})
    \\quad\\text{(Tustin rule for } \\dot z_1 = y_d\\text{, eq. (11) [pidcon1])},

    K(q_{u,k})\\, u_k = -K_P y_{d,k} - K_I z_{1,k} - S(q_k, \\dot q_k), \\qquad
    \\tau_k = u_k + \\nabla V_a(q_{a,k})
    \\quad\\text{(eqs. (14) [bark], (15) [bark0], (16) [bfS], (4) [utau])},

with :math:`z_{1,0}` of eq. (26) [z10] (``ctrl.initial_integrator(q_0)``) and no update at the first
tick. With ``derivative="filtered"`` the filter of eq. (17) [appdif] is updated by its Tustin
discretisation, :math:`z_{2,k} = [(1 - a) z_{2,k-1} + a (y_{d,k-1} + y_{d,k})]/(1 + a)`,
:math:`a = b\\,dt/2`. A set-point change (:meth:`DiscretePIDPBC.set_q_star`) makes z1 jump by
``ctrl.integrator_jump`` at once; the torque changes at the next tick.

**Its own Pinocchio data.** The stepper holds a private copy of the controller whose robot has
its own ``pin.Data`` (a copy of the robot's), so steppers may run in different threads at the
same time as each other and as the robot's own methods; a stepper pickles, so it can be sent
to another process.

**Saturation and anti-windup.** With ``torque_limits`` the torque is clipped to
[lower, upper]. The PID-PBC's integrator is special: along the loop
:math:`z_1 - k_a q_a - (k_a - k_u) V_N(q_u)` is constant (eq. (24) [z11]), so z1 does not
accumulate an error while the actuator saturates the way a classic PI integrator does; but
its constant fixes the equilibrium (eq. (26) [z10]), so any scheme that alters z1 for good would
make the loop regulate to another point. The anti-windup here is therefore **conditional
integration with resynchronisation** (``anti_windup="conditional"``, the default):

- the integrator of the paper, :math:`z_1^{\\rm PID}`, is always updated by the Tustin rule;
- if the torque it gives is within the limits, it is used as it is (the unsaturated law);
- otherwise the applied integrator :math:`z_1` is integrated only if that does not drive a
  saturated torque further out of its limits (it is frozen otherwise: clamping), and the
  clipped torque is applied;
- once the torque of :math:`z_1^{\\rm PID}` is back within the limits, :math:`z_1` equals it
  again, so the equilibrium q* is kept exactly.

Back-calculation was not chosen: it feeds :math:`\\tau_{sat} - \\tau` back through a fixed
tracking gain, but the map from z1 to tau, :math:`-K(q_u)^{-1} K_I`, changes sign with the
gains (the Sec. 6.2 gains give :math:`K < 0 < k_e`), so a fixed gain can wind up instead of
down; clamping needs no gain, only the torques the law computes. ``anti_windup=None`` clips
the torque and leaves z1 to the paper's integrator.
"""

from __future__ import annotations

import copy

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from . import law, validation
from ._pidpbc_like import PidPbcLike
from .errors import ConfigurationError
from .protocols import TorqueLimits
from .robot import Robot

__all__ = ["ANTI_WINDUP", "DT_RANGE", "DiscretePIDPBC"]

#: Values of the ``anti_windup`` argument.
ANTI_WINDUP = ("conditional", None)

#: Smallest and largest control period accepted [s].
DT_RANGE = (1e-6, 10.0)


def _private_controller(ctrl: PidPbcLike) -> PidPbcLike:
    """A shallow copy of ``ctrl`` in the integrator form (the stepper integrates z1 whatever
    the form of ``ctrl``), without its evaluation caches, whose robot has private copies of
    every ``pin.Data``."""
    robot = copy.copy(ctrl.robot)
    for name, value in list(vars(robot).items()):
        if isinstance(value, pin.Data):
            setattr(robot, name, value.copy())
    clone = ctrl.with_form("integrator")  # a copy; the caches, bound to ctrl's data, dropped
    clone.robot = robot
    return clone


def _limits(torque_limits: TorqueLimits, robot: Robot) -> tuple[np.ndarray, np.ndarray] | None:
    """(lower, upper), each (m,), from None, "urdf", a bound b (+-b) or a pair (lower, upper)."""
    if torque_limits is None:
        return None
    m = robot.m
    what = (
        f"torque_limits must be None, 'urdf', a positive bound b (scalar or ({m},)) meaning "
        f"[-b, b], or a pair (lower, upper) of ({m},) arrays [N] or [N m]"
    )
    if isinstance(torque_limits, str) and torque_limits == "urdf":
        effort = np.asarray(robot.effort_limits, dtype=float)[robot.s :]
        bad = [j for j, e in zip(robot.actuated_joints, effort, strict=True) if not 0 < e < np.inf]
        if bad:
            raise ConfigurationError(
                "torque_limits='urdf' needs a finite positive <limit effort> on every actuated "
                f"joint; missing or zero on {', '.join(map(repr, bad))} (efforts "
                f"{effort.tolist()})"
            )
        torque_limits = effort
    if isinstance(torque_limits, (str, bytes, bool, np.bool_)):
        raise ConfigurationError(f"{what}; got {type(torque_limits).__name__} {torque_limits!r}")
    try:
        arr = np.asarray(torque_limits, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ConfigurationError(f"{what}; got {torque_limits!r}") from exc
    if arr.ndim == 0 or arr.shape == (m,):
        pair = np.outer([-1.0, 1.0], np.broadcast_to(arr, (m,)))  # (-b, b)
    elif arr.shape == (2, m) or (arr.shape == (2,) and m == 1):
        pair = arr.reshape(2, m).copy()
    else:
        raise ConfigurationError(f"{what}; got shape {arr.shape}")
    pair.setflags(write=False)
    lo, hi = pair  # read-only views
    if not np.all(lo < hi):  # also catches NaN
        raise ConfigurationError(f"{what}, with lower < upper and no NaN; got {torque_limits!r}")
    if not (np.all(lo <= 0.0) and np.all(hi >= 0.0)):
        raise ConfigurationError(
            f"torque_limits must contain tau = 0 (lower <= 0 <= upper); got lower = {lo}, "
            f"upper = {hi}"
        )
    return lo, hi


class DiscretePIDPBC:
    """Stateful sampled-data PID-PBC of Romero et al. 2018: ``tau = step(q, v)`` each tick.

    Args:
        controller: a :class:`~pidpbc_pin.controller.PIDPBC` (its set point is the first).
        dt: control period [s], in ``DT_RANGE``.
        torque_limits: None, ``"urdf"`` (the URDF's ``<limit effort>`` of the actuated
            joints, ``robot.effort_limits``), a bound b (scalar or (m,)) meaning [-b, b], or
            a pair (lower, upper) of (m,) arrays [N] or [N m].
        anti_windup: ``"conditional"`` (clamping with resynchronisation, see the module) or
            None (the torque is clipped, z1 is the paper's integrator).

    The state is reset by :meth:`reset`; a stepper never reset takes the (q, v) of its first
    :meth:`step` as the initial state (the engine's z1(0) from q0, z2(0) from (q0, v0)).

    Attributes:
        controller: the (private copy of the) controller of the set point in force.
        torque_limits: (lower, upper), (m,) each [N] or [N m], or None.
        dt: the period [s].
        ticks: number of steps since the last reset.
        saturated: whether the last torque was clipped.
        frozen: whether the last step held the applied integrator (anti-windup acting).
    """

    def __init__(
        self,
        controller: PidPbcLike,
        dt: float,
        *,
        torque_limits: TorqueLimits = None,
        anti_windup: str | None = "conditional",
    ) -> None:
        if not isinstance(controller, PidPbcLike):
            raise ConfigurationError(
                f"controller must be a pidpbc_pin.PIDPBC, got {type(controller).__name__}"
            )
        dt = validation.positive("dt", dt, unit="[s]")
        if not DT_RANGE[0] <= dt <= DT_RANGE[1]:
            raise ConfigurationError(
                f"dt = {dt:g} s is outside the accepted range [{DT_RANGE[0]:g}, {DT_RANGE[1]:g}] s"
            )
        if anti_windup not in ANTI_WINDUP or isinstance(anti_windup, bool):
            raise ConfigurationError(
                f"anti_windup must be 'conditional' or None, got {anti_windup!r}"
            )
        self.dt, self.anti_windup = dt, anti_windup
        self.controller = _private_controller(controller)
        robot = self.controller.robot
        self._n, self._m = robot.n, robot.m
        self.torque_limits = _limits(torque_limits, robot)
        self._fast = self.controller.derivative == "exact"
        law.load()
        # PIDPBC's own tick (exact derivative, integrator form) runs crba, Coriolis and gravity
        # at the tick's state on the private data: the clamp reads them back, no second pass
        self._reuse_terms = self._fast and self.controller.plain_sampled_update
        self._started = False
        self.ticks = 0
        self.saturated = self.frozen = False
        # the applied integrator and the paper's; the same array while they agree (never
        # written in place: each tick makes new ones)
        self._z1 = self._z1_pid = np.zeros(self._m)
        self._z2: np.ndarray | None = None
        self._y_prev: np.ndarray | None = None

    # ------------------------------------------------------------------ state
    def __repr__(self) -> str:
        lim = "none" if self.torque_limits is None else "[{}, {}]".format(*self.torque_limits)
        return (
            f"DiscretePIDPBC({self.controller!r}, dt={self.dt:g}, torque_limits={lim}, "
            f"anti_windup={self.anti_windup!r}, ticks={self.ticks})"
        )

    @property
    def q_star(self) -> np.ndarray:
        """The set point in force (n,)."""
        return self.controller.q_star

    @property
    def z1(self) -> np.ndarray:
        """The applied integrator state (m,) (a copy)."""
        return self._z1.copy()

    @property
    def z1_pid(self) -> np.ndarray:
        """The paper's integrator (m,): equals :attr:`z1` unless anti-windup holds it."""
        return self._z1_pid.copy()

    @property
    def z2(self) -> np.ndarray | None:
        """The filter state (m,) of eq. (17) [appdif], or None for the exact derivative."""
        return None if self._z2 is None else self._z2.copy()

    def reset(
        self,
        q0: ArrayLike,
        v0: ArrayLike | None = None,
        *,
        z1: ArrayLike | None = None,
        z2: ArrayLike | None = None,
    ) -> None:
        """Start again from (q0, v0): z1 = ``initial_integrator(q0)`` (eq. (26) [z10]) unless given,
        z2 = ``initial_filter_state(q0, v0)`` (filtered derivative) unless given.

        Args:
            q0: configuration (n,) [m]/[rad]; v0: velocity (n,), default zero.
            z1, z2: explicit initial states (m,) instead of the defaults.
        """
        c, robot = self.controller, self.controller.robot
        q0 = validation.state_vector(robot, q0, "q0")
        v0 = np.zeros(self._n) if v0 is None else validation.state_vector(robot, v0, "v0")
        if z2 is not None and c.derivative != "filtered":
            raise ConfigurationError("z2 is only for derivative='filtered'")

        def given(z: ArrayLike, what: str) -> np.ndarray:
            return validation.state_vector(robot, [z] if _numeric(z) else z, what, self._m)

        z1v = np.asarray(c.initial_integrator(q0), dtype=float) if z1 is None else given(z1, "z1")
        self._z1 = self._z1_pid = z1v.copy()
        self._z2 = c.initial_filter_state(q0, v0) if z2 is None else given(z2, "z2")
        self._y_prev = None
        self._started = True
        self.ticks = 0
        self.saturated = self.frozen = False

    def set_q_star(self, q_star: ArrayLike) -> np.ndarray:
        """Change the set point now: z1 jumps by ``integrator_jump`` (returned, (m,)).

        The new set point is validated (Prop. 2) as :meth:`PIDPBC.with_setpoint` does; this
        costs milliseconds (a root search and quadratures of V_N), so call it outside the
        time-critical part of a loop tick.
        """
        c = self.controller
        jump = np.asarray(c.integrator_jump(q_star), dtype=float)
        self.controller = c.with_setpoint(q_star)
        synced = self._z1 is self._z1_pid
        self._z1_pid = self._z1_pid + jump
        self._z1 = self._z1_pid if synced else self._z1 + jump
        return jump

    # ------------------------------------------------------------------ one tick
    def step(self, q: ArrayLike, v: ArrayLike) -> np.ndarray:
        """The torque (m,) [N]/[N m] to hold until the next tick, for the measured (q, v).

        Raises:
            ConfigurationError: q or v not n finite numbers (the state is left unchanged).
            GainError: K(q_u) singular at q (A5 fails there; the state is left unchanged).
        """
        check = self.controller.robot.check_vector
        q, v = check(q, "q"), check(v, "v")
        if not self._started:
            self.reset(q, v)
        # the paper's tick is the engine's: the controller's own sampled update
        xi = self._z1_pid if self._z2 is None else np.concatenate([self._z1_pid, self._z2])
        tau, xi, y = self.controller.sampled_update_unchecked(q, v, xi, self.dt, self._y_prev)
        z1_pid = xi[: self._m].copy()
        z2 = None if self._z2 is None else xi[self._m :].copy()
        z1, frozen, saturated = z1_pid, False, False
        if self.torque_limits is not None:
            lo, hi = self.torque_limits
            if np.any(tau < lo) or np.any(tau > hi):
                saturated = True
                # (no integration at the first tick, where z1 = z1_pid)
                if self.anti_windup == "conditional" and self._y_prev is not None:
                    z1, tau, frozen = self._clamp(q, v, self._y_prev, y, z2)
                tau = np.minimum(np.maximum(tau, lo), hi)
        self._z1, self._z1_pid, self._z2, self._y_prev = z1, z1_pid, z2, y
        self.saturated, self.frozen = saturated, frozen
        self.ticks += 1
        return tau

    def _clamp(
        self, q: np.ndarray, v: np.ndarray, y0: np.ndarray, y: np.ndarray, z2: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, bool]:
        """Conditional integration of the applied z1 while the torque of the paper's
        integrator is out of limits, after the first tick (y0: y_d of the previous one):
        (z1, unclipped tau, frozen)."""
        lo, hi = self.torque_limits  # type: ignore[misc]
        c, z0 = self.controller, self._z1
        if self._fast:
            # the tick's arithmetic on the applied integrator, in one compiled call on this
            # tick's terms (pidpbc_pin.law.held_tick): (tau at z0, Tustin's z1_k as in
            # PIDPBC.tustin and law.tick, tau at z1_k); det K is the tick's (q alone). The
            # terms (crba, Coriolis, gravity, springs) are read back from the private
            # pin.Data, where the tick left them (Robot.last_pinocchio_terms), or, behind a
            # subclass's own tick, made by a new pass
            r = c.robot
            terms = r.last_pinocchio_terms(q) if self._reuse_terms else r.pinocchio_terms(q, v)
            tau_old, z1_new, tau_new = law.held_tick(
                *terms, v, z0, y0, 0.5 * self.dt, c.law_parameters
            )
        else:  # the filtered derivative: the law of eq. (17) [appdif] at both values
            z1_new = c.tustin(z0, y0, y, self.dt)
            tau_new = np.asarray(c.evaluate(q, v, z1_new, z2)[0], dtype=float)
            tau_old = np.asarray(c.evaluate(q, v, z0, z2)[0], dtype=float)
        outward = ((tau_new > hi) & (tau_new > tau_old)) | ((tau_new < lo) & (tau_new < tau_old))
        if np.any(outward):
            return self._z1, tau_old, True  # held (an array no tick writes in place)
        return z1_new, tau_new, False


def _numeric(x: object) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)
