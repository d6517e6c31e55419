"""What the certified regions of :mod:`.region` (PID-PBC, LQR) and :mod:`.region_ida`
(IDA-PBC) share: seeded samples on a box's faces, the torque along velocity rays, the
local minimisations that lower a level and the drawing of a state inside a region.

On the ray :math:`\\dot q = \\alpha w_k` at a configuration q_k (the integrator, if any, on
its invariant) both laws give a torque exactly quadratic in alpha,
:math:`\\tau(\\alpha) = c + \\beta\\alpha + \\gamma\\alpha^2`, and the Lyapunov function
:math:`H_d = V_d(q_k) + \\kappa_k\\alpha^2` (:class:`Rays`). The first alpha where some
:math:`|\\tau_i|` reaches its bound b_i is solved in closed form (:func:`first_crossing`),
and the smallest H_d there caps the certified level.

This module imports neither region module (both import it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .. import _progress
from .._lazy import LazyModule
from ..errors import PidPbcError
from ..robot import Robot
from ._types import Box

#: scipy.optimize, imported by the first minimisation (the analysis layer loads without it)
optimize = LazyModule("scipy.optimize")

__all__ = [
    "SEGMENT_POINTS",
    "Level",
    "Rays",
    "face_detail",
    "face_samples",
    "first_crossing",
    "minimise",
    "refine_face",
    "unit_directions",
]

#: Points of the segment from q* to q that a region's membership test checks.
SEGMENT_POINTS = 24


def unit_directions(rng: np.random.Generator, count: int, n: int) -> np.ndarray:
    """``count`` seeded unit vectors of R^n (velocity directions of the torque rays)."""
    d = rng.standard_normal((count, n))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def face_samples(
    rng: np.random.Generator,
    lo: np.ndarray,
    hi: np.ndarray,
    count: int,
    faces: list[int] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` seeded configurations spread evenly over the given faces of the box (index
    2 i for q_i = lo_i, 2 i + 1 for q_i = hi_i; ``None``: all of them), and the face of each."""
    which = np.arange(2 * len(lo)) if faces is None else np.array(faces, dtype=int)
    which = which[np.arange(count) % len(which)]
    qs = rng.uniform(lo, hi, size=(count, len(lo)))
    i = which // 2
    qs[np.arange(count), i] = np.where(which % 2 == 0, lo[i], hi[i])
    return qs, which


def face_detail(names: tuple[str, ...], q: np.ndarray, face: int) -> str:
    """The binding constraint of a level found on a face of the domain, in words."""
    i, side = face // 2, "lower" if face % 2 == 0 else "upper"
    return f"V_d reaches the level on the {side} face {names[i]} = {q[i]:.4g} of the domain"


def first_crossing(
    c: np.ndarray, beta: np.ndarray, gamma: np.ndarray, limit: np.ndarray
) -> np.ndarray:
    """Per row, the smallest alpha >= 0 where some |c_i + beta_i alpha + gamma_i alpha^2|
    reaches limit_i (0 where it already does at alpha = 0, inf where it never does), (N,)."""
    best = np.full(c.shape, np.inf)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for sign in (1.0, -1.0):
            d = c - sign * limit  # gamma a^2 + beta a + d = 0
            lin = np.abs(gamma) <= 1e-12 * (np.abs(beta) + np.abs(d) + 1e-300)
            r_lin = np.where(lin & (beta != 0), -d / np.where(beta != 0, beta, 1.0), np.inf)
            disc = beta**2 - 4.0 * gamma * d
            sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
            for root in ((-beta - sq) / (2.0 * gamma), (-beta + sq) / (2.0 * gamma)):
                r = np.where(lin, r_lin, root)  # NaN and -inf fail r >= 0
                best = np.minimum(best, np.where(r >= 0.0, r, np.inf))
    best = np.where(np.abs(c) >= limit, 0.0, best)
    return best.min(axis=1)


def minimise(
    f: Callable[[np.ndarray], float],
    x0: np.ndarray,
    method: str,
    bounds: list[tuple[float | None, float | None]] | None = None,
    constraint: Callable[[np.ndarray], float] | None = None,
) -> np.ndarray | None:
    """x from a local minimisation of f from x0 (``scipy.optimize.minimize``, 60 iterations)
    with ``constraint(x) >= 0``; None where scipy fails. Counted on the progress bar."""
    _progress.advance()
    cons = () if constraint is None else [{"type": "ineq", "fun": constraint}]
    try:
        res = optimize.minimize(
            f, x0, method=method, bounds=bounds, constraints=cons, options={"maxiter": 60}
        )
    except (ValueError, np.linalg.LinAlgError, PidPbcError):  # pragma: no cover
        return None
    return np.asarray(res.x, dtype=float).copy()


def _finite(f: Callable[[np.ndarray], float], fail: float) -> Callable[[np.ndarray], float]:
    """f, with ``fail`` where it raises a :class:`~pidpbc_pin.errors.PidPbcError` (outside
    where a controller is defined)."""

    def g(x: np.ndarray) -> float:
        try:
            return float(f(x))
        except PidPbcError:
            return fail

    return g


def refine_face(
    V: Callable[[np.ndarray], float], box: Box, q0: np.ndarray, face: int
) -> np.ndarray:
    """V minimised over one face of the box from q0 on it (L-BFGS-B); q0 unless lower."""
    lo, hi = box
    free = np.arange(len(lo)) != face // 2
    if not free.any():
        return q0

    def full(x: np.ndarray) -> np.ndarray:
        q = q0.copy()
        q[free] = x
        return q

    f = _finite(lambda x: V(full(x)), np.inf)
    x = minimise(f, q0[free], "L-BFGS-B", list(zip(lo[free], hi[free], strict=True)))
    q = q0 if x is None else full(np.clip(x, lo[free], hi[free]))
    return q if f(q[free]) < V(q0) else q0


@dataclass(frozen=True)
class Rays:
    """The torque and H_d on the velocity rays :math:`\\dot q = \\alpha w_k` of seeded
    configurations q_k: :math:`\\tau = c + \\beta\\alpha + \\gamma\\alpha^2` (each (N, m))
    and :math:`H_d = V_d + \\kappa\\alpha^2` ((N,) each; V_d = inf at a sample outside the
    set where the region's conditions hold)."""

    qs: np.ndarray
    ws: np.ndarray
    Vd: np.ndarray
    kinetic: np.ndarray
    c: np.ndarray
    beta: np.ndarray
    gamma: np.ndarray

    def binding(
        self,
        robot: Robot,
        limit: np.ndarray,
        level: float,
        lyapunov: Callable[[np.ndarray, np.ndarray], float],
        torque: Callable[[np.ndarray, np.ndarray], np.ndarray],
        box: Box | None,
    ) -> tuple[float, np.ndarray, str] | None:
        """The ray state of smallest H_d below ``level`` where some |tau_i| first reaches
        limit_i, then (``box`` given) lowered by SLSQP over (q, v) with q in the box:
        (H_d, x = (q, v), the binding in words), or None when no ray reaches the limit
        below the level."""
        alpha = first_crossing(self.c, self.beta, self.gamma, limit)
        with np.errstate(invalid="ignore"):
            H = np.where(np.isfinite(alpha), self.Vd + self.kinetic * alpha**2, np.inf)
        k = int(np.argmin(H))
        if not H[k] < level:
            return None
        a, n, s = alpha[k], robot.n, robot.s
        x = np.concatenate([self.qs[k], a * self.ws[k]])
        tau = self.c[k] + self.beta[k] * a + self.gamma[k] * a**2
        i = int(np.argmax(np.abs(tau) / limit))
        sign, b = (1.0 if tau[i] >= 0 else -1.0), float(limit[i])
        Hx = _finite(lambda x: lyapunov(x[:n], x[n:]), np.inf)
        if box is not None:  # the state of smallest H_d with sign tau_i >= b
            cons = _finite(lambda x: sign * torque(x[:n], x[n:])[i] - b, -1.0)
            y = minimise(Hx, x, "SLSQP", [*zip(*box, strict=True)] + [(None, None)] * n, cons)
            if y is not None:
                y[:n] = np.clip(y[:n], box[0], box[1])
                x = y if cons(y) >= -1e-9 * max(b, 1.0) and Hx(y) < Hx(x) else x
        unit = "N" if robot.joint_kinds[s + i] == "prismatic" else "N m"
        what = (
            f"|tau| of {robot.coordinate_names[s + i]} reaches its limit {b:.4g} {unit} at "
            "this state (qdot = " + np.array2string(x[n:], precision=4, separator=", ") + ")"
        )
        return Hx(x), x, what

    def peak(self, level: float) -> np.ndarray | None:
        """max |tau_i| (m,) on the rays of the samples below ``level``, up to the level
        (None when there is none): the larger of the ends and of the vertex where it lies
        inside."""
        below = self.Vd < level
        if not np.any(below):
            return None
        c, beta, gamma = self.c[below], self.beta[below], self.gamma[below]
        am = np.sqrt((level - self.Vd[below]) / self.kinetic[below])[:, None]
        ends = np.maximum(np.abs(c), np.abs(c + beta * am + gamma * am**2))
        with np.errstate(divide="ignore", invalid="ignore"):
            av = np.where(gamma != 0, -beta / (2.0 * np.where(gamma != 0, gamma, 1.0)), -1.0)
        vertex = np.where((av > 0) & (av < am), np.abs(c + beta * av + gamma * av**2), 0.0)
        return np.asarray(np.maximum(ends, vertex).max(axis=0))


class _Shaped(Protocol):
    """A controller with a desired potential V_d and an equilibrium q*."""

    @property
    def q_star(self) -> np.ndarray: ...

    def desired_potential(self, q: np.ndarray) -> float: ...


class Level:
    """A region's level c, for its membership test and for drawing states inside: the
    subclasses say which points of the segment from q* to q lie in the region
    (:meth:`segment_ok`) and give the kinetic energy's Cholesky factor (:meth:`cholesky`)."""

    def __init__(self, ctrl: _Shaped, box: Box) -> None:
        self.ctrl, self.box = ctrl, box
        self.level = -np.inf  # set once the level is known

    def segment_ok(self, q: np.ndarray) -> np.ndarray:
        """Per interior point of the segment q* -> q (:data:`SEGMENT_POINTS` - 1), in the
        region."""
        raise NotImplementedError

    def cholesky(self, q: np.ndarray) -> np.ndarray:
        """L with L L^T the matrix of the kinetic energy of the Lyapunov function at q."""
        raise NotImplementedError

    def draw(self, g: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | None:
        """A state inside: on a random ray from q* towards a point of the box, before the
        ray leaves the region, and a velocity in the kinetic-energy ellipsoid left there;
        None when there is no room."""
        q_star, target = self.ctrl.q_star, g.uniform(*self.box)
        # the points before the first one outside (all of them when none is)
        prefix = int(np.argmin(np.append(self.segment_ok(target), False)))
        if prefix == 0:
            return None
        q = q_star + g.uniform(0.0, prefix / SEGMENT_POINTS) * (target - q_star)
        gap = self.level - self.ctrl.desired_potential(q)
        try:
            L = self.cholesky(q)
        except np.linalg.LinAlgError:
            return None
        if gap <= 0:
            return None
        d = g.standard_normal(len(q))
        v = np.linalg.solve(L.T, d / np.linalg.norm(d)) * g.uniform(0.0, 1.0) * np.sqrt(2.0 * gap)
        return q, v
