"""The root find of eq. (25) [nabvu1], the assignable equilibria
:math:`\\nabla V_u(q_u^\\star) = 0`.

One implementation serves :class:`~pidpbc_pin.PIDPBC` (``q_star="nearest"`` and the nearest
equilibrium an :class:`~pidpbc_pin.EquilibriumError` offers) and
:mod:`pidpbc_pin.analysis.equilibria` (:func:`~pidpbc_pin.equilibria`,
:func:`~pidpbc_pin.nearest_equilibrium`), which builds its listing on :func:`search`.

**Search** (:func:`search`), with q_a fixed at q_a*:

1. *Starts*: a grid of k points per unactuated coordinate over the default domain
   (:meth:`~pidpbc_pin.Robot.default_domain`; one period :math:`[-\\pi, \\pi)` of an angle
   without limits), k = floor(``starts`` ** (1/s)), when k >= :data:`GRID_MIN_POINTS`; otherwise
   ``starts`` seeded Latin-hypercube samples of that box (``numpy.random.default_rng(seed)``).
2. *Flat directions*: an unactuated coordinate i along which V_u is constant
   (:math:`|\\partial V / \\partial q_i| \\le` the tolerance at every start, e.g. a cart on a
   level rail) is not searched: every value of it is an equilibrium, and a root find along it
   would return its start (spurious roots). It is held at 0 (clipped into its limits) and
   reported as flat.
3. *Root find* from each start: ``scipy.optimize.root`` (``hybr``, MINPACK's Powell hybrid,
   with the analytical Jacobian, the Hessian :math:`\\nabla^2 V_{uu}` of
   :meth:`~pidpbc_pin.Robot.potential_hessian`, ``xtol``), and when it does not meet the
   tolerance, ``scipy.optimize.least_squares`` (Levenberg-Marquardt) followed by ``hybr``
   again from its result. A root counts when :math:`|\\nabla V_u(q_u)| \\le` ``tol_abs``
   (the absolute tolerance of :class:`~pidpbc_pin.PIDPBC`: ``equilibrium_tol`` times
   :meth:`~pidpbc_pin.Robot.gradient_scale`).
4. *Within the limits*: an angle without limits (a continuous joint, or a revolute joint
   whose URDF limits are not usable) is wrapped into :math:`(-\\pi, \\pi]` (the
   period of :meth:`~pidpbc_pin.Robot.minimal_coordinates`); a revolute joint's root outside its
   limits is moved by multiples of :math:`2\\pi` when that brings it inside (the same pose);
   a root still outside the limits by more than :data:`LIMIT_SLACK` is dropped.
5. *Deduplication*: two roots are one when every coordinate differs by at most
   :data:`DEDUP_TOL` [rad or m] (modulo :math:`2\\pi` for an angle without limits); the one with
   the smaller residual is kept. A CAD-rounded upright state at :math:`\\pi - 2.6 \\cdot
   10^{-8}` is :math:`\\pi` away from the hanging one and stays distinct.

**Type** (:func:`classify`): the eigenvalues :math:`\\lambda_i` of the symmetric Hessian of
V_u over the coordinates that are not flat, at the root: a minimum when all
:math:`\\lambda_i > h`, a maximum when all :math:`\\lambda_i < -h`, a saddle when both signs
occur and none is within h of 0, degenerate otherwise; :math:`h =` :data:`HESSIAN_ZERO_RTOL`
times the largest :math:`|\\nabla^2 V_{uu}|` entry over the starts. For a pendulum (every
searched coordinate an angle, no spring on it) a minimum is *hanging*, a maximum *upright*
and a saddle *unstable* (some links up, or a coordinate singularity such as a pendulum
horizontal at a +-pi/2 sway limit); otherwise *stable*, *unstable*, *unstable*.

The search is evidence on its starts, not a proof: a root whose basin of attraction holds no
start can be missed (more ``starts`` narrow the grid).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ._lazy import LazyModule
from .robot import SCALE_FLOOR, Robot

#: scipy.optimize costs about 0.5 s to import: loaded on the first root find only, so that
#: building a controller at a given q* does not pay for it
optimize = LazyModule("scipy.optimize")

#: Relative tolerance on |grad V_u(q_u*)| for an assignable equilibrium (Prop. 2, eq. (25)
#: [nabvu1]).
EQUILIBRIUM_TOLERANCE = 1e-8

if TYPE_CHECKING:
    from .protocols import FloatArray, IntArray

__all__ = [
    "DEDUP_TOL",
    "EQUILIBRIUM_TOLERANCE",
    "GRID_MIN_POINTS",
    "HESSIAN_ZERO_RTOL",
    "LIMIT_SLACK",
    "STARTS",
    "Search",
    "Stationary",
    "classify",
    "nearest",
    "phrase",
    "search",
]

#: Number of starts of the multi-start root find (a grid of 64 points for s = 1, 8 x 8 for
#: s = 2, 4 x 4 x 4 for s = 3; seeded Latin-hypercube samples beyond).
STARTS = 64
#: Fewest grid points per coordinate; below it the starts are Latin-hypercube samples.
GRID_MIN_POINTS = 3
#: Two roots closer than this in every coordinate [rad or m] (modulo 2 pi on an angle
#: without limits) are the same equilibrium.
DEDUP_TOL = 1e-6
#: A Hessian eigenvalue within this fraction of the largest |Hessian entry| over the starts
#: counts as zero (degenerate equilibrium).
HESSIAN_ZERO_RTOL = 1e-6
#: A root outside a joint's limits by at most this much [rad or m] is kept (a bound that
#: sits on the equilibrium up to rounding).
LIMIT_SLACK = 1e-9

_TWO_PI = 2.0 * math.pi
_PENDULUM_WORDS = {
    "minimum": "hanging",
    "maximum": "upright",
    "saddle": "unstable",
    "degenerate": "singular Hessian",
    "flat": "V_u constant",
}
_OTHER_WORDS = {**_PENDULUM_WORDS, "minimum": "stable", "maximum": "unstable"}


@dataclass(frozen=True)
class Stationary:
    """One root of :math:`\\nabla V_u(q_u) = 0` (eq. (25) [nabvu1]) at a fixed q_a.

    Attributes:
        q_u: the unactuated coordinates (s,) [rad or m], read-only.
        residual: :math:`|\\nabla V_u(q_u)|` [N m or N].
        eigenvalues: eigenvalues of the Hessian of V_u over the coordinates that are not
            flat, ascending [N m/rad or N/m], read-only.
        kind: ``"minimum"``, ``"maximum"``, ``"saddle"``, ``"degenerate"`` or ``"flat"``.
        word: the kind in a user's words (``"hanging"``, ``"upright"``...).
    """

    q_u: FloatArray
    residual: float
    eigenvalues: FloatArray
    kind: str
    word: str

    @property
    def phrase(self) -> str:
        """``"a maximum (upright) of V_u"``, for the messages."""
        return phrase(self.kind, self.word)


@dataclass(frozen=True)
class Search:
    """What :func:`search` found and what it rests on.

    Attributes:
        roots: the equilibria, by increasing V_u (then q_u).
        flat: indices (in q_u) of the coordinates along which V_u is constant.
        q_a: the actuated coordinates held fixed (m,).
        box: (lower, upper) of the starts (s,) each.
        starts: number of starts; method: ``"grid"`` or ``"latin hypercube"``; seed.
        tolerance: absolute tolerance on :math:`|\\nabla V_u|` [N m or N].
        hessian_tolerance: h of :func:`classify` [N m/rad or N/m].
        evaluations: gradient evaluations of the whole search.
        failed: starts from which no root within the tolerance was reached.
    """

    roots: tuple[Stationary, ...]
    flat: tuple[int, ...]
    q_a: FloatArray
    box: tuple[FloatArray, FloatArray]
    starts: int
    method: str
    seed: int
    tolerance: float
    hessian_tolerance: float
    evaluations: int
    failed: int


def phrase(kind: str, word: str) -> str:
    """The type in a sentence: ``"a maximum (upright) of V_u"``, or for a point where V_u is
    constant in every unactuated coordinate, ``"a point where V_u is flat (constant)"``."""
    if kind == "flat":
        return "a point where V_u is flat (constant)"
    return f"a {kind} ({word}) of V_u"


def classify(eigenvalues: FloatArray, h: float) -> str:
    """The type of a stationary point from the Hessian's eigenvalues and the zero threshold h
    (module docstring): ``"minimum"``, ``"maximum"``, ``"saddle"``, ``"degenerate"``, or
    ``"flat"`` when there is no eigenvalue (every coordinate flat)."""
    lam = np.asarray(eigenvalues, dtype=float)
    if lam.size == 0:
        return "flat"
    if np.any(np.abs(lam) <= h):
        return "degenerate"
    if np.all(lam > 0):
        return "minimum"
    if np.all(lam < 0):
        return "maximum"
    return "saddle"


@dataclass
class _Problem:
    """grad V_u and its Jacobian over the searched coordinates ``free`` of ``q`` (the other
    coordinates held; ``q`` is not changed), with a counter."""

    robot: Robot
    q: FloatArray
    free: IntArray
    evaluations: int = 0

    def at(self, x: FloatArray) -> FloatArray:
        q = self.q.copy()
        q[self.free] = x
        return q

    def fun(self, x: FloatArray) -> FloatArray:
        self.evaluations += 1
        return self.robot.potential_gradient(self.at(x))[self.free]

    def jac(self, x: FloatArray) -> FloatArray:
        H = self.robot.potential_hessian(self.at(x))
        return 0.5 * (H + H.T)[np.ix_(self.free, self.free)]

    def residual(self, x: FloatArray) -> float:
        self.evaluations += 1
        return float(np.linalg.norm(self.robot.potential_gradient(self.at(x))[: self.robot.s]))

    def solve(self, x0: FloatArray, tol_abs: float, xtol: float) -> FloatArray | None:
        """A root from x0 (hybr, else Levenberg-Marquardt then hybr), or None."""

        def tries() -> Iterator[FloatArray | None]:
            yield self._finite(optimize.root, x0, method="hybr", options={"xtol": xtol})
            lm = {"method": "lm", "xtol": 1e-15, "ftol": 1e-15, "gtol": 1e-15}
            x_ls = self._finite(optimize.least_squares, x0, **lm)
            if x_ls is not None:
                yield self._finite(optimize.root, x_ls, method="hybr", options={"xtol": xtol})
                yield x_ls

        return next((x for x in tries() if x is not None and self.residual(x) <= tol_abs), None)

    def _finite(
        self, solver: Callable[..., Any], x0: FloatArray, **options: Any
    ) -> FloatArray | None:
        """``solver(fun, x0, jac=jac, **options).x`` when it is finite, else None."""
        try:
            x = np.asarray(solver(self.fun, x0, jac=self.jac, **options).x, dtype=float)
        # a ValueError also stands for a step to a non-finite q (ConfigurationError)
        except (ValueError, np.linalg.LinAlgError):  # pragma: no cover - scipy failure modes
            return None
        return x if np.all(np.isfinite(x)) else None


def _starts(
    lo: FloatArray, hi: FloatArray, periodic: np.ndarray, starts: int, seed: int
) -> tuple[FloatArray, str]:
    """(points (k, s), method) of step 1 of the module docstring."""
    s = lo.size
    k = int(math.floor(starts ** (1.0 / s) + 1e-9)) if s else 0
    if k >= GRID_MIN_POINTS:
        axes = [
            np.linspace(a, b, k, endpoint=not p) for a, b, p in zip(lo, hi, periodic, strict=True)
        ]
        return np.array(list(itertools.product(*axes))), "grid"
    rng = np.random.default_rng(seed)
    strata = np.stack([rng.permutation(starts) for _ in range(s)], axis=1)
    u = (strata + rng.uniform(size=(starts, s))) / starts
    return lo + u * (hi - lo), "latin hypercube"


def _wrap(x: float) -> float:
    """An angle in (-pi, pi]."""
    y = x - _TWO_PI * math.floor((x + math.pi) / _TWO_PI)
    return y + _TWO_PI if y <= -math.pi else y


def _periodic(robot: Robot) -> list[bool]:
    """Per unactuated coordinate: an angle without limits (a continuous joint, or a revolute
    joint whose URDF limits are not usable), listed over one period."""
    lo, _ = robot.position_limits()
    return [
        kind == "continuous" or (kind == "revolute" and not math.isfinite(lo[i]))
        for i, kind in enumerate(robot.joint_kinds[: robot.s])
    ]


def _into_limits(robot: Robot, q_u: FloatArray) -> FloatArray | None:
    """Step 4 of the module docstring: q_u wrapped into the limits, or None."""
    lo, hi = robot.position_limits()
    out = q_u.copy()
    for i, (kind, periodic) in enumerate(zip(robot.joint_kinds, _periodic(robot), strict=False)):
        x, a, b = float(out[i]), lo[i] - LIMIT_SLACK, hi[i] + LIMIT_SLACK
        if periodic:
            out[i] = _wrap(x)
        elif not a <= x <= b:
            if kind != "revolute" or not math.isfinite(a):
                return None
            out[i] = x + _TWO_PI * math.ceil((a - x) / _TWO_PI)  # the first turn above a
            if not out[i] <= b:
                return None
    return out


def _within(robot: Robot, q_u: FloatArray) -> bool:
    """Every coordinate of q_u inside its limits (up to LIMIT_SLACK)."""
    lo, hi = robot.position_limits()
    return all(lo[i] - LIMIT_SLACK <= q_u[i] <= hi[i] + LIMIT_SLACK for i in range(robot.s))


def _distance(robot: Robot, a: FloatArray, b: FloatArray) -> float:
    """Largest coordinate difference, modulo 2 pi on angles without limits."""
    d = a - b
    d = np.abs(np.where(_periodic(robot), d - _TWO_PI * np.round(d / _TWO_PI), d))
    return float(d.max(initial=0.0))


def _pendulum(robot: Robot, free: IntArray) -> bool:
    kinds = robot.joint_kinds
    return bool(free.size) and all(
        kinds[i] in ("revolute", "continuous") and robot.spring_stiffness[i] == 0.0 for i in free
    )


def _stationary(
    robot: Robot, q_u: FloatArray, q_a: FloatArray, free: IntArray, h: float
) -> Stationary:
    """The root's residual, Hessian eigenvalues, type and word."""
    problem = _Problem(robot, np.concatenate([q_u, q_a]), free)
    lam = np.asarray(np.linalg.eigvalsh(problem.jac(q_u[free])), dtype=float)  # (0,): all flat
    kind = classify(lam, h)
    words = _PENDULUM_WORDS if _pendulum(robot, free) else _OTHER_WORDS
    q_u = np.array(q_u, dtype=float)
    q_u.setflags(write=False)
    lam.setflags(write=False)
    return Stationary(q_u, problem.residual(q_u[free]), lam, kind, words[kind])


def search(
    robot: Robot,
    q_a: FloatArray,
    *,
    tol_abs: float,
    xtol: float,
    starts: int = STARTS,
    seed: int = 0,
) -> Search:
    """Every root of :math:`\\nabla V_u(q_u, q_a) = 0` the multi-start root find reaches
    within the joint limits (module docstring), by increasing V_u.

    Args:
        robot: the robot.
        q_a: the actuated coordinates (m,), checked by the caller.
        tol_abs: absolute tolerance on :math:`|\\nabla V_u|` [N m or N].
        xtol: ``xtol`` of ``hybr``.
        starts: number of starts; seed: of the Latin-hypercube starts (s >= 4).
    """
    s = robot.s
    q_a = np.array(q_a, dtype=float)
    periodic = np.array(_periodic(robot), dtype=bool)
    lo_d, hi_d = robot.default_domain()
    lo, hi = np.where(periodic, -math.pi, lo_d[:s]), np.where(periodic, math.pi, hi_d[:s])
    points, method = _starts(lo, hi, periodic, starts, seed)
    grads = np.array([robot.potential_gradient(np.concatenate([p, q_a]))[:s] for p in points])
    hess = np.array([robot.potential_hessian(np.concatenate([p, q_a]))[:s, :s] for p in points])
    flat_mask = np.all(np.abs(grads) <= tol_abs, axis=0)
    free = np.flatnonzero(~flat_mask)
    sub = hess[:, free][:, :, free]  # (starts, 0, 0) when every coordinate is flat
    h = HESSIAN_ZERO_RTOL * max(float(np.abs(sub).max(initial=0.0)), SCALE_FLOOR)
    reference = np.clip(np.zeros(s), *(limit[:s] for limit in robot.position_limits()))
    flat = tuple(int(i) for i in np.flatnonzero(flat_mask))
    # what every outcome shares: no root yet, and the evaluations of the starts
    base = Search((), flat, q_a, (lo, hi), len(points), method, seed, tol_abs, h, len(points), 0)
    if free.size == 0:
        return replace(base, roots=(_stationary(robot, reference, q_a, free, h),))
    problem = _Problem(robot, np.concatenate([reference, q_a]), free)
    found: list[tuple[FloatArray, float]] = []
    failed = 0
    for p in points:
        x = problem.solve(p[free], tol_abs, xtol)
        if x is None:
            failed += 1
            continue
        q_u_in = _into_limits(robot, problem.at(x)[:s])
        if q_u_in is None:
            continue
        res = problem.residual(q_u_in[free])
        same = [j for j, (q, _) in enumerate(found) if _distance(robot, q_u_in, q) <= DEDUP_TOL]
        if not same:
            found.append((q_u_in, res))
        elif res < found[same[0]][1]:  # the same equilibrium, a smaller residual
            found[same[0]] = (q_u_in, res)
    energies = [robot.potential_energy(np.concatenate([q, q_a])) for q, _ in found]
    vscale = max([abs(e) for e in energies] + [SCALE_FLOOR])
    ranked = sorted(
        zip(energies, found, strict=True), key=lambda p: (round(p[0] / vscale, 9), tuple(p[1][0]))
    )
    roots = tuple(_stationary(robot, q_u, q_a, free, h) for _, (q_u, _) in ranked)
    return replace(
        base, roots=roots, evaluations=base.evaluations + problem.evaluations, failed=failed
    )


def nearest(
    robot: Robot,
    guess: FloatArray,
    *,
    tol_abs: float,
    xtol: float,
    starts: int = STARTS,
    seed: int = 0,
) -> tuple[Stationary, Search] | None:
    """The assignable q_u* nearest to ``guess[:s]``, with q_a = ``guess[s:]``, or None.

    Candidates: the root reached by the root find started at the guess (kept when within the
    joint limits, or when the search lists none), and every root of :func:`search`, moved by
    multiples of 2 pi on angles without limits to lie nearest the guess; a flat coordinate takes
    the guess's value. The nearest in the Euclidean distance over q_u [rad or m] wins (the
    search's first on a tie).
    """
    s = robot.s
    guess = np.array(guess, dtype=float)
    q_a = guess[s:]
    found = search(robot, q_a, tol_abs=tol_abs, xtol=xtol, starts=starts, seed=seed)
    flat = np.array(found.flat, dtype=int)
    free = np.setdiff1d(np.arange(s), flat)
    target = guess[:s]
    periodic = np.array(_periodic(robot), dtype=bool)
    roots = [np.where(np.isin(np.arange(s), flat), target, r.q_u) for r in found.roots]
    candidates = [q + periodic * _TWO_PI * np.round((target - q) / _TWO_PI) for q in roots]
    problem = _Problem(robot, guess, free)
    x = problem.solve(target[free], tol_abs, xtol) if free.size else None
    if x is not None and (not candidates or _within(robot, problem.at(x)[:s])):
        candidates.append(problem.at(x)[:s])
    if not candidates:
        return None
    best = min(candidates, key=lambda c: float(np.linalg.norm(c - target)))  # the first on a tie
    return _stationary(robot, best, q_a, free, found.hessian_tolerance), found
