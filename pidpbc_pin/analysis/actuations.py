"""Which choices of actuated joints put a robot in the class of Romero et al. 2018?

:func:`find_actuations` runs the checker (:func:`~pidpbc_pin.check_assumptions`, A1-A4, A6,
A8, A9) on every admissible set of actuated joints of one mechanism and tabulates the
verdicts: the in-class choices, and for the others the first failed assumption with its
residual and worst configuration.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from .. import validation
from ..assumptions import IN_CLASS, AssumptionReport, check_assumptions
from ..errors import ActuationError, ConfigurationError, PidPbcError
from ..ida.verdict import ida_verdict
from ..models import bundled_models, load_model
from ..protocols import SeedLike
from ..reports import Result, Table, jsonable
from ..robot import Robot
from ._types import fields_of

__all__ = ["MAX_SUBSETS", "ActuationChoice", "ActuationTable", "find_actuations"]

#: Largest number of actuation subsets :func:`find_actuations` checks in one call.
MAX_SUBSETS = 4096
#: What a choice of actuation keeps of the robot it is made on (Robot's keywords).
_KEPT = ("gravity", "springs", "urdf_xml", "package_dirs", "name", "source")
#: first_failure, residual, tolerance, worst_q and message of an :class:`ActuationChoice`
_Verdict = tuple[str | None, float, float, np.ndarray | None, str]
#: A sampling box per joint name, ``{joint: (lower, upper)}``
_JointBox = Mapping[str, Sequence[float]]


@dataclass(frozen=True)
class ActuationChoice:
    """One set of actuated joints and the checker's verdict on it.

    Attributes:
        actuated: the actuated joints, in tree order.
        coordinate_names: the resulting order q = (q_u, q_a).
        in_class: A1-A4 and A6 hold on the samples.
        failed: names of the assumptions that fail (A8 and A9 included), in order.
        first_failure: the first of A1-A4, A6 that fails, or ``None`` when in class.
        residual, tolerance: of ``first_failure`` (``nan`` when in class).
        worst_q: configuration where ``first_failure`` is worst (``None`` if structural or
            in class).
        message: the checker's message on ``first_failure`` (or on A8 and A9 when in class).
        report: the full :class:`~pidpbc_pin.AssumptionReport` (``None`` if the robot could
            not be built with this choice; ``message`` then says why).
        idapbc: whether the IDA-PBC conditions hold at q = 0
            (:func:`~pidpbc_pin.check_idapbc`): ``"holds (q_r = J)"`` or ``"fails
            <condition>: <message>"`` (``"-"`` when the robot could not be built).
    """

    actuated: tuple[str, ...]
    coordinate_names: tuple[str, ...]
    in_class: bool
    failed: tuple[str, ...]
    first_failure: str | None
    residual: float
    tolerance: float
    worst_q: np.ndarray | None
    message: str
    report: AssumptionReport | None
    idapbc: str = "-"

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable summary (without the full report; NaN written as ``None``)."""
        return jsonable(fields_of(self, *(f.name for f in fields(self) if f.name != "report")))


@dataclass(frozen=True, repr=False)
class ActuationTable(Result):
    """Result of :func:`find_actuations`: one :class:`ActuationChoice` per subset, in order
    of size then tree order.

    Attributes:
        robot_name: the robot.
        joints: its movable joints, tree order.
        candidates: the joints that were allowed to be actuated.
        max_actuated: largest subset size tried.
        samples, seed: of every checker run (the default domain of each choice, or
            ``domain``).
        choices: the rows.

    Summaries, ``to_dict`` and ``to_json`` come from :class:`~pidpbc_pin.reports.Result`;
    its ``coordinate_names`` is ``None`` (each choice has its own order).
    """

    _css = "pidpbc-actuations"

    robot_name: str
    joints: tuple[str, ...]
    candidates: tuple[str, ...]
    max_actuated: int
    samples: int
    seed: int
    choices: tuple[ActuationChoice, ...]

    def __iter__(self) -> Iterator[ActuationChoice]:
        return iter(self.choices)

    def __len__(self) -> int:
        return len(self.choices)

    @property
    def in_class(self) -> list[ActuationChoice]:
        """The choices that put the robot in the class."""
        return [c for c in self.choices if c.in_class]

    # ------------------------------------------------------------------ Result hooks
    def _coordinate_names(self) -> tuple[str, ...] | None:
        return None

    def _repr_items(self) -> list[str]:
        return [
            repr(self.robot_name),
            f"{len(self.choices)} subsets",
            f"{len(self.in_class)} in class",
            f"samples={self.samples}",
            f"seed={self.seed}",
        ]

    def _row(self, c: ActuationChoice) -> tuple[str, str, str, str]:
        joints = ", ".join(c.actuated)
        if c.report is None:  # the robot could not be built with this choice
            return (joints, "no", "-", c.message)
        if c.in_class:
            extra = ", ".join(f"{a} {'yes' if c.report[a].holds else 'no'}" for a in ("A8", "A9"))
            return (joints, "yes", "-", extra)
        q = "" if c.worst_q is None else np.array2string(c.worst_q, precision=3, separator=", ")
        failure = f"{c.first_failure}: {c.residual:.3g} > {c.tolerance:.3g}"
        return (joints, "no", failure, c.message + (f" at q = {q}" if q else ""))

    def _title(self) -> str:
        return (
            f"Actuation choices of {self.robot_name!r}: {len(self.joints)} movable joints "
            f"({', '.join(self.joints)}), subsets of 1 to {self.max_actuated} of "
            f"{', '.join(self.candidates)}"
        )

    def _table(self) -> Table:
        head = ("actuated", "in class", "first failure", "details", "IDA-PBC")
        rows = tuple((*self._row(c), c.idapbc.partition(": ")[0]) for c in self.choices)
        return Table(head, rows, verdict=1)

    def _footer(self) -> list[str]:
        return [
            f"{len(self.choices)} subsets checked, {len(self.in_class)} in the class "
            f"(A1-A4, A6). Evidence on {self.samples} seeded samples (seed {self.seed}) per "
            "choice; not a proof. IDA-PBC: pp.check_idapbc at q = 0."
        ]

    def _content(self) -> dict[str, object]:
        return {
            **fields_of(self, "samples", "seed", "joints", "candidates", "max_actuated"),
            "in_class": [c.actuated for c in self.in_class],
            "choices": [c.to_dict() for c in self.choices],
        }


def subset_count(joints: int, max_actuated: int) -> int:
    """Number of actuation subsets of 1 to ``max_actuated`` of ``joints`` joints:
    :math:`\\sum_{k=1}^{K} \\binom{n}{k}`."""
    return sum(math.comb(joints, k) for k in range(1, max_actuated + 1))


def _base_robot(urdf_or_robot: Robot | str | os.PathLike[str]) -> Robot:
    """A Robot of the mechanism (with any actuation) from a Robot, a bundled model name, a
    URDF path or an XML string."""
    if isinstance(urdf_or_robot, Robot):
        return urdf_or_robot
    if isinstance(urdf_or_robot, os.PathLike):
        urdf_or_robot = os.fspath(urdf_or_robot)
    if not isinstance(urdf_or_robot, str):
        raise ConfigurationError(
            "find_actuations takes a pidpbc_pin.Robot, a bundled model name, a URDF path or "
            f"an XML string; got {type(urdf_or_robot).__name__}"
        )
    if urdf_or_robot in bundled_models() and not os.path.exists(urdf_or_robot):
        return load_model(urdf_or_robot)
    try:  # the URDF's <transmission> elements, if it has any
        return Robot.from_urdf(urdf_or_robot)
    except ActuationError as exc:  # none: the error lists the movable joints
        if not exc.valid_joints:
            raise ConfigurationError(
                f"cannot list the movable joints: {exc}; pass a pidpbc_pin.Robot instead"
            ) from exc
        joints = exc.valid_joints
    if len(joints) < 2:
        raise ConfigurationError(
            f"the robot has {len(joints)} movable joint(s): an underactuated choice needs at "
            "least one actuated and one unactuated joint"
        )
    return Robot.from_urdf(urdf_or_robot, [joints[0]])


def _with_actuation(base: Robot, actuated: Sequence[str]) -> Robot:
    """The mechanism of ``base`` (its own copy of the model) with other actuated joints."""
    return Robot(base.model, list(actuated), **{k: getattr(base, k) for k in _KEPT})


def _choice(
    base: Robot, actuated: tuple[str, ...], samples: int, seed: int, domain: _JointBox | None
) -> ActuationChoice:
    """The checker's verdict on one choice of actuated joints."""
    nan = float("nan")
    try:
        robot = _with_actuation(base, actuated)
        report = check_assumptions(robot, samples=samples, seed=seed, domain=domain)
    except PidPbcError as exc:
        if isinstance(exc, ConfigurationError) and domain is not None:
            raise
        return ActuationChoice(actuated, (), False, (), None, nan, nan, None, str(exc), None)
    failed = tuple(r.name for r in report.failed())
    ida = ida_verdict(robot, samples=samples, seed=seed)[1]
    first = next((report[a] for a in IN_CLASS if not report[a].holds), None)
    a89 = "; ".join(f"{a}: {report[a].message}" for a in ("A8", "A9"))
    verdict: _Verdict = (
        (None, nan, nan, None, a89)
        if first is None
        else (first.name, first.residual, first.tolerance, first.worst_q, first.message)
    )
    names = robot.coordinate_names
    return ActuationChoice(actuated, names, first is None, failed, *verdict, report, ida)


def find_actuations(
    urdf_or_robot: Robot | str | os.PathLike[str],
    max_actuated: int | None = None,
    samples: int = 64,
    seed: SeedLike = 0,
    *,
    candidates: Sequence[str] | None = None,
    domain: Mapping[str, Sequence[float]] | None = None,
) -> ActuationTable:
    """Check every admissible set of actuated joints of a mechanism against the class.

    The subsets are all sets of 1 to ``max_actuated`` joints taken from ``candidates`` (the
    movable joints; fixed joints are merged by Pinocchio and never counted), never all of
    the robot's joints (that would be fully actuated). Each is checked by
    :func:`~pidpbc_pin.check_assumptions` with the same ``samples`` and ``seed``.

    **Cost.** With c candidate joints and K = ``max_actuated`` the number of subsets is
    :math:`N = \\sum_{k=1}^{K} \\binom{c}{k}` (:func:`subset_count`; :math:`2^c - 2` for all
    of them when every joint is a candidate), and each costs one checker run, which grows
    linearly with ``samples`` and about quadratically with the number of joints n (its
    Pinocchio derivative calls are O(n) each, times n coordinates). So the total is about
    :math:`N \\cdot \\text{samples} \\cdot n^2`, exponential in c: it is capped at
    :data:`MAX_SUBSETS` subsets.

    Args:
        urdf_or_robot: a :class:`~pidpbc_pin.Robot` (its gravity and springs are kept), the
            name of a bundled model, a URDF path or an XML string.
        max_actuated: largest number of actuated joints (1 to n - 1; default n - 1).
        samples, seed: of each checker run (``seed`` as for
            :func:`~pidpbc_pin.check_assumptions`: a Generator is drawn from once, and every
            choice is checked on the same samples).
        candidates: joints allowed to be actuated (default: every movable joint).
        domain: sampling box per joint name, ``{joint: (lower, upper)}`` (a dict, so that it
            means the same for every coordinate order); default: each choice's default
            domain.

    Returns:
        An :class:`ActuationTable` (text, HTML in Jupyter, ``to_dict``); its ``in_class``
        lists the choices in the class.

    Raises:
        ConfigurationError: more than :data:`MAX_SUBSETS` subsets (the message gives the
            count and how to narrow it), a bad ``max_actuated``, ``candidates`` or
            ``domain``, fewer than two movable joints.
    """
    samples, seed = validation.samples(samples), validation.seed(seed)
    base = _base_robot(urdf_or_robot)
    joints = tuple(base.joint_names)
    n = len(joints)
    wanted = joints if candidates is None else candidates
    wanted = [wanted] if isinstance(wanted, str) else list(wanted)
    if not wanted or any(j not in joints for j in wanted):
        raise ConfigurationError(
            f"candidates must be movable joints of {base.name!r}, got {candidates!r}; "
            "its movable joints are: " + ", ".join(joints)
        )
    cand = tuple(j for j in joints if j in wanted)
    top = min(len(cand), n - 1)
    kmax = top if max_actuated is None else validation.integer("max_actuated", max_actuated)
    if not 1 <= kmax <= top:
        raise ConfigurationError(
            f"max_actuated must be an integer from 1 to {top} ({n} movable joints, "
            f"{len(cand)} candidates, never all joints actuated), got {max_actuated!r}"
        )
    if domain is not None and not isinstance(domain, Mapping):
        raise ConfigurationError(
            "domain must be a dict {joint: (lower, upper)} (its meaning must not depend on "
            f"the coordinate order, which changes with the actuation); got {domain!r}"
        )
    count = subset_count(len(cand), kmax)
    if count > MAX_SUBSETS:
        fits = max(k for k in range(1, top + 1) if subset_count(len(cand), k) <= MAX_SUBSETS)
        raise ConfigurationError(
            f"{len(cand)} candidate joints with up to {kmax} actuated give {count} "
            f"subsets, more than the cap of {MAX_SUBSETS}: pass max_actuated={fits} "
            f"({subset_count(len(cand), fits)} subsets) or fewer candidates=[...]"
        )
    choices = tuple(
        _choice(base, subset, samples, seed, domain)
        for k in range(1, kmax + 1)
        for subset in itertools.combinations(cand, k)
    )
    return ActuationTable(base.name, joints, cand, kmax, samples, seed, choices)
