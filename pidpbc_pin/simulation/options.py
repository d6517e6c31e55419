"""Every option of :func:`~pidpbc_pin.simulate`, validated once into a frozen :class:`Options`.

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

import math
import warnings
from collections.abc import Callable, Iterable, Sequence, Sized
from dataclasses import dataclass
from typing import Any, Protocol, SupportsFloat, TypedDict, cast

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
    "MAX_FIXED_STEP",
    "MAX_SAMPLES",
    "MAX_TICKS",
    "MAX_T_FINAL",
    "METHODS",
    "MIN_PERIOD",
    "Options",
    "make_options",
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

    @property
    def setpoint_times(self) -> tuple[float, ...]:
        return self.bounds[1:-1]

    @property
    def control_period(self) -> float | None:
        return self.period if self.period > 0 else None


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
    if arr.ndim != 1 or arr.shape[0] != size:
        extra = f" (coordinates {tuple(names)})" if names else ""
        raise ConfigurationError(f"{what} has shape {arr.shape}; expected ({size},){extra}")
    if not np.all(np.isfinite(arr)):
        bad = [int(i) for i in np.flatnonzero(~np.isfinite(arr))]
        which = ", ".join(names[i] for i in bad) if names else ", ".join(map(str, bad))
        raise ConfigurationError(f"{what} has non-finite entries (NaN or inf) at {which}")
    return arr.copy()


def _integer(name: str, value: object, low: int, high: float, accepted: str = "") -> int:
    """An integer (an int, or a float with an integer value) in [low, high]; ``accepted``
    replaces "an integer in [low, high]" in the message."""
    accepted = accepted or f"an integer in [{low}, {high}]"
    bad = ConfigurationError(f"{name} must be {accepted}, got {shown(value)}")
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, np.integer, float, np.floating)
    ):
        raise bad
    if isinstance(value, (float, np.floating)) and not (
        math.isfinite(value) and float(value).is_integer()
    ):
        raise bad
    if not low <= int(value) <= high:
        raise bad
    return int(value)


def _positive(name: str, value: object, unit: str = "") -> float:
    val = number(name, value, unit)
    if not (math.isfinite(val) and val > 0):
        raise ConfigurationError(
            f"{name} must be finite and > 0{' ' + unit if unit else ''}, got {value!r}"
        )
    return val


def _time_options(
    t_final: object, control_period: object, max_step: object
) -> tuple[float, float, float]:
    tf = number("t_final", t_final, "[s]")
    if not (math.isfinite(tf) and tf > 0):
        raise ConfigurationError(f"t_final must be finite and > 0 [s], got {t_final!r}")
    if tf > MAX_T_FINAL:
        raise ConfigurationError(
            f"t_final = {tf:g} s is above the largest horizon {MAX_T_FINAL:g} s: beyond it "
            f"float64 times are spaced more than {MIN_PERIOD:g} s apart, the smallest step "
            "allowed, so the integration could not advance"
        )
    period = 0.0
    if control_period is not None:
        period = number("control_period", control_period, "[s]")
        if not (math.isfinite(period) and 0 < period <= tf):
            raise ConfigurationError(
                f"control_period must be in (0, t_final = {tf:g}] [s], got {control_period!r}"
            )
        if period < MIN_PERIOD or tf / period > MAX_TICKS:
            raise ConfigurationError(
                f"control_period = {period:g} s is too small: it must be >= {MIN_PERIOD:g} s "
                f"and give at most {MAX_TICKS:.0e} ticks in t_final = {tf:g} s"
            )
    step = number("max_step", max_step, "[s]")
    if not step > 0:
        raise ConfigurationError(f"max_step must be > 0 [s], got {max_step!r}")
    if math.isfinite(step) and (step < MIN_PERIOD or tf / step > MAX_TICKS):
        raise ConfigurationError(
            f"max_step = {step:g} s is too small: it must be >= {MIN_PERIOD:g} s and give at "
            f"most {MAX_TICKS:.0e} steps in t_final = {tf:g} s"
        )
    return tf, period, step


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


def _check_fixed_steps(tf: float, period: float, step: float, max_steps: int | None) -> None:
    """Refuse up front a sampled-data run whose fixed steps exceed ``max_steps`` (counted
    without the set points, so a run that fits is never refused)."""
    if period <= 0 or max_steps is None:
        return
    needed = fixed_steps(tf, period, step)
    if needed > max_steps:
        h = min(period, step, MAX_FIXED_STEP)
        raise ConfigurationError(
            f"the sampled-data run needs {needed} fixed RK4 steps of h = {h:g} s to reach "
            f"t_final = {tf:g} s (control_period = {period:g} s), above the step budget "
            f"max_steps = {max_steps}: pass a larger max_steps (or None), a shorter t_final "
            "or a larger max_step"
        )


def _grid(t_eval: object, n_out: object, t_final: float) -> FloatArray:
    if t_eval is None:
        count = _integer("n_out", n_out, 2, MAX_SAMPLES)
        return np.linspace(0.0, t_final, count)
    bad = ConfigurationError(
        f"t_eval must be None or increasing times [s] in [0, t_final = {t_final:g}], "
        f"got {shown(t_eval)}"
    )
    if isinstance(t_eval, (str, bytes, bool, np.bool_)):
        raise bad
    try:
        grid = np.asarray(t_eval, dtype=float).reshape(-1)
    except (TypeError, ValueError, OverflowError) as exc:
        raise bad from exc
    if isinstance(t_eval, np.ndarray) and t_eval.dtype.kind not in "fiu":
        raise bad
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


def _setpoint_items(setpoints: object) -> list[object]:
    """The set-point changes as a list; ``None`` means none."""
    if setpoints is None:
        return []
    if isinstance(setpoints, (str, bytes, dict)) or not isinstance(setpoints, Iterable):
        raise ConfigurationError(
            "setpoints must be a sequence of pairs (time [s], q_star) or None, got "
            f"{shown(setpoints)}"
        )
    return list(setpoints)


def _schedule(
    ctrl: Controller, setpoints: object, t_final: float
) -> list[tuple[float, FloatArray]]:
    robot = ctrl.robot
    n, m, s = robot.n, robot.m, robot.s
    names = tuple(robot.coordinate_names)
    schedule: list[tuple[float, FloatArray]] = []
    for i, item in enumerate(_setpoint_items(setpoints)):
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
        schedule.append((ts, vector(qs, n, label, names)))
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


def _with_form(ctrl: Controller, form: object) -> Controller:
    if form is None:
        return ctrl
    if form not in ("integrator", "static"):
        raise ConfigurationError(f"form must be 'integrator' or 'static', got {form!r}")
    if getattr(ctrl, "form", None) == form:
        return ctrl
    if not callable(getattr(ctrl, "with_form", None)):
        raise ConfigurationError(
            f"form={form!r} needs a controller with with_form(form); {type(ctrl).__name__} has none"
        )
    return cast("SupportsForms", ctrl).with_form(form)


class _InitialParts(Protocol):
    """A controller whose ``initial_state`` takes the parts of xi by name (PID-PBC: z1, z2)."""

    def initial_state(self, q0: FloatArray, v0: FloatArray, **parts: FloatArray) -> ArrayLike: ...


def _initial_state(
    ctrl: Controller,
    q0: FloatArray,
    v0: FloatArray,
    xi0: ArrayLike | None,
    z1_0: ArrayLike | None,
    z2_0: ArrayLike | None,
) -> FloatArray:
    k = int(ctrl.state_size)
    if xi0 is not None:
        if z1_0 is not None or z2_0 is not None:
            raise ConfigurationError("give either xi0 or z1_0 / z2_0, not both")
        return vector(np.atleast_1d(xi0) if k else np.asarray(xi0, float).reshape(-1), k, "xi0")
    xi: ArrayLike
    if z1_0 is None and z2_0 is None:
        xi = ctrl.initial_state(q0, v0)
    else:
        m = ctrl.robot.m  # z1 and z2 of the PID-PBC have m entries each
        parts = {
            name: vector(
                [val] if _ndim(val) == 0 and not isinstance(val, (str, bytes)) else val,
                m,
                f"{name}_0",
            )
            for name, val in (("z1", z1_0), ("z2", z2_0))
            if val is not None
        }
        try:
            xi = cast("_InitialParts", ctrl).initial_state(q0, v0, **parts)
        except TypeError as exc:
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


class _Scalars(TypedDict):
    method: str
    rtol: float
    atol: float
    det_threshold: float
    max_state_norm: float
    max_steps: int | None


def _scalar_options(
    method: str,
    rtol: object,
    atol: object,
    det_threshold: object,
    max_state_norm: object,
    max_steps: object,
) -> _Scalars:
    if method not in METHODS:
        raise ConfigurationError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    tol_r = _positive("rtol", rtol)
    tol_a = _positive("atol", atol)
    thr = number("det_threshold", det_threshold)
    if not (math.isfinite(thr) and 0 <= thr < 1):
        raise ConfigurationError(f"det_threshold must be in [0, 1), got {det_threshold!r}")
    bound = number("max_state_norm", max_state_norm)
    if not bound > 0:
        raise ConfigurationError(f"max_state_norm must be > 0, got {max_state_norm!r}")
    steps = None
    if max_steps is not None:
        steps = _integer("max_steps", max_steps, 1, math.inf, "a positive integer or None")
    return {
        "method": method,
        "rtol": tol_r,
        "atol": tol_a,
        "det_threshold": thr,
        "max_state_norm": bound,
        "max_steps": steps,
    }


def _flag(name: str, value: object) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ConfigurationError(f"{name} must be True or False, got {value!r}")
    return bool(value)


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
    if not isinstance(mode, str) or mode not in JOINT_LIMIT_MODES:
        raise ConfigurationError(
            f"joint_limits must be one of {', '.join(map(repr, JOINT_LIMIT_MODES))}, "
            f"got {shown(mode)}"
        )
    if mode == "ignore":
        return
    lo, hi = robot.position_limits()
    names = robot.coordinate_names
    for label, q in (
        ("q0", q0),
        ("the controller's q_star", np.asarray(q_star, dtype=float)),
        *((f"setpoints[{i}] q_star", qs) for i, (_, qs) in enumerate(schedule)),
    ):
        bad = np.flatnonzero((q < lo) | (q > hi))
        if bad.size == 0:
            continue
        i = int(bad[0])
        msg = (
            f"{label}: {names[i]} = {q[i]:.6g} is outside its joint limits "
            f"[{lo[i]:.6g}, {hi[i]:.6g}] (URDF <limit>); pass joint_limits='warn' or 'ignore' "
            "to simulate it anyway"
        )
        if mode == "refuse":
            raise ConfigurationError(msg)
        warnings.warn(msg, JointLimitWarning, stacklevel=4)


def _check_same_joints(nominal: Robot, plant: Robot) -> None:
    for name in ("n", "s", "m", "coordinate_names", "joint_kinds", "generalized_forward_dynamics"):
        if not hasattr(plant, name):
            raise ConfigurationError(
                f"plant must be a pidpbc_pin.Robot, got {type(plant).__name__}"
            )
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
    if isinstance(value, tuple) and len(value) == 2:
        parts = [np.broadcast_to(np.asarray(p, dtype=float), (n,)) for p in value]
        std = np.concatenate(parts)
    else:
        arr = np.asarray(value, dtype=float) if not isinstance(value, (str, bool)) else None
        if arr is None or arr.size not in (1, 2 * n):
            raise ConfigurationError(
                f"measurement_noise must be a std >= 0, a ({2 * n},) array for (q, qdot) or a "
                f"pair (std_q, std_qdot), got {value!r}"
            )
        std = np.broadcast_to(arr.reshape(-1), (2 * n,)) if arr.size == 1 else arr.reshape(-1)
    std = vector(std, 2 * n, "measurement_noise")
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
        bad = [
            j
            for j, x in zip(plant.coordinate_names[s:], lim, strict=True)
            if not (np.isfinite(x) and x > 0)
        ]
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
    arr = np.broadcast_to(arr, (m,)).copy() if arr.ndim == 0 else arr.reshape(-1)
    if arr.shape != (m,) or np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise invalid
    return arr.copy()


def plant_options(nominal: Robot, kw: dict[str, Any], period: float) -> dict[str, Any]:
    """Validated plant keywords of :func:`~pidpbc_pin.simulate` (see :class:`Plant`)."""
    plant = kw["plant"]
    if plant is None:
        plant = nominal
    elif plant is not nominal:
        _check_same_joints(nominal, plant)
    # None stays None (fresh noise, as default_rng(None)); a Generator is drawn from once
    seed = None if kw["seed"] is None else validation.seed(kw["seed"])
    damping = kw["damping"]
    if not isinstance(damping, (bool, np.bool_)):
        raise ConfigurationError(f"damping must be True or False, got {damping!r}")
    return {
        "plant": plant,
        "damping": bool(damping),
        "disturbance": _disturbance(kw["disturbance"], nominal.m),
        "noise_std": _noise(kw["measurement_noise"], nominal.n, period),
        "seed": seed,
        "torque_limits": _torque_limits(kw["torque_limits"], plant),
    }


def make_options(
    ctrl: Controller,
    q0: object,
    v0: object,
    t_final: object,
    setpoints: object,
    kw: dict[str, Any],
) -> Options:
    """Validate the arguments of :func:`~pidpbc_pin.simulate` (``kw``: its keywords)."""
    check_controller(ctrl)
    ctrl = _with_form(ctrl, kw["form"])
    robot = ctrl.robot
    names = tuple(robot.coordinate_names)
    q0 = vector(q0, robot.n, "q0", names)
    v0 = np.zeros(robot.n) if v0 is None else vector(v0, robot.n, "v0", names)
    tf, period, step = _time_options(t_final, kw["control_period"], kw["max_step"])
    scalars = _scalar_options(
        kw["method"],
        kw["rtol"],
        kw["atol"],
        kw["det_threshold"],
        kw["max_state_norm"],
        kw["max_steps"],
    )
    progress = kw["progress"]
    if progress is not None and not callable(progress):
        raise ConfigurationError(
            f"progress must be callable as progress(t, t_final) or None, got {progress!r}"
        )
    engine = kw["engine"]
    if engine not in ENGINE_NAMES:
        raise ConfigurationError(
            f"engine must be one of {', '.join(map(repr, ENGINE_NAMES))}, got {engine!r}"
        )
    schedule = _schedule(ctrl, setpoints, tf)
    if engine == "pinocchio":  # MuJoCo's steps are not counted against max_steps
        _check_fixed_steps(tf, period, step, scalars["max_steps"])
    _check_joint_limits(robot, q0, ctrl.q_star, schedule, kw.get("joint_limits", "refuse"))
    grid = _grid(kw["t_eval"], kw["n_out"], tf)
    xi0 = _initial_state(ctrl, q0, v0, kw["xi0"], kw["z1_0"], kw["z2_0"])
    controllers = _controllers(ctrl, schedule)
    plant = plant_options(robot, kw, period)
    return Options(
        ctrl=ctrl,
        controllers=controllers,
        bounds=(0.0, *(ts for ts, _ in schedule), tf),
        q0=q0,
        v0=v0,
        xi0=xi0,
        t_final=tf,
        grid=grid,
        period=period,
        max_step=step,
        progress=progress,
        record_dissipation=_flag("record_dissipation", kw["record_dissipation"]),
        engine=engine,
        **scalars,
        **plant,
    )
