"""Every option of :func:`~pidpbc_pin.simulate`, validated once into a frozen :class:`Options`.

Beside the contract's keywords (``ctrl, q0, v0, t_final, setpoints``, ``plant``,
``torque_limits``, ``engine``, ``seed``, ``progress``), ``simulate`` takes three small frozen
groups, each checked field by field when it is made (what needs the robot or ``t_final``
is checked by :func:`make_options`):

- :class:`Solver`: how the run is integrated, when it gives up and what it records;
- :class:`Feedback`: how the controller closes the loop (continuous or sampled, what its
  sensors add, its form and initial state);
- :class:`Physics`: what the plant adds to the rigid-body model (URDF damping, a matched
  disturbance) and whether the URDF joint limits are checked.

The fields keep the names of the keywords they replace (``rtol=1e-6`` became
``solver=Solver(rtol=1e-6)``); those keywords still work for one release behind a
``DeprecationWarning`` (:data:`DEPRECATED`, :func:`resolve`).

Bad input raises :class:`~pidpbc_pin.ConfigurationError` naming the argument, what was given
and what is accepted. Limits that keep a run from hanging on a typo:

- at most :data:`MAX_SAMPLES` (10**7) output samples (``n_out`` or ``len(t_eval)``);
- ``control_period`` and ``max_step`` at least :data:`MIN_PERIOD` (1e-6 s), and at most
  :data:`MAX_TICKS` (10**8) of them in ``t_final``;
- ``t_final`` at most :data:`MAX_T_FINAL` (1e9 s, 32 years): there the spacing of float64
  times is 1.2e-7 s, still below :data:`MIN_PERIOD`, so every step the options allow
  advances the time (at 1e300 s no step below 1e284 s would);
- with a ``control_period`` on the Pinocchio engine, the fixed RK4 steps of the run
  (:math:`\\lceil T/h \\rceil` a tick, :math:`h = \\min(T, \\mathrm{max\\_step},`
  :data:`MAX_FIXED_STEP`)) are known before it starts: more than ``max_steps`` of them is
  refused up front instead of stopping when the budget runs out.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence, Sized
from dataclasses import dataclass
from typing import Any, Protocol, SupportsFloat, cast

import numpy as np
from numpy.typing import ArrayLike

from .. import validation
from ..errors import ConfigurationError, JointLimitWarning, SimulationError
from ..protocols import FloatArray
from ..robot import Robot
from .protocol import Controller, SupportsForms, SupportsSetpoints, check_controller

#: A disturbance ``d(t)`` (m,) [N] or [N m]
_DisturbanceFunction = Callable[[float], ArrayLike]

__all__ = [
    "DEPRECATED",
    "GROUPS",
    "MAX_FIXED_STEP",
    "MAX_SAMPLES",
    "MAX_TICKS",
    "MAX_T_FINAL",
    "METHODS",
    "MIN_PERIOD",
    "Feedback",
    "Options",
    "Physics",
    "Solver",
    "make_options",
    "resolve",
    "set_field",
    "warn_deprecated",
]

#: Largest number of recorded samples.
MAX_SAMPLES = 10**7
#: Smallest control period and max_step [s].
MIN_PERIOD = 1e-6
#: Largest number of control periods (or max_step intervals) in t_final.
MAX_TICKS = 10**8
#: Largest t_final [s]: the float64 spacing there (1.2e-7 s) stays below MIN_PERIOD.
MAX_T_FINAL = 1e9
#: Largest step [s] of the fixed-step integration between ticks (sampled data).
MAX_FIXED_STEP = 1e-3
#: The scipy integrators ``method`` accepts.
METHODS = ("DOP853", "RK45", "RK23", "Radau", "BDF", "LSODA")
#: The physics engines ``engine`` accepts (others register in ``engine.ENGINES``).
ENGINE_NAMES = ("pinocchio", "mujoco")


@dataclass(frozen=True)
class Options:
    """The validated options of one run (see :func:`~pidpbc_pin.simulate` for meanings).

    ``controllers[i]`` regulates from ``bounds[i]`` to ``bounds[i + 1]`` [s]; ``grid`` holds
    the output times; ``xi0`` the controller state at t = 0; ``period`` is 0.0 for the
    continuous controller.
    """

    # Controllers of the protocol; the loop reads their optional members (stop_margin,
    # diagnostics, state_jump...) through the Supports* protocols where it has checked for them
    ctrl: Controller
    controllers: tuple[Controller, ...]
    bounds: tuple[float, ...]
    q0: FloatArray
    v0: FloatArray
    xi0: FloatArray
    t_final: float
    grid: FloatArray
    period: float
    method: str
    rtol: float
    atol: float
    max_step: float
    det_threshold: float
    max_state_norm: float
    max_steps: int | None
    record_dissipation: bool
    progress: Callable[[float, float], None] | None
    plant: Robot
    damping: bool
    disturbance: FloatArray | Callable[[float], ArrayLike] | None
    noise_std: FloatArray | None
    seed: int | None
    torque_limits: FloatArray | None
    engine: str


def fmt(x: ArrayLike) -> str:
    """A vector as text, 6 significant digits."""
    return np.array2string(np.asarray(x), precision=6, separator=", ", max_line_width=200)


def shown(value: object, width: int = 60) -> str:
    """``repr(value)`` cut to ``width`` characters (a 10**400 is 401 digits)."""
    text = repr(value)
    return text if len(text) <= width else f"{text[: width - 5]}...{text[-2:]}"


def number(name: str, value: object, unit: str = "") -> float:
    """A real number (not a bool, not a string) that fits a float64, else ConfigurationError
    naming ``name``."""
    u = f" {unit}" if unit else ""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise ConfigurationError(f"{name} must be a number{u}, got {shown(value)}")
    try:
        return float(cast(SupportsFloat, value))  # anything else raises TypeError
    except OverflowError as exc:
        raise ConfigurationError(
            f"{name} = {shown(value)} overflows a float64 (|x| < 1.8e308){u}"
        ) from exc
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{name} must be a number{u}, got {shown(value)}") from exc


def vector(x: object, size: int, what: str, names: Sequence[str] | None = None) -> FloatArray:
    """A finite float64 vector of length ``size`` (a copy), else ConfigurationError."""
    items = list(x) if isinstance(x, (list, tuple)) else []
    if (
        isinstance(x, (str, bytes))
        or any(isinstance(e, (bool, np.bool_, str, bytes)) for e in items)
        or (isinstance(x, np.ndarray) and x.dtype.kind not in "fiu")
    ):
        raise ConfigurationError(f"{what} must be {size} numbers, got {shown(x)}")
    try:
        arr = np.asarray(x, dtype=float)
    except OverflowError as exc:
        raise ConfigurationError(
            f"{what} must be {size} numbers that fit a float64 (|x| < 1.8e308), got {shown(x)}"
        ) from exc
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{what} must be {size} numbers, got {shown(x)}") from exc
    return validation.vector(what, arr, size, names=names).copy()  # shape, finite entries


def _integer(name: str, value: object, low: int, high: float, accepted: str = "") -> int:
    """An integer (an int, or a float with an integer value) in [low, high]; ``accepted``
    replaces "an integer in [low, high]" in the message."""
    whole = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if isinstance(value, (float, np.floating)):
        whole = math.isfinite(value) and float(value).is_integer()
    if not (whole and low <= int(cast(float, value)) <= high):
        accepted = accepted or f"an integer in [{low}, {high}]"
        raise ConfigurationError(f"{name} must be {accepted}, got {shown(value)}")
    return int(cast(float, value))


#: The conditions :func:`_bounded` checks, by the words of its messages.
_RULES: dict[str, Callable[[float], bool]] = {
    "finite and > 0": lambda x: math.isfinite(x) and x > 0,
    "> 0": lambda x: x > 0,
    "in [0, 1)": lambda x: 0 <= x < 1,
}


def _bounded(name: str, value: object, rule: str, unit: str = "") -> float:
    """A :func:`number` that meets ``_RULES[rule]``, else "``name`` must be ``rule unit``"."""
    val = number(name, value, unit)
    if not _RULES[rule](val):
        raise ConfigurationError(f"{name} must be {f'{rule} {unit}'.strip()}, got {value!r}")
    return val


def _time_options(t_final: object, period: float | None, step: float) -> tuple[float, float]:
    """``t_final`` [s] and the period (0.0: continuous), the groups' ``control_period``
    and ``max_step`` checked against it."""
    tf = _bounded("t_final", t_final, "finite and > 0", "[s]")
    if tf > MAX_T_FINAL:
        raise ConfigurationError(
            f"t_final = {tf:g} s is above the largest horizon {MAX_T_FINAL:g} s: beyond it "
            f"float64 times are spaced more than {MIN_PERIOD:g} s apart, the smallest step "
            "allowed, so the integration could not advance"
        )
    if period is not None and not (math.isfinite(period) and 0 < period <= tf):
        raise ConfigurationError(
            f"control_period must be in (0, t_final = {tf:g}] [s], got {period!r}"
        )
    period = period or 0.0
    for name, h, what in (("control_period", period, "ticks"), ("max_step", step, "steps")):
        if h and math.isfinite(h) and (h < MIN_PERIOD or tf / h > MAX_TICKS):
            raise ConfigurationError(
                f"{name} = {h:g} s is too small: it must be >= {MIN_PERIOD:g} s and give at "
                f"most {MAX_TICKS:.0e} {what} in t_final = {tf:g} s"
            )
    return tf, period


def fixed_steps(t_final: float, period: float, max_step: float) -> int:
    """The fixed RK4 steps of a sampled-data run on the Pinocchio engine (no set points):
    :math:`\\lceil T/h \\rceil` per whole tick and :math:`\\lceil L/h \\rceil` for the
    last interval of length L, :math:`h = \\min(T, \\mathrm{max\\_step},`
    :data:`MAX_FIXED_STEP`); each set-point change adds at most one."""
    h = min(period, max_step, MAX_FIXED_STEP)
    whole = math.floor(t_final / period * (1 + 1e-12))
    rest = max(t_final - whole * period, 0.0)
    per_tick = max(1, math.ceil(period / h - 1e-9))
    return whole * per_tick + (math.ceil(rest / h - 1e-9) if rest > 1e-9 * period else 0)


def _check_fixed_steps(tf: float, period: float, step: float, max_steps: int) -> None:
    """Refuse up front a sampled-data run (``period`` > 0) whose fixed steps exceed
    ``max_steps`` (counted without the set points, so a run that fits is never refused)."""
    needed = fixed_steps(tf, period, step)
    if needed > max_steps:
        h = min(period, step, MAX_FIXED_STEP)
        raise ConfigurationError(
            f"the sampled-data run needs {needed} fixed RK4 steps of h = {h:g} s to reach "
            f"t_final = {tf:g} s (control_period = {period:g} s), above the step budget "
            f"max_steps = {max_steps}: pass a larger max_steps (or None), a shorter t_final "
            "or a larger max_step"
        )


def _grid(t_eval: object, n_out: int, t_final: float) -> FloatArray:
    if t_eval is None:
        return np.linspace(0.0, t_final, n_out)  # n_out checked by the Solver
    bad = ConfigurationError(
        f"t_eval must be None or increasing times [s] in [0, t_final = {t_final:g}], "
        f"got {shown(t_eval)}"
    )
    if isinstance(t_eval, (str, bytes, bool, np.bool_)) or (
        isinstance(t_eval, np.ndarray) and t_eval.dtype.kind not in "fiu"
    ):
        raise bad
    try:
        grid = np.asarray(t_eval, dtype=float).reshape(-1)
    except (TypeError, ValueError, OverflowError) as exc:
        raise bad from exc
    if grid.size > MAX_SAMPLES:
        raise ConfigurationError(f"t_eval has {grid.size} times; at most {MAX_SAMPLES} allowed")
    if not np.all(np.isfinite(grid)):
        raise ConfigurationError("t_eval has non-finite entries")
    if grid.size and (grid.min() < 0 or grid.max() > t_final):
        raise ConfigurationError(
            f"t_eval must lie in [0, t_final = {t_final:g}] s; got [{grid.min():g}, {grid.max():g}]"
        )
    if np.any(np.diff(grid) <= 0):
        raise ConfigurationError("t_eval must be strictly increasing")
    return grid


def _ndim(x: object) -> int:
    """Dimensions of ``x`` as an array; -1 for a ragged nesting."""
    try:
        return int(np.ndim(cast("ArrayLike", x)))  # anything is 0-d at least
    except ValueError:
        return -1


def _schedule(
    ctrl: Controller, setpoints: object, t_final: float
) -> list[tuple[float, FloatArray]]:
    robot = ctrl.robot
    n, m, s = robot.n, robot.m, robot.s
    if isinstance(setpoints, (str, bytes, dict)) or not isinstance(setpoints, Iterable | None):
        raise ConfigurationError(
            "setpoints must be a sequence of pairs (time [s], q_star) or None, got "
            f"{shown(setpoints)}"
        )
    schedule: list[tuple[float, FloatArray]] = []
    for i, item in enumerate(() if setpoints is None else setpoints):
        try:
            t_given, qs = cast("tuple[object, ArrayLike]", item)  # else TypeError, ValueError
            ts = number(f"setpoints[{i}] time", t_given, "[s]")
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(
                f"setpoints[{i}] must be a pair (time [s], q_star), got {shown(item)}"
            ) from exc
        if not (math.isfinite(ts) and 0 < ts < t_final):
            raise ConfigurationError(
                f"setpoints[{i}] time {ts!r} s is not inside (0, t_final = {t_final:g}) s"
            )
        if schedule and ts <= schedule[-1][0]:
            raise ConfigurationError(
                f"setpoints[{i}] time {ts:g} s is not after setpoints[{i - 1}] time "
                f"{schedule[-1][0]:g} s: set-point times must increase"
            )
        prev = schedule[-1][1] if schedule else np.asarray(ctrl.q_star, dtype=float)
        label = f"setpoints[{i}] q_star"
        if m != n and _ndim(qs) == 1 and len(cast("Sized", qs)) == m:  # q_a* only: q_u* kept
            qs = np.concatenate([prev[:s], vector(qs, m, label)])
        schedule.append((ts, vector(qs, n, label, tuple(robot.coordinate_names))))
    if schedule and not callable(getattr(ctrl, "with_setpoint", None)):
        raise ConfigurationError(
            f"setpoints need a controller with with_setpoint(q_star) and state_jump(new, xi); "
            f"{type(ctrl).__name__} has none"
        )
    return schedule


def _controllers(
    ctrl: Controller, schedule: list[tuple[float, FloatArray]]
) -> tuple[Controller, ...]:
    out = [ctrl]
    for i, (ts, qs) in enumerate(schedule):
        try:
            # _schedule checked that the controller has with_setpoint, which returns a
            # controller of the same kind (a Controller, as out[-1] is)
            new = cast("SupportsSetpoints", out[-1]).with_setpoint(qs)
            out.append(cast("Controller", new))
        except Exception as exc:
            raise SimulationError(
                f"setpoints[{i}] (t = {ts:g} s): q_star = {fmt(qs)} cannot be assigned: {exc}"
            ) from exc
    return tuple(out)


#: what ``Feedback(form=...)`` accepts beside None (the controller's own form)
FORMS = ("integrator", "static")


def _with_form(ctrl: Controller, form: str | None) -> Controller:
    if form is None or getattr(ctrl, "form", None) == form:
        return ctrl
    if not callable(getattr(ctrl, "with_form", None)):
        raise ConfigurationError(
            f"form={form!r} needs a controller with with_form(form); {type(ctrl).__name__} has none"
        )
    return cast("SupportsForms", ctrl).with_form(form)


class _InitialParts(Protocol):
    """A controller whose ``initial_state`` takes the parts of xi by name (PID-PBC: z1, z2)."""

    def initial_state(self, q0: FloatArray, v0: FloatArray, **parts: FloatArray) -> ArrayLike: ...


def _initial_state(ctrl: Controller, q0: FloatArray, v0: FloatArray, fb: Feedback) -> FloatArray:
    k, xi0, z1_0, z2_0 = int(ctrl.state_size), fb.xi0, fb.z1_0, fb.z2_0
    if xi0 is not None:  # without z1_0, z2_0 (Feedback checked)
        return vector(np.atleast_1d(xi0) if k else np.asarray(xi0, float).reshape(-1), k, "xi0")
    m = ctrl.robot.m  # z1 and z2 of the PID-PBC have m entries each
    parts = {  # none: ctrl.initial_state(q0, v0)
        name: vector(
            [val] if _ndim(val) == 0 and not isinstance(val, (str, bytes)) else val, m, f"{name}_0"
        )
        for name, val in (("z1", z1_0), ("z2", z2_0))
        if val is not None
    }
    try:
        xi = cast("_InitialParts", ctrl).initial_state(q0, v0, **parts)
    except TypeError as exc:
        if not parts:
            raise
        raise ConfigurationError(
            f"z1_0 / z2_0 need a controller whose initial_state accepts z1=, z2= "
            f"(PID-PBC); {type(ctrl).__name__} does not: pass xi0 instead ({exc})"
        ) from exc
    arr = np.asarray(xi, dtype=float).reshape(-1)
    if arr.shape != (k,) or not np.all(np.isfinite(arr)):
        raise ConfigurationError(
            f"{type(ctrl).__name__}.initial_state returned {fmt(arr)}; expected {k} finite "
            "numbers (state_size)"
        )
    return arr.copy()


def _flag(name: str, value: object) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ConfigurationError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def _choice(name: str, value: object, choices: Sequence[str | None], accepted: str = "") -> None:
    if not (value is None or isinstance(value, str)) or value not in choices:
        accepted = accepted or "one of " + ", ".join(map(repr, choices))
        raise ConfigurationError(f"{name} must be {accepted}, got {shown(value)}")


#: what ``simulate(..., joint_limits=...)`` accepts
JOINT_LIMIT_MODES = ("refuse", "warn", "ignore")


def _check_joint_limits(
    robot: Robot,
    q0: FloatArray,
    q_star: ArrayLike,
    schedule: list[tuple[float, FloatArray]],
    mode: object,
) -> None:
    """q0, the controller's q* and every set point inside the URDF position limits
    (``Robot.position_limits``).

    ``mode="refuse"`` raises a ConfigurationError naming the coordinate, the value and the
    limits; ``"warn"`` warns (:class:`~pidpbc_pin.errors.JointLimitWarning`) and goes on;
    ``"ignore"`` checks nothing. Continuous joints and joints without usable limits have none.
    """
    if mode == "ignore":
        return
    lo, hi = robot.position_limits()
    names = robot.coordinate_names
    for label, q in (
        ("q0", q0),
        ("the controller's q_star", np.asarray(q_star, dtype=float)),
        *((f"setpoints[{i}] q_star", qs) for i, (_, qs) in enumerate(schedule)),
    ):
        for i in np.flatnonzero((q < lo) | (q > hi))[:1]:  # the first coordinate outside
            msg = (
                f"{label}: {names[i]} = {q[i]:.6g} is outside its joint limits "
                f"[{lo[i]:.6g}, {hi[i]:.6g}] (URDF <limit>); pass joint_limits='warn' or 'ignore' "
                "to simulate it anyway"
            )
            if mode == "refuse":
                raise ConfigurationError(msg)
            warnings.warn(msg, JointLimitWarning, stacklevel=4)


def _check_same_joints(nominal: Robot, plant: Robot) -> None:
    members = ("n", "s", "m", "coordinate_names", "joint_kinds", "generalized_forward_dynamics")
    if not all(hasattr(plant, name) for name in members):
        raise ConfigurationError(f"plant must be a pidpbc_pin.Robot, got {type(plant).__name__}")
    a, b = tuple(nominal.coordinate_names), tuple(plant.coordinate_names)
    if a != b or nominal.s != plant.s:
        raise ConfigurationError(
            f"plant {plant.name!r} has coordinates {list(b)} (actuated "
            f"{list(b[plant.s :])}); the controller's model {nominal.name!r} has {list(a)} "
            f"(actuated {list(a[nominal.s :])}): they must be the same joints in the same order"
        )
    diff = [
        f"{j}: {ka} vs {kb}"
        for j, ka, kb in zip(a, nominal.joint_kinds, plant.joint_kinds, strict=True)
        if ka != kb
    ]
    if diff:
        raise ConfigurationError(
            "plant joints differ in kind from the controller's model (model vs plant): "
            + "; ".join(diff)
        )


def _disturbance(value: object, m: int) -> FloatArray | _DisturbanceFunction | None:
    if value is None:
        return None
    if callable(value):
        try:
            d0 = np.asarray(value(0.0), dtype=float).reshape(-1)
        except Exception as exc:
            raise ConfigurationError(
                f"disturbance(t) failed at t = 0: {exc}; expected a callable t -> ({m},) [N] "
                "or [N m]"
            ) from exc
        vector(d0, m, "disturbance(0.0)")
        return cast("_DisturbanceFunction", value)
    return vector(np.atleast_1d(cast("ArrayLike", value)), m, "disturbance")  # vector checks


def _noise(value: object, n: int, period: float) -> np.ndarray | None:
    if value is None:
        return None
    if period == 0.0:
        raise ConfigurationError(
            "measurement_noise needs control_period: on the continuous controller the "
            "adaptive integrator's trial points would see different noise at the same time; "
            "with a sampling period the noise is one sample per tick, held until the next"
        )
    bad = ConfigurationError(
        f"measurement_noise must be a std >= 0, a ({2 * n},) array for (q, qdot) or a "
        f"pair (std_q, std_qdot), got {value!r}"
    )
    try:
        if isinstance(value, tuple) and len(value) == 2:  # (std_q, std_qdot)
            std = np.concatenate([np.broadcast_to(np.asarray(p, float), (n,)) for p in value])
        else:
            std = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise bad from exc
    if isinstance(value, (str, bool)) or std.size not in (1, 2 * n):
        raise bad
    std = vector(np.broadcast_to(std, (2 * n,)), 2 * n, "measurement_noise")
    if np.any(std < 0):
        raise ConfigurationError(f"measurement_noise must be >= 0, got {value!r}")
    return std


def _torque_limits(value: object, plant: Robot) -> np.ndarray | None:
    if value is None:
        return None
    s, m = plant.s, plant.m
    if isinstance(value, str):
        if value != "urdf":
            raise ConfigurationError(
                f"torque_limits must be None, 'urdf' or {m} limits > 0, got {value!r}"
            )
        lim = np.asarray(plant.effort_limits, dtype=float)[s:]
        names = plant.coordinate_names[s:]
        bad = [j for j, x in zip(names, lim, strict=True) if not (np.isfinite(x) and x > 0)]
        if bad:
            raise ConfigurationError(
                f"torque_limits='urdf': the URDF of {plant.name!r} gives no finite effort limit "
                f"> 0 for the actuated joint(s) {bad} (effort limits {lim.tolist()})"
            )
        return lim.copy()
    invalid = ConfigurationError(
        f"torque_limits must be {m} limits > 0 [N] or [N m] (inf: none) or 'urdf', got "
        f"{shown(value)}"
    )
    if isinstance(value, (bool, np.bool_)):
        raise invalid
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise invalid from exc
    arr = np.broadcast_to(arr, (m,)) if arr.ndim == 0 else arr.reshape(-1)
    if arr.shape != (m,) or np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise invalid
    return arr.copy()


# ---------------------------------------------------------------------------- the groups
@dataclass(frozen=True)
class Solver:
    """How :func:`~pidpbc_pin.simulate` integrates the closed loop, when it gives up, and
    what it records: ``simulate(ctrl, q0, solver=Solver(rtol=1e-6, n_out=201))``.

    The integration takes scipy's ``solve_ivp`` vocabulary (``method``, ``rtol``, ``atol``,
    ``max_step``, ``t_eval``); the stops (``max_steps``, ``det_threshold``,
    ``max_state_norm``) and the record (``n_out``, ``record_dissipation``) sit beside it,
    as they all concern the numerics of the run rather than the robot or the controller.
    Each field is checked when the group is made, with the message ``simulate`` gave
    before; what needs ``t_final`` (``t_eval``, the smallest ``max_step``) is checked by
    ``simulate``.

    Attributes:
        method: scipy integrator of the continuous controller, one of :data:`METHODS`:
            ``"DOP853"`` (default; explicit, order 8, best for these tolerances),
            ``"RK45"``, ``"RK23"``, ``"Radau"``, ``"BDF"``, ``"LSODA"``.
        rtol: relative tolerance of the integrator, > 0 (default 1e-9).
        atol: absolute tolerance of the integrator, > 0 (default 1e-11) [units of the state].
        max_step: largest step [s], > 0 (default ``inf``); >= 1e-6 s and at most 10**8
            steps in ``t_final``. With a ``control_period`` it also bounds the fixed RK4
            step between ticks.
        max_steps: budget of integrator steps for the whole run (default 10**6; ``None``:
            unlimited, and no pace check); exhausting it, or a pace that cannot meet it,
            stops the run as ``"integration_failed"``; a sampled-data run that needs more
            fixed steps is refused up front.
        det_threshold: relative level of :math:`\\det K(q_u)`, in [0, 1) (default 1e-3),
            at which the run stops as ``"singular_gain"`` (eq. (14) [bark] becoming
            singular); 0 disables the stop.
        max_state_norm: bound on :math:`\\max(|q|_\\infty, |\\dot q|_\\infty)` [m], [rad],
            [m/s], [rad/s], > 0 (default 1e4), that stops the run as ``"diverged"``;
            ``inf`` removes it.
        t_eval: output times [s], increasing, within [0, t_final]; the start, end, stop
            and set-point instants are added. Default ``None``: ``n_out`` equally spaced.
        n_out: number of equally spaced output times when ``t_eval`` is ``None``, an
            integer in [2, 10**7] (default 1001).
        record_dissipation: also integrate :math:`\\int_0^t |y_d|^2_{K_P}\\,ds` as an extra
            state (:attr:`Trajectory.dissipation`, eq. (29) [dotu] in integrated form);
            default False.
    """

    method: str = "DOP853"
    rtol: float = 1e-9
    atol: float = 1e-11
    max_step: float = math.inf
    max_steps: int | None = 1_000_000
    det_threshold: float = 1e-3
    max_state_norm: float = 1e4
    t_eval: ArrayLike | None = None
    n_out: int = 1001
    record_dissipation: bool = False

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigurationError(
                f"unknown method {self.method!r}; expected one of {', '.join(METHODS)}"
            )
        steps = self.max_steps
        checked = {  # each field in the form the run computes with
            "rtol": _bounded("rtol", self.rtol, "finite and > 0"),
            "atol": _bounded("atol", self.atol, "finite and > 0"),
            "det_threshold": _bounded("det_threshold", self.det_threshold, "in [0, 1)"),
            "max_state_norm": _bounded("max_state_norm", self.max_state_norm, "> 0"),
            "max_steps": None
            if steps is None
            else _integer("max_steps", steps, 1, math.inf, "a positive integer or None"),
            "max_step": _bounded("max_step", self.max_step, "> 0", "[s]"),
            "record_dissipation": _flag("record_dissipation", self.record_dissipation),
        }
        if self.t_eval is None:
            checked["n_out"] = _integer("n_out", self.n_out, 2, MAX_SAMPLES)
        for name, value in checked.items():
            object.__setattr__(self, name, value)


@dataclass(frozen=True)
class Feedback:
    """How the controller closes the loop: continuous or sampled, what its sensors add, its
    form and its initial state: ``simulate(ctrl, q0, feedback=Feedback(control_period=1e-3,
    measurement_noise=1e-4), seed=0)``.

    Each field is checked when the group is made as far as it can be without the robot
    (types, ``form``, ``xi0`` against ``z1_0``/``z2_0``); sizes and the period against
    ``t_final`` are checked by ``simulate``.

    Attributes:
        control_period: sampling period T [s] of a sampled-data controller (measure at
            :math:`t_k = kT`, Tustin update, zero-order hold of :math:`\\tau_k`), in
            (0, t_final], >= 1e-6 s and at most 10**8 ticks; ``None`` (default): the
            continuous controller. ``engine="mujoco"`` needs one.
        measurement_noise: std of the Gaussian noise on (q, qdot) that a sampled-data
            controller sees, one sample per tick (seeded by ``simulate(..., seed=)``): a
            number, a (2n,) array or a pair (std_q, std_qdot) [m], [rad], [m/s], [rad/s];
            needs a ``control_period``. Default ``None``: none.
        form: ``"integrator"`` (z1 integrated, the dynamic PID of eq. (11) [pidcon1]) or
            ``"static"`` (z1 replaced by eq. (24) [z11]); ``None`` (default): the
            controller's own (``ctrl.with_form``).
        xi0: initial controller state (``state_size``,); default
            ``ctrl.initial_state(q0, v0)``. Not together with ``z1_0``/``z2_0``.
        z1_0: PID-PBC integrator initial condition (m,); default
            ``ctrl.initial_integrator(q0)`` (eq. (26) [z10] with cancellation, its Prop. 4
            counterpart without). Another value regulates to another equilibrium (or none).
        z2_0: filter initial condition (m,) for ``derivative="filtered"``; default
            ``ctrl.initial_filter_state(q0, v0)``.
    """

    control_period: float | None = None
    measurement_noise: ArrayLike | None = None
    form: str | None = None
    xi0: ArrayLike | None = None
    z1_0: ArrayLike | None = None
    z2_0: ArrayLike | None = None

    def __post_init__(self) -> None:
        if self.control_period is not None:
            period = number("control_period", self.control_period, "[s]")
            object.__setattr__(self, "control_period", period)
        _choice("form", self.form, (None, *FORMS), "'integrator' or 'static'")
        if self.xi0 is not None and (self.z1_0 is not None or self.z2_0 is not None):
            raise ConfigurationError("give either xi0 or z1_0 / z2_0, not both")


@dataclass(frozen=True)
class Physics:
    """What the plant adds to the rigid-body model, and whether the URDF joint limits are
    checked: ``simulate(ctrl, q0, physics=Physics(damping=False, disturbance=[0.1]))``
    (see :mod:`pidpbc_pin.simulation.plant` for the equation; the plant itself is
    ``simulate(..., plant=)``, its torque saturation ``torque_limits=``).

    Attributes:
        damping: apply the plant URDF's ``<dynamics damping>`` as :math:`-D\\dot q`
            (default True; Pinocchio's ``aba`` ignores it otherwise).
        disturbance: matched disturbance torque added to the applied tau: constant (m,) or
            a callable ``t -> (m,)`` [N] or [N m]. Default ``None``: none.
        joint_limits: q0 and every set point must lie within the URDF position limits
            (``Robot.position_limits``): ``"refuse"`` (default) raises a
            ConfigurationError naming the coordinate, ``"warn"`` warns
            (``JointLimitWarning``) and simulates, ``"ignore"`` does not check. The motion
            itself is not limited (Pinocchio has no joint stops).
    """

    damping: bool = True
    disturbance: ArrayLike | Callable[[float], ArrayLike] | None = None
    joint_limits: str = "refuse"

    def __post_init__(self) -> None:
        object.__setattr__(self, "damping", _flag("damping", self.damping))
        _choice("joint_limits", self.joint_limits, JOINT_LIMIT_MODES)


#: The groups by the keyword of :func:`~pidpbc_pin.simulate` that takes each (solver=Solver...).
GROUPS: dict[str, type[Solver] | type[Feedback] | type[Physics]] = {
    cls.__name__.lower(): cls for cls in (Solver, Feedback, Physics)
}
#: The deprecated keywords of :func:`~pidpbc_pin.simulate` (removed in the next release)
#: -> the group keyword whose field of the same name replaces each.
DEPRECATED: dict[str, str] = {
    f.name: key for key, cls in GROUPS.items() for f in dataclasses.fields(cls)
}
#: simulate()'s keywords but ``ctrl``, ``q0`` and ``v0``, without the deprecated ones.
KEYWORDS = ("t_final", "setpoints", "plant", "torque_limits", "engine", "seed", "progress", *GROUPS)


def resolve(kw: Mapping[str, Any], stacklevel: int = 2, complete: bool = True) -> dict[str, Any]:
    """``kw`` (keywords of :func:`~pidpbc_pin.simulate`) with the deprecated keywords moved
    into their groups, with one ``DeprecationWarning`` naming the new spelling of each
    (``stacklevel`` as for ``warnings.warn``, counted from the caller of ``resolve``), and
    (``complete``) every missing group made from its defaults. ``complete=False`` leaves
    the other keywords unchecked (``simulate_many`` passes its common keywords).

    Raises:
        TypeError: (``complete``) a keyword simulate() does not take, as Python's own call
            would.
        ConfigurationError: a group that is not of its class, or a deprecated keyword given
            together with its group (``rtol=`` and ``solver=``).
    """
    out = dict(kw)
    for key in out if complete else ():
        if key not in DEPRECATED and key not in KEYWORDS:
            raise TypeError(f"simulate() got an unexpected keyword argument {key!r}")
    old = {key: out.pop(key) for key in list(out) if key in DEPRECATED}
    moved = {group: {k: v for k, v in old.items() if DEPRECATED[k] == group} for group in GROUPS}
    for group, cls in GROUPS.items():
        value, fields = out.get(group), moved[group]
        if value is not None and not isinstance(value, cls):
            raise ConfigurationError(
                f"{group} must be a pidpbc_pin.{cls.__name__} or None, got {shown(value)}"
            )
        if fields and value is not None:
            one = len(fields) == 1
            raise ConfigurationError(
                f"simulate() got {', '.join(f'{k}=' for k in fields)} and {group}= together: "
                f"{', '.join(fields)} {'is a field' if one else 'are fields'} of the "
                f"{cls.__name__}; give {'it' if one else 'them'} inside the group: "
                f"{group}={cls.__name__}(..., " + ", ".join(f"{k}=..." for k in fields) + ")"
            )
    if old:
        warn_deprecated(old, stacklevel + 1)
    for group, cls in GROUPS.items():
        if moved[group] or (complete and out.get(group) is None):
            out[group] = cls(**moved[group])
    return out


def warn_deprecated(keys: Iterable[str], stacklevel: int = 2) -> None:
    """One ``DeprecationWarning`` for the deprecated simulate() keywords ``keys``, naming
    the group of each (``stacklevel`` counted from the caller)."""
    keys = list(keys)
    fields = {group: [f"{key}=..." for key in keys if DEPRECATED[key] == group] for group in GROUPS}
    news = ", ".join(
        f"{group}=pidpbc_pin.{GROUPS[group].__name__}({', '.join(mine)})"
        for group, mine in fields.items()
        if mine
    )
    warnings.warn(
        f"simulate({', '.join(f'{key}=...' for key in keys)}) is deprecated and will be "
        f"removed in the next release: use simulate(..., {news})",
        DeprecationWarning,
        stacklevel=stacklevel + 1,
    )


def given(kw: Mapping[str, Any], name: str) -> bool:
    """Whether the simulate() keywords ``kw`` set the group field ``name`` (a deprecated
    keyword's name) away from its default, in either spelling."""
    if name in kw:
        return True
    group = kw.get(DEPRECATED[name])
    if not isinstance(group, GROUPS[DEPRECATED[name]]):  # None, or refused by resolve()
        return False
    value, default = getattr(group, name), getattr(type(group), name)  # the field's default
    return not (value is default or (type(value) in (int, float, bool) and value == default))


def set_field(kw: Mapping[str, Any], name: str, value: object) -> dict[str, Any]:
    """The simulate() keywords ``kw`` with the group field ``name`` set to ``value``, in the
    spelling ``kw`` uses: the deprecated keyword where ``kw`` already gives one of that
    group's (it then warns once, in simulate, with the caller's own), else inside the group
    (a copy of the one given, or the defaults)."""
    out, key = dict(kw), DEPRECATED[name]
    group = GROUPS[key]() if out.get(key) is None else out[key]
    if any(DEPRECATED.get(k) == key for k in out):
        out[name] = value
    elif isinstance(group, GROUPS[key]):  # else resolve() refuses it, naming the group
        out[key] = dataclasses.replace(cast(Any, group), **{name: value})
    return out


def make_options(
    ctrl: Controller,
    q0: object,
    v0: object,
    t_final: object,
    setpoints: object,
    kw: Mapping[str, Any],
) -> Options:
    """Validate the arguments of :func:`~pidpbc_pin.simulate` (``kw``: its keywords, the
    groups or their deprecated fields, see :func:`resolve`); the groups checked their
    fields when they were made."""
    kw = resolve(kw, stacklevel=3)
    solver, feedback, physics = cast(
        "tuple[Solver, Feedback, Physics]", (kw["solver"], kw["feedback"], kw["physics"])
    )
    check_controller(ctrl)
    ctrl = _with_form(ctrl, feedback.form)
    robot = ctrl.robot
    names = tuple(robot.coordinate_names)
    q0 = vector(q0, robot.n, "q0", names)
    v0 = np.zeros(robot.n) if v0 is None else vector(v0, robot.n, "v0", names)
    tf, period = _time_options(t_final, feedback.control_period, solver.max_step)
    progress = kw["progress"]
    if progress is not None and not callable(progress):
        raise ConfigurationError(
            f"progress must be callable as progress(t, t_final) or None, got {progress!r}"
        )
    engine = kw["engine"]
    _choice("engine", engine, ENGINE_NAMES)
    schedule = _schedule(ctrl, setpoints, tf)
    # MuJoCo's steps are not counted against max_steps
    if engine == "pinocchio" and period > 0 and solver.max_steps is not None:
        _check_fixed_steps(tf, period, solver.max_step, solver.max_steps)
    _check_joint_limits(robot, q0, ctrl.q_star, schedule, physics.joint_limits)
    plant = robot if kw["plant"] is None else kw["plant"]
    if plant is not robot:
        _check_same_joints(robot, plant)
    return Options(
        ctrl=ctrl,
        controllers=_controllers(ctrl, schedule),
        bounds=(0.0, *(ts for ts, _ in schedule), tf),
        q0=q0,
        v0=v0,
        xi0=_initial_state(ctrl, q0, v0, feedback),
        t_final=tf,
        grid=_grid(solver.t_eval, solver.n_out, tf),
        period=period,
        progress=progress,
        engine=engine,
        **{f: getattr(solver, f) for f in _SOLVER_FIELDS},
        plant=plant,
        damping=physics.damping,
        disturbance=_disturbance(physics.disturbance, robot.m),
        noise_std=_noise(feedback.measurement_noise, robot.n, period),
        # None stays None (fresh noise, as default_rng(None)); a Generator is drawn from once
        seed=None if kw["seed"] is None else validation.seed(kw["seed"]),
        torque_limits=_torque_limits(kw["torque_limits"], plant),
    )


#: The fields of :class:`Solver` that :class:`Options` holds as they are.
_SOLVER_FIELDS = [f.name for f in dataclasses.fields(Solver) if f.name not in ("t_eval", "n_out")]
