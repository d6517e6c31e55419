"""Typed contracts between the rooms: what the viz, the batch layer and the engine read of a
robot and of a trajectory.

:class:`~pidpbc_pin.robot.Robot` and :class:`~pidpbc_pin.simulation.Trajectory` satisfy
them. :class:`TrajectoryLike` is all the plots and the 3-D playback need of a motion, so a
trajectory recorded on hardware (any object with ``t`` and ``q``) plots like a simulated
one; where the kinematics are needed (playback, camera fitting) a
:class:`~pidpbc_pin.robot.Robot` itself is asked for. The
controller's contract is :class:`pidpbc_pin.simulation.Controller`. All arrays are NumPy
float64, coordinates in the paper's order q = (q_u, q_a).

The protocols are ``runtime_checkable``: ``isinstance(x, TrajectoryLike)`` checks that the
members exist (not their types).

>>> import pidpbc_pin as pp
>>> from pidpbc_pin.protocols import RobotLike
>>> isinstance(pp.load_model("cart_pendulum_incline"), RobotLike)
True
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Protocol, TypeAlias, Union, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._lazy import lazy_type

__all__ = [
    "ArrayLike",
    "ComplexArray",
    "DomainLike",
    "FloatArray",
    "IntArray",
    "LimitedRobotLike",
    "RobotLike",
    "SeedLike",
    "TorqueLimits",
    "TrajectoryLike",
]

#: A NumPy float64 array: what every function of the library returns (and what the hot
#: paths take unchecked). User inputs that are converted are :data:`ArrayLike`.
FloatArray: TypeAlias = NDArray[np.float64]

#: A NumPy complex128 array (eigenvalues, poles [1/s]).
ComplexArray: TypeAlias = NDArray[np.complex128]

#: A NumPy array of indices (``numpy.intp``), e.g. :attr:`Robot.velocity_index
#: <pidpbc_pin.Robot.velocity_index>`.
IntArray: TypeAlias = NDArray[np.intp]

#: A sampling domain as the checks accept it (:func:`pidpbc_pin.validation.domain`):
#: ``None`` (the robot's :meth:`~pidpbc_pin.Robot.default_domain`), a box
#: ``(lower, upper)`` of two arrays (n,) in the order q = (q_u, q_a), or a mapping
#: ``{joint: (lower, upper)}`` overriding the default box for some joints [rad] or [m].
DomainLike: TypeAlias = Mapping[str, ArrayLike] | ArrayLike | None

if TYPE_CHECKING:
    #: A seed as every ``seed=`` of the library takes it (SPEC 7): an integer >= 0, a
    #: ``numpy.random.Generator`` (drawn from once per call), a ``numpy.random.SeedSequence``,
    #: or ``None`` (fresh entropy); :func:`pidpbc_pin.validation.seed` turns it into the
    #: integer that results record.
    SeedLike: TypeAlias = (
        int | np.integer[Any] | np.random.Generator | np.random.SeedSequence | None
    )
else:  # numpy.random takes 70 ms to import: it is imported by the first seeded call
    SeedLike = Union[  # noqa: UP007 - on 3.10 `|` refuses a lazy_type
        int,
        np.integer[Any],
        lazy_type("numpy.random", "Generator"),
        lazy_type("numpy.random", "SeedSequence"),
        None,
    ]

#: Bounds of the actuated forces [N] or [N m] as ``simulate(..., torque_limits=...)`` and
#: the discrete stepper take them: ``None`` (none), ``"urdf"`` (the URDF's ``<limit effort>``
#: of the actuated joints), a bound b (scalar or (m,)) meaning [-b, b], or a pair
#: ``(lower, upper)`` of (m,) arrays.
TorqueLimits: TypeAlias = str | ArrayLike | tuple[ArrayLike, ArrayLike] | None


@runtime_checkable
class RobotLike(Protocol):
    """Sizes and names of a robot: what the plots, the batch tables and the engine's
    bookkeeping read.

    Attributes:
        name: the robot's name.
        n: number of degrees of freedom (coordinates).
        s: number of unactuated coordinates q_u.
        m: number of actuated coordinates q_a (n = s + m).
        coordinate_names: joint name of each coordinate, (n,), in (q_u, q_a) order.
        actuated_joints: the m actuated joints, in the order of q_a.
        joint_kinds: ``"revolute"``, ``"continuous"`` or ``"prismatic"`` per coordinate,
            which says whether it is an angle [rad] or a length [m].
    """

    @property
    def name(self) -> str: ...

    @property
    def n(self) -> int: ...

    @property
    def s(self) -> int: ...

    @property
    def m(self) -> int: ...

    @property
    def coordinate_names(self) -> tuple[str, ...]: ...

    @property
    def actuated_joints(self) -> tuple[str, ...]: ...

    @property
    def joint_kinds(self) -> tuple[str, ...]: ...


class LimitedRobotLike(RobotLike, Protocol):
    """A robot with its joint limits: what the domain checks of :mod:`pidpbc_pin.validation`
    read (a :class:`~pidpbc_pin.Robot` is one)."""

    def default_domain(self) -> tuple[FloatArray, FloatArray]: ...

    def position_limits(self) -> tuple[FloatArray, FloatArray]: ...


@runtime_checkable
class TrajectoryLike(Protocol):
    """A sampled motion: what the plots and the playback read of a trajectory.

    Only ``t`` and ``q`` are required. The other signals are read with ``getattr`` where a
    plot shows them and may be absent or ``None``: ``v`` (N, n) [rad/s or m/s], ``u`` or
    ``tau`` (N, m) [N or N m], ``K`` (N, m, m), ``H_d`` and ``U`` (N,) [J], ``q_star``
    (N, n), ``coordinate_names`` (n,), ``status``, ``robot_name``, and ``controller`` (whose
    ``robot`` and ``lyapunov`` are used when present).

    Attributes:
        t: sample times [s], (N,), non-decreasing (a set-point change repeats an instant).
        q: configurations [rad or m], (N, n), in (q_u, q_a) order.
    """

    @property
    def t(self) -> FloatArray: ...

    @property
    def q(self) -> FloatArray: ...
