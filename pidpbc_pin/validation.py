"""Argument checks shared by every module: numbers, vectors, samples, seeds, domains, tolerances.

Each check returns the value in the form the library computes with (a ``float``, an ``int``,
a finite ``float64`` array, a read-only sampling box) or raises
:class:`~pidpbc_pin.errors.ConfigurationError` naming the argument, the value given and what
is accepted, instead of the ``TypeError``/``OverflowError``/``ValueError`` that NumPy or the
standard library would raise deep inside.

The robot-aware checks (:func:`state_vector`, :func:`domain`) take a
:class:`~pidpbc_pin.Robot` to name its coordinates in their messages; the robot itself
exposes :meth:`~pidpbc_pin.Robot.check_vector`, the same check with a fast path for the
float64 arrays of a hot loop.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import TypeGuard, cast, overload

import numpy as np

from .errors import ConfigurationError
from .protocols import FloatArray, LimitedRobotLike, RobotLike

__all__ = [
    "LIMIT_ROUNDING",
    "MAX_SAMPLES",
    "centred_domain",
    "domain",
    "finite_real",
    "require_inside",
    "flag",
    "integer",
    "number",
    "positive",
    "real",
    "samples",
    "SEED_BOUND",
    "seed",
    "state_vector",
    "tolerance",
    "vector",
]

#: Largest ``samples`` a sampling check accepts (:func:`~pidpbc_pin.check_assumptions`,
#: :meth:`~pidpbc_pin.PIDPBC.check_gains`, the analysis functions), checked before
#: allocating: several seeds give more evidence at bounded memory and time.
MAX_SAMPLES = 100_000

#: Relative distance (to max(1, |bound|)) by which a set point may lie outside a joint's
#: URDF limit and still count as on it (CAD files round pi and limits to a few digits):
#: the default domain then reaches out to the set point instead of excluding it.
LIMIT_ROUNDING = 1e-6

_REALS = (int, float, np.integer, np.floating)


def _is_real(value: object) -> TypeGuard[int | float | np.integer | np.floating]:
    return isinstance(value, _REALS) and not isinstance(value, (bool, np.bool_))


def _is_int(value: object) -> TypeGuard[int | np.integer]:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def integer(name: str, value: object) -> int:
    """An int (NumPy's too), not a bool."""
    if not _is_int(value):
        raise ConfigurationError(
            f"{name} must be an integer, got {type(value).__name__} {value!r:.60}"
        )
    return int(value)


def finite_real(value: object) -> bool:
    """True for a finite int or float (NumPy's too), not a bool or text."""
    return _is_real(value) and math.isfinite(value)


def real(
    name: str,
    value: object,
    expected: str = "a real number",
    error: type[Exception] = ConfigurationError,
) -> float:
    """``value`` as a float: an int or float (NumPy's too), not a bool or text, within the
    float64 range (it may still be inf or NaN: the callers bound it).

    ``error`` is the :class:`~pidpbc_pin.errors.PidPbcError` subclass raised (a gain check
    raises :class:`~pidpbc_pin.errors.GainError`); ``expected`` what the message asks for.
    """
    if not _is_real(value):
        raise error(f"{name} must be {expected}, got {type(value).__name__} {value!r:.60}")
    try:
        return float(value)
    except OverflowError as exc:
        raise error(f"{name} = {value!r:.40} overflows a float64") from exc


def number(
    name: str,
    value: object,
    *,
    low: float = -math.inf,
    high: float = math.inf,
    open_low: bool = False,
    error: type[Exception] = ConfigurationError,
) -> float:
    """A finite real number in [low, high] (or (low, high] with ``open_low``); not a bool."""
    interval = f"{'(' if open_low else '['}{low:g}, {high:g}]"
    x = real(name, value, f"a real number in {interval}", error)
    if not math.isfinite(x) or x < low or x > high or (open_low and x == low):
        raise error(f"{name} must be a finite number in {interval}, got {value!r:.60}")
    return x


def flag(name: str, value: object) -> bool:
    """A True/False option; refuses the strings and numbers that ``bool()`` would accept."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ConfigurationError(f"{name} must be True or False, got {type(value).__name__} {value!r}")


def vector(
    name: str,
    value: object,
    size: int | None = None,
    *,
    ndim: int = 1,
    names: Sequence[str] | None = None,
) -> FloatArray:
    """A finite float64 array with ``ndim`` dimensions (the last one of ``size`` if given).

    Refuses text, bools and ``None`` (which NumPy would turn into numbers or objects).
    ``names``: the coordinate of each entry, quoted in the messages (order q = (q_u, q_a)).
    """
    if ndim == 1 and size is not None:
        what = f"{size} finite numbers" + (f" in the order {tuple(names)}" if names else "")
    else:
        what = f"a {ndim}-d array of finite numbers" + (
            f" with {size} columns" if size is not None else ""
        )
    if isinstance(value, (str, bytes, bool, np.bool_)) or value is None:
        raise ConfigurationError(f"{name} must be {what}, got {type(value).__name__} {value!r:.60}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ConfigurationError(f"{name} must be {what}, got {value!r:.60}") from exc
    if np.asarray(value).dtype.kind == "b" or (
        isinstance(value, (list, tuple)) and any(isinstance(x, (bool, np.bool_)) for x in value)
    ):
        raise ConfigurationError(f"{name} must be {what}, not bools, got {value!r:.60}")
    if arr.ndim != ndim or (size is not None and arr.shape[-1] != size):
        if ndim == 1 and size is not None:
            where = f" (coordinates {tuple(names)})" if names else ""
            raise ConfigurationError(f"{name} has shape {arr.shape}; expected ({size},){where}")
        raise ConfigurationError(f"{name} has shape {arr.shape}; expected {what}")
    if not np.all(np.isfinite(arr)):
        bad = [int(i) for i in np.flatnonzero(~np.isfinite(arr.reshape(-1)))]
        where = ", ".join([names[i] for i in bad] if ndim == 1 and names else map(str, bad[:8]))
        raise ConfigurationError(f"{name} has non-finite entries (NaN or inf) at {where}")
    return arr


def state_vector(
    robot: RobotLike, value: object, name: str = "q", size: int | None = None
) -> FloatArray:
    """A robot's vector of ``size`` (default n) finite numbers, coordinates named when size = n.

    The checked form of :meth:`~pidpbc_pin.Robot.check_vector` (which calls it for any
    value that is not already a finite float64 array of the right size).
    """
    size = robot.n if size is None else size
    names = robot.coordinate_names if size == robot.n else None
    return vector(name, value, size, names=names)


def samples(value: object, name: str = "samples") -> int:
    """A number of samples: an integer in [1, :data:`MAX_SAMPLES`]."""
    if not _is_int(value) or value < 1:
        raise ConfigurationError(f"{name} must be a positive integer, got {value!r:.60}")
    if value > MAX_SAMPLES:
        raise ConfigurationError(
            f"{name} = {value} exceeds the limit MAX_SAMPLES = {MAX_SAMPLES} (checked before "
            "allocating; several seeds give more evidence at bounded memory and time)"
        )
    return int(value)


#: Seeds the library draws or derives (``None``, a ``Generator``, a spawned
#: ``SeedSequence``) are below this bound: 32 bits, what every consumer of an integer seed
#: takes (SciPy's ``seed=`` of ``differential_evolution`` goes through the legacy
#: ``RandomState``, which refuses more) and what JSON readers keep exactly.
SEED_BOUND = 2**32


def seed(value: object, name: str = "seed") -> int:
    """The integer seed of ``numpy.random.default_rng`` that ``value`` stands for.

    Every ``seed=`` of the library takes what SPEC 7 lists, and records the integer returned
    here in its result (``report.seed``, ``to_dict()["seed"]``): passing that integer back
    reproduces the result, and it serialises as a plain JSON number.

    * an integer >= 0 (Python or NumPy): itself;
    * ``None``: a fresh seed from the operating system's entropy (below
      :data:`SEED_BOUND`), returned so that the result records it;
    * a :class:`numpy.random.SeedSequence`: its ``entropy`` when that is an integer and the
      sequence has no spawn key and the default pool size (so ``SeedSequence(5)`` is seed
      5: ``default_rng(5)`` builds that very sequence); otherwise the first word of its
      ``generate_state``, a pure function of the sequence (each spawned child gives its own
      seed; the sequence is not changed, so the same sequence twice gives the same result);
    * a :class:`numpy.random.Generator`: one integer below :data:`SEED_BOUND` drawn from
      it, once per call. The generator advances: two calls with the same generator give
      two different results, each reproducible from the generator's state before the call
      (``default_rng(0)`` made afresh gives the same result every time).

    Raises:
        ConfigurationError: anything else (a negative integer, a float, a bool, the legacy
            ``RandomState``, a bare ``BitGenerator``).
    """
    if value is None:
        return int(np.random.SeedSequence().generate_state(1)[0])
    if isinstance(value, np.random.Generator):
        return int(value.integers(0, SEED_BOUND))
    if isinstance(value, np.random.SeedSequence):
        entropy = value.entropy
        if (
            isinstance(entropy, (int, np.integer))
            and not value.spawn_key
            and value.pool_size == np.random.SeedSequence().pool_size
        ):
            return int(entropy)
        return int(value.generate_state(1)[0])
    if not _is_int(value) or value < 0:
        raise ConfigurationError(
            f"{name} must be an integer >= 0, a numpy.random.Generator, a "
            f"numpy.random.SeedSequence or None, got {type(value).__name__} {value!r:.60}"
        )
    return int(value)


@overload
def tolerance(value: object, name: str, default: float) -> float: ...
@overload
def tolerance(value: object, name: str, default: None) -> float | None: ...
def tolerance(value: object, name: str, default: float | None) -> float | None:
    """A relative tolerance: ``None`` (then ``default``) or a real number in (0, 1)."""
    if value is None:
        return default
    if not (_is_real(value) and 0.0 < value < 1.0):  # exact for ints beyond the float range
        raise ConfigurationError(
            f"{name} must be a relative tolerance, a number in (0, 1) such as 1e-3, got "
            f"{type(value).__name__} {value!r:.60}"
        )
    return float(value)


def _bounds_pair(key: str, bounds: object) -> FloatArray:
    try:
        b = np.asarray(bounds, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ConfigurationError(
            f"domain of {key!r} must be a pair (lower, upper) of numbers, got {bounds!r:.60}"
        ) from exc
    if b.shape != (2,):
        raise ConfigurationError(
            f"domain of {key!r} has shape {b.shape}; expected a pair (lower, upper)"
        )
    return b


def _box(value: object, n: int, names: Sequence[str]) -> tuple[FloatArray, FloatArray]:
    accepted = (
        "domain must be None, a box (lower, upper) of two arrays of shape "
        f"({n},), or a dict joint -> (lower, upper)"
    )
    if isinstance(value, (str, bytes)):
        raise ConfigurationError(f"{accepted}; got {type(value).__name__} {value!r:.60}")
    try:
        # a non-iterable raises TypeError here
        arr = [np.asarray(x, dtype=float) for x in cast("Iterable[object]", value)]
    except (TypeError, ValueError, OverflowError) as exc:
        raise ConfigurationError(f"{accepted}; got {value!r:.60}") from exc
    if len(arr) != 2:
        raise ConfigurationError(
            f"domain has {len(arr)} entries; expected a box (lower, upper) of two arrays "
            f"of shape ({n},)"
        )
    for what, x in zip(("lower", "upper"), arr, strict=True):
        if x.shape != (n,):
            raise ConfigurationError(
                f"domain {what} bound has shape {x.shape}; expected ({n},) (coordinates {names})"
            )
    return arr[0].copy(), arr[1].copy()


def centred_domain(robot: LimitedRobotLike, centre: object = None) -> tuple[FloatArray, FloatArray]:
    """The default sampling box (lower, upper), (n,) each, centred on a set point.

    ``centre=None``: :meth:`~pidpbc_pin.Robot.default_domain` (the URDF limits; [-pi, pi]
    for continuous joints and revolute joints without usable limits; +-span for prismatic
    joints without limits). With a set point q* (n,): a coordinate without usable limits
    gets :math:`[q^\\star_i - \\pi, q^\\star_i + \\pi]` (a revolute or continuous joint) or
    :math:`q^\\star_i \\pm` :data:`~pidpbc_pin.robot.DEFAULT_PRISMATIC_SPAN` (a prismatic
    one), so that a q* just past pi (CAD rounding: 3.14159268) still lies inside; a limited
    joint keeps its limits, moved out to q*_i when q*_i lies outside them by at most
    :data:`LIMIT_ROUNDING` relative (a rounded limit), never further.

    This is the one place where a domain defaults: :func:`domain` with ``centre``,
    :func:`~pidpbc_pin.tune_gains`, :meth:`~pidpbc_pin.PIDPBC.check_gains`,
    :func:`~pidpbc_pin.region_of_attraction` use it.
    """
    lo, hi = (np.array(x, dtype=float) for x in robot.default_domain())
    if centre is None:
        return lo, hi
    c = state_vector(robot, centre, "q*")
    span = (hi - lo) / 2.0
    tol = LIMIT_ROUNDING * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))
    lo = np.where((lo - tol <= c) & (c < lo), c, lo)
    hi = np.where((hi < c) & (c <= hi + tol), c, hi)
    # a joint without usable limits: the default box's half-width either side of q*_i
    limited = np.isfinite(robot.position_limits()[0])
    return np.where(limited, lo, c - span), np.where(limited, hi, c + span)


def domain(
    robot: LimitedRobotLike, value: object, centre: object = None
) -> tuple[FloatArray, FloatArray]:
    """A sampling box (lower, upper), two read-only arrays (n,) in the order q = (q_u, q_a).

    ``None``: the default box, :func:`centred_domain` (centred on ``centre``, a set point,
    when given); a pair of arrays of size n; or a dict ``{joint: (lower, upper)}``
    overriding the default box for some joints. ``lower == upper`` fixes a coordinate.
    Bounds must be finite with lower <= upper.
    """
    n, names = robot.n, robot.coordinate_names
    lo, hi = centred_domain(robot, centre)
    if isinstance(value, Mapping):
        for key, bounds in value.items():
            if key not in names:
                raise ConfigurationError(
                    f"domain names unknown joint {key!r}; the coordinates are: "
                    + ", ".join(repr(c) for c in names)
                )
            i = names.index(key)
            lo[i], hi[i] = _bounds_pair(key, bounds)
    elif value is not None:
        lo, hi = _box(value, n, names)
    bad = ~(np.isfinite(lo) & np.isfinite(hi))
    if np.any(bad):
        raise ConfigurationError(
            "domain bounds must be finite; non-finite for "
            + ", ".join(repr(names[i]) for i in np.flatnonzero(bad))
        )
    inverted = lo > hi
    if np.any(inverted):
        raise ConfigurationError(
            "domain lower bound exceeds the upper bound for "
            + ", ".join(
                f"{names[i]!r} ({lo[i]:.4g} > {hi[i]:.4g})" for i in np.flatnonzero(inverted)
            )
        )
    lo.setflags(write=False)
    hi.setflags(write=False)
    return lo, hi


def require_inside(
    robot: LimitedRobotLike, q: FloatArray, box: tuple[FloatArray, FloatArray], what: str = "q*"
) -> None:
    """Raise :class:`~pidpbc_pin.errors.ConfigurationError` unless ``q`` lies in the box,
    naming each coordinate outside with its value and bound at full precision (so that a
    value past a bound by 1e-9 does not read as inside at four digits)."""
    parts = []
    for c, x, low, up in zip(robot.coordinate_names, map(float, q), *box, strict=True):
        if not low <= x <= up:
            side, b = ("below the lower", float(low)) if x < low else ("above the upper", float(up))
            parts.append(f"{c} = {x!r} is {side} bound {b!r} (by {abs(x - b):.3g})")
    if parts:
        raise ConfigurationError(
            f"the domain must contain {what}: " + "; ".join(parts) + " (omit the domain for "
            f"one centred on {what})"
        )


def positive(
    name: str, value: object, error: type[Exception] = ConfigurationError, unit: str = ""
) -> float:
    """A finite, strictly positive real number (not a bool, not text) as a float.

    ``error`` as in :func:`real`; ``unit`` (``"[s]"``, ``"[rad]/[m]"``...) is named in the
    messages: "t_final must be a number > 0 [s], got str 'x'", "t_final must be finite and
    > 0 [s], got -1.0".
    """
    u = f" {unit}" if unit else ""
    x = real(name, value, f"a number > 0{u}", error)
    if not (math.isfinite(x) and x > 0):
        raise error(f"{name} must be finite and > 0{u}, got {value!r:.60}")
    return x
