"""Equilibria a user can choose: the assignable q* of a robot, with their type.

Prop. 2 of Romero et al. 2018 assigns any :math:`q^\\star = (q_u^\\star, q_a^\\star)` with

.. math::

    \\nabla V_u(q_u^\\star) = 0 \\qquad \\text{(eq. (25) [nabvu1])},

q_a* being free. :func:`equilibria` lists the roots of eq. (25) within the joint limits
(one period :math:`(-\\pi, \\pi]` of a continuous joint or of a revolute one without limits),
each with its type from the Hessian :math:`\\nabla^2 V_{uu}(q_u^\\star)`
(:meth:`~pidpbc_pin.Robot.potential_hessian`): a
**minimum** of V_u (all eigenvalues > h: a pendulum *hanging*), a **maximum** (all < -h:
*upright*), a **saddle** (both signs), or **degenerate** (an eigenvalue within h of 0), h
being :data:`~pidpbc_pin._equilibrium.HESSIAN_ZERO_RTOL` = 1e-6 times the largest Hessian
entry over the starts. A root counts when :math:`|\\nabla V_u(q_u^\\star)|` is at most
``equilibrium_tol`` (default :data:`~pidpbc_pin.controller.EQUILIBRIUM_TOLERANCE` = 1e-8)
times :meth:`~pidpbc_pin.Robot.gradient_scale`, the test :class:`~pidpbc_pin.PIDPBC` applies,
so that every entry listed is accepted as ``q_star``.

The roots come from a seeded multi-start root find (:mod:`pidpbc_pin._equilibrium`: a grid
of 64 starts over the default domain for s <= 3, Latin-hypercube samples beyond;
``scipy.optimize.root`` (hybr) with the analytical Hessian, Levenberg-Marquardt where it
fails; roots closer than 1e-6 [rad or m] merged), the same root find that
``PIDPBC(..., "nearest")`` and :func:`nearest_equilibrium` use. A coordinate along which V_u
is constant on every start (no gravity along it: a cart on a level rail) is reported as
*flat* instead of giving one spurious root per start: every value of it is an equilibrium.

>>> import pidpbc_pin as pp
>>> table = pp.equilibria(pp.load_model("inertia_wheel_pendulum"))
>>> [e.label for e in table]
['minimum (hanging)', 'maximum (upright)']
>>> [float(x) for x in table[1].q_star]  # pass table[1] as q_star
[0.0, 0.0]
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, fields
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, DTypeLike

from .. import _equilibrium, validation
from .._equilibrium import DEDUP_TOL, Search, Stationary
from ..controller import EQUILIBRIUM_TOLERANCE, ROOT_XTOL
from ..errors import ConfigurationError, EquilibriumError, full_precision
from ..protocols import FloatArray
from ..reports import Result, Table, domain_text
from ..robot import Robot, require_robot
from ._types import fields_of

__all__ = ["Equilibrium", "EquilibriumTable", "equilibria", "nearest_equilibrium"]

_KINDS = ("minimum", "maximum", "saddle", "degenerate", "flat")
#: The fields an :class:`EquilibriumTable` copies from the root find's record: all but the
#: roots (its entries), the flat coordinates (it names them) and q_a (given).
_FROM_SEARCH = [f.name for f in fields(Search) if f.name not in ("roots", "flat", "q_a")]


@dataclass(frozen=True, repr=False, eq=False)
class Equilibrium(Result):
    """One assignable equilibrium q* = (q_u*, q_a*) (eq. (25) [nabvu1]) and its type.

    Passes as ``q_star`` wherever one is taken (``np.asarray(e)``, ``list(e)``, ``len(e)``
    and ``e[i]`` are those of :attr:`q_star`): ``pp.PIDPBC(robot, gains,
    pp.equilibria(robot)[1])``, ``pp.LQR(robot, e)``, ``setpoints=[(5.0, e)]``.

    Attributes:
        q_star: the equilibrium (n,), order :attr:`coordinate_names` [rad or m], read-only.
        kind: ``"minimum"``, ``"maximum"``, ``"saddle"``, ``"degenerate"`` or ``"flat"``
            (of V_u, from its Hessian).
        word: the kind in a user's words: ``"hanging"``, ``"upright"`` (a pendulum),
            ``"stable"``, ``"unstable"``...
        residual: :math:`|\\nabla V_u(q_u^\\star)|` [N m or N].
        tolerance: the tolerance it met [N m or N].
        eigenvalues: eigenvalues of the Hessian of V_u over the coordinates that are not
            flat, ascending [N m/rad or N/m], read-only.
        flat: the unactuated coordinates along which V_u is constant (any value of them is
            an equilibrium).
        robot_name, coordinate_names: the robot's; s: its number of unactuated coordinates.
    """

    q_star: FloatArray
    kind: str
    word: str
    residual: float
    tolerance: float
    eigenvalues: FloatArray
    flat: tuple[str, ...]
    robot_name: str
    coordinate_names: tuple[str, ...]
    s: int

    @property
    def q_u(self) -> FloatArray:
        """q_u* (s,) [rad or m]."""
        return self.q_star[: self.s]

    @property
    def q_a(self) -> FloatArray:
        """q_a* (m,) [rad or m]."""
        return self.q_star[self.s :]

    @property
    def label(self) -> str:
        """``"maximum (upright)"``: the type and its word."""
        return f"{self.kind} ({self.word})"

    @property
    def phrase(self) -> str:
        """``"a maximum (upright) of V_u"``: the type in a sentence."""
        return _equilibrium.phrase(self.kind, self.word)

    def __array__(self, dtype: DTypeLike | None = None, copy: bool | None = None) -> np.ndarray:
        return np.array(self.q_star, dtype=float if dtype is None else dtype)

    # q* as a sequence of n numbers, so that an entry goes wherever a q_star does
    # (``setpoints=[(t, entry)]``, ``list(entry)``)
    def __len__(self) -> int:
        return len(self.q_star)

    def __getitem__(self, i: int) -> float:
        return float(self.q_star[i])

    def __iter__(self) -> Iterator[float]:
        return iter(self.q_star.tolist())

    # ------------------------------------------------------------------ Result hooks
    def _title(self) -> str:
        return f"Equilibrium of robot {self.robot_name!r}: {self.phrase}"

    def _lines(self) -> list[str]:
        out = [
            f"q* = {full_precision(self.q_star)} (order {', '.join(self.coordinate_names)})",
            f"|grad V_u(q_u*)| = {self.residual:.3g} <= tolerance {self.tolerance:.3g} "
            "(eq. (25) [nabvu1])",
            "Hessian eigenvalues of V_u: " + _eigen_text(self.eigenvalues),
        ]
        if self.flat:
            out.append(f"V_u is constant along {', '.join(self.flat)}: any value is an equilibrium")
        return out

    def _repr_items(self) -> list[str]:
        return [
            repr(self.robot_name),
            self.label,
            f"q_star={np.array2string(self.q_star, precision=6, separator=', ')}",
        ]

    def _content(self) -> dict[str, object]:
        return _entry_content(self)


def _entry_content(e: Equilibrium) -> dict[str, object]:
    """An entry's own ``to_dict`` entries (also the rows of :class:`EquilibriumTable`;
    ``to_dict`` writes the tuples as lists)."""
    return fields_of(e, "q_star", "kind", "word", "residual", "tolerance", "eigenvalues", "flat")


def _eigen_text(lam: FloatArray) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in lam) + "]" if lam.size else "none (all flat)"


@dataclass(frozen=True, repr=False, eq=False)
class EquilibriumTable(Result, Sequence[Equilibrium]):
    """The assignable equilibria of a robot (:func:`equilibria`): a sequence of
    :class:`Equilibrium`, by increasing V_u (a pendulum: hanging first, upright last).

    ``table[i]``, ``len(table)``, ``for e in table`` (a ``collections.abc.Sequence``);
    :meth:`of_kind`; ``print(table)`` shows them with q* at full precision, to paste back as
    ``q_star``.

    Attributes:
        entries: the equilibria.
        q_a: the q_a* of every entry (m,).
        flat: unactuated coordinates along which V_u is constant.
        box: (lower, upper) (s,) each: where the starts were placed [rad or m].
        starts: number of starts; method: ``"grid"`` or ``"latin hypercube"``; seed.
        tolerance: on :math:`|\\nabla V_u|` [N m or N]; hessian_tolerance: h [N m/rad or N/m].
        evaluations: gradient evaluations of the search; failed: starts that reached no root.
        robot_name, coordinate_names.
    """

    entries: tuple[Equilibrium, ...]
    q_a: FloatArray
    flat: tuple[str, ...]
    box: tuple[FloatArray, FloatArray]
    starts: int
    method: str
    seed: int
    tolerance: float
    hessian_tolerance: float
    evaluations: int
    failed: int
    robot_name: str
    coordinate_names: tuple[str, ...]

    @overload
    def __getitem__(self, i: int) -> Equilibrium: ...
    @overload
    def __getitem__(self, i: slice) -> tuple[Equilibrium, ...]: ...
    def __getitem__(self, i: int | slice) -> Equilibrium | tuple[Equilibrium, ...]:
        return self.entries[i]

    def __len__(self) -> int:
        return len(self.entries)

    def of_kind(self, kind: str) -> tuple[Equilibrium, ...]:
        """The entries of one type (``"minimum"``, ``"maximum"``, ``"saddle"``,
        ``"degenerate"``, ``"flat"``)."""
        if kind not in _KINDS:
            raise ConfigurationError(f"kind must be one of {', '.join(_KINDS)}, got {kind!r}")
        return tuple(e for e in self.entries if e.kind == kind)

    # ------------------------------------------------------------------ Result hooks
    def _title(self) -> str:
        names = ", ".join(self.coordinate_names[: len(self.box[0])])
        return (
            f"Equilibria of robot {self.robot_name!r}: {len(self)} assignable q_u* ({names}) "
            f"with grad V_u(q_u*) = 0 (eq. (25) [nabvu1]), q_a* = {full_precision(self.q_a)}"
        )

    def _lines(self) -> list[str]:
        out = []
        if self.flat:
            out.append(
                f"V_u is constant along {', '.join(self.flat)} (flat): any value is an "
                "equilibrium; the entries hold it at 0"
            )
        if not self.entries:
            out.append("no root of grad V_u within the joint limits: no assignable equilibrium")
        out += _same_poses(self)
        return out

    def _table(self) -> Table | None:
        if not self.entries:
            return None
        qu = self.coordinate_names[: len(self.box[0])]  # the unactuated coordinates
        rows = tuple(
            (
                str(i),
                e.label,
                *(f"{x:.6g}" for x in e.q_u),
                f"{e.residual:.2g}",
                _eigen_text(e.eigenvalues),
                full_precision(e.q_star),
            )
            for i, e in enumerate(self.entries)
        )
        head = ("#", "type of V_u", *qu, "|grad V_u|", "Hessian eigenvalues", "q* (pass as q_star)")
        return Table(head, rows)

    def _footer(self) -> list[str]:
        seed = f", seed {self.seed}" if self.method != "grid" else ""
        s = len(self.box[0])
        zero = f"; Hessian eigenvalues within {self.hessian_tolerance:.3g} of 0 count as 0"
        return [
            f"Multi-start root find: {self.starts} starts ({self.method}{seed}) over "
            f"{domain_text(self.coordinate_names[:s], self.box)}; scipy.optimize.root (hybr) "
            f"with the analytical Hessian; {self.evaluations} gradient evaluations, "
            f"{self.failed} starts reached no root. Tolerance |grad V_u| <= "
            f"{self.tolerance:.3g}; roots within {DEDUP_TOL:g} merged"
            f"{zero if len(self.flat) < s else ''}. Evidence on the starts, not a proof."
        ]

    def _repr_items(self) -> list[str]:
        kinds = ", ".join(e.label for e in self.entries) or "none"
        return [repr(self.robot_name), f"{len(self)} equilibria: {kinds}"]

    def _content(self) -> dict[str, object]:
        return {
            **fields_of(self, "q_a", "flat"),
            "entries": [_entry_content(e) for e in self.entries],
            "box": {"lower": self.box[0], "upper": self.box[1]},
            **fields_of(self, *(k for k in _FROM_SEARCH if k != "box")),
        }


def _same_poses(table: EquilibriumTable) -> list[str]:
    """Lines naming entries 2 pi apart on a revolute joint (the same pose, two q*)."""
    out = []
    for (i, a), (j, b) in itertools.combinations(enumerate(table.entries), 2):
        d = np.abs(a.q_u - b.q_u)
        far = np.flatnonzero(d > DEDUP_TOL)
        if far.size and np.all(np.abs(d[far] - 2 * np.pi) <= 1e-6):
            names = ", ".join(table.coordinate_names[k] for k in far)
            out.append(
                f"entries {i} and {j} are the same pose ({names} 2 pi apart within the "
                "joint limits), two distinct q* for the controller"
            )
    return out


def _check(
    robot: object, equilibrium_tol: object, starts: object, seed: object
) -> tuple[float, int, int]:
    """The arguments checked: (absolute tolerance on |grad V_u| [N m or N], starts, seed)."""
    robot = require_robot(robot)
    tol = validation.tolerance(equilibrium_tol, "equilibrium_tol", EQUILIBRIUM_TOLERANCE)
    return tol * robot.gradient_scale(), validation.samples(starts, "starts"), validation.seed(seed)


def _entry(robot: Robot, root: Stationary, q_a: FloatArray, found: Search) -> Equilibrium:
    q = np.concatenate([root.q_u, q_a])
    q.setflags(write=False)
    return Equilibrium(
        q,
        root.kind,
        root.word,
        root.residual,
        found.tolerance,
        root.eigenvalues,
        tuple(robot.coordinate_names[i] for i in found.flat),
        robot.name,
        robot.coordinate_names,
        robot.s,
    )


def equilibria(
    robot: Robot,
    q_a: ArrayLike | None = None,
    *,
    equilibrium_tol: float = EQUILIBRIUM_TOLERANCE,
    starts: int = _equilibrium.STARTS,
    seed: int = 0,
) -> EquilibriumTable:
    """The assignable equilibria of ``robot`` within its joint limits, with their type.

    Every root of :math:`\\nabla V_u(q_u, q_a^\\star) = 0` (eq. (25) [nabvu1]) that the seeded
    multi-start root find reaches (module docstring), with its type from the Hessian of V_u,
    its residual and the full q* = (q_u*, q_a*).

    Args:
        robot: a :class:`~pidpbc_pin.Robot`.
        q_a: the q_a* of every entry (m,) [rad or m] (default 0); under A4 it does not move
            q_u*.
        equilibrium_tol: relative tolerance on :math:`|\\nabla V_u|`, as
            :class:`~pidpbc_pin.PIDPBC`'s (times :meth:`~pidpbc_pin.Robot.gradient_scale`).
        starts: number of starts of the root find (64: a grid of 64, 8 x 8 or 4 x 4 x 4
            points for s = 1, 2, 3).
        seed: of the Latin-hypercube starts (s >= 4; a grid needs none).

    Returns:
        An :class:`EquilibriumTable`, by increasing V_u.

    Raises:
        ConfigurationError: bad arguments.
    """
    tol_abs, starts, seed = _check(robot, equilibrium_tol, starts, seed)
    qa = np.zeros(robot.m) if q_a is None else validation.state_vector(robot, q_a, "q_a", robot.m)
    found = _equilibrium.search(
        robot, qa, tol_abs=tol_abs, xtol=ROOT_XTOL, starts=starts, seed=seed
    )
    entries = tuple(_entry(robot, r, qa, found) for r in found.roots)
    qa.setflags(write=False)
    return EquilibriumTable(
        entries,
        qa,
        tuple(robot.coordinate_names[i] for i in found.flat),
        robot_name=robot.name,
        coordinate_names=robot.coordinate_names,
        **{k: getattr(found, k) for k in _FROM_SEARCH},
    )


def nearest_equilibrium(
    robot: Robot,
    guess: ArrayLike,
    *,
    equilibrium_tol: float = EQUILIBRIUM_TOLERANCE,
    starts: int = _equilibrium.STARTS,
    seed: int = 0,
) -> Equilibrium:
    """The assignable q* nearest to a guess, with its type: what
    ``PIDPBC(robot, gains, "nearest", q_star_guess=guess)`` assigns.

    The guess is a whole q (n,), whose q_a part becomes q_a*, or q_u only (s,), with q_a* = 0.
    The candidates are the root that the root find (``hybr``) reaches from the guess, kept
    when within the joint limits, and every entry of :func:`equilibria` (moved by multiples
    of 2 pi on angles without limits to lie nearest the guess); the nearest in the Euclidean
    distance over q_u [rad or m] wins. A flat coordinate keeps the guess's value.

    >>> import pidpbc_pin as pp
    >>> e = pp.nearest_equilibrium(pp.load_model("cart_pole"), [3.0, 0.0])
    >>> e.label, float(e.q_star[0]) == float(np.pi)
    ('minimum (hanging)', True)

    Raises:
        EquilibriumError: no root of eq. (25) [nabvu1] meets the tolerance.
        ConfigurationError: bad arguments (a guess of neither n nor s numbers).
    """
    tol_abs, starts, seed = _check(robot, equilibrium_tol, starts, seed)
    g = validation.vector("guess", guess)
    if g.size == robot.s and robot.s != robot.n:
        g = np.concatenate([g, np.zeros(robot.m)])
    g = validation.state_vector(robot, g, "guess")
    found = _equilibrium.nearest(
        robot, g, tol_abs=tol_abs, xtol=ROOT_XTOL, starts=starts, seed=seed
    )
    if found is None:
        raise EquilibriumError(
            f"no root of grad V_u(q_u) = 0 (eq. (25) [nabvu1]) near q_u = "
            f"{full_precision(g[: robot.s])} nor within the joint limits meets the tolerance "
            f"{tol_abs:.3g}: the robot has no assignable equilibrium at q_a* = "
            f"{full_precision(g[robot.s :])}"
        )
    root, search = found
    return _entry(robot, root, g[robot.s :], search)
