"""Certified regions of attraction: the largest sub-level set of a Lyapunov function that
stays where the conditions behind it hold.

For the PID-PBC of Romero, Donaire, Ortega (2018) the Lyapunov function is eq. (33) [tilhd],

.. math::

    H_d(q, \\dot q) = \\tfrac12 \\dot q^\\top M_d(q_u) \\dot q + V_d(q),

with M_d of eq. (32) [mdph] and V_d of eq. (34) [vdph], and along the closed loop
:math:`\\dot H_d = \\dot U = -\\|y_d\\|^2_{K_P} \\le 0` (eq. (29) [dotu], (30) [uequhd]) wherever
the control
law is defined (A5: det K(q_u) != 0). So every connected component of a sub-level set

.. math::

    \\Omega_c = \\{(q, \\dot q) : H_d(q, \\dot q) \\le c\\}_{\\ni (q^\\star, 0)}

that is compact and lies where M_d > 0 (A7) and det K keeps its sign away from 0 (A5) is
positively invariant: trajectories starting in it stay in it, and LaSalle's principle
(Prop. 3 (ii), Prop. 5 under A9) makes them converge to q*. Since M_d > 0 there,
:math:`H_d \\ge V_d` and the projection of :math:`\\Omega_c` on the configurations is the
component of :math:`\\{V_d \\le c\\}` around q*. The largest admissible c is therefore

.. math::

    c^\\star = \\min\\Big(\\min_{q \\in B} V_d(q),\\ \\min_{q \\in \\partial D} V_d(q)\\Big),

B the configurations of the domain D where A5 or A7 fails. Taking the minimum over **all**
of B rather than over the part reachable from q* is conservative. :func:`region_of_attraction`
estimates both minima on seeded samples (then lowers them by a local minimisation from the
best samples): **evidence on samples, not a proof**, and the result says on how many.

The same is done for a controller with a quadratic Lyapunov function
:math:`V(x) = \\tilde x^\\top P \\tilde x` (the LQR baseline): c is the largest level whose
ellipsoid stays in the domain (closed form) and on whose seeded samples
:math:`\\dot V = 2\\tilde x^\\top P f(x) < 0` along the nonlinear closed loop.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from .. import _progress, validation
from ..errors import ConfigurationError, PidPbcError
from ..reports import Result, domain_text, evidence, evidence_text
from ._types import Box, DomainLike

if TYPE_CHECKING:
    from ..controller import PIDPBC
    from ..protocols import SeedLike
    from ..robot import Robot
    from ..simulation import Controller

__all__ = ["MD_TOLERANCE", "QuadraticLyapunov", "RegionEstimate", "region_of_attraction"]

#: Relative smallest eigenvalue of M_d under which M_d counts as not positive definite.
MD_TOLERANCE = 1e-9

#: Points of the segment from q* to q that :meth:`RegionEstimate.contains` checks.
SEGMENT_POINTS = 24

#: Default relative floor of det K(q_u) / det K(q_u*) inside a certified region.
DET_MARGIN = 0.05


@runtime_checkable
class QuadraticLyapunov(Protocol):
    """A controller with a quadratic Lyapunov function (the :class:`~pidpbc_pin.LQR`):
    :math:`V = \\tilde x^\\top P \\tilde x`, :math:`\\tilde x = (q - q^\\star, \\dot q)`.

    Attributes:
        robot: the nominal :class:`~pidpbc_pin.Robot`.
        q_star: the equilibrium (n,) [rad]/[m].
        P: the (2 n, 2 n) positive definite matrix of V.
    """

    q_star: np.ndarray
    P: np.ndarray

    @property
    def robot(self) -> Robot: ...

    def lyapunov(self, q: ArrayLike, v: ArrayLike) -> float:
        """V at the state (q, v)."""
        ...

    def lyapunov_rate(self, q: ArrayLike, v: ArrayLike) -> float:
        """dV/dt of the nonlinear closed loop at the state (q, v)."""
        ...


# ---------------------------------------------------------------------------- sample bank
class _Bank:
    """Gain-independent quantities of a robot at seeded configurations ``qs`` (N, n):
    the blocks of M(q_u), V_u(q_u) and V_N(q_u), from which K(q_u), M_d(q_u) and V_d(q) of
    any gains follow by a few vectorised products (eq. (15) [bark0], (32) [mdph], (34) [vdph])."""

    def __init__(self, robot: Robot, qs: np.ndarray) -> None:
        s, m = robot.s, robot.m
        N = len(qs)
        self.qs = qs
        self.s, self.m = s, m
        Ms = np.empty((N, robot.n, robot.n))
        self.Vu = np.empty(N)
        self.VN = np.empty((N, m))
        for k, q in enumerate(qs):
            Ms[k] = robot.mass_matrix(q)
            self.Vu[k] = robot.unactuated_potential(q[:s]) if s else 0.0
            self.VN[k] = robot.coupling_potential(q[:s])
        self.mau = Ms[:, s:, :s]
        self.maa = Ms[:, s:, s:]
        self.X = np.linalg.solve(self.maa, self.mau)  # m_aa^-1 m_au, (N, m, s)
        XT = np.swapaxes(self.X, 1, 2)
        self.W = np.swapaxes(self.mau, 1, 2) @ self.X  # m_au^T m_aa^-1 m_au, (N, s, s)
        self.mus = Ms[:, :s, :s] - self.W
        self.XT = XT
        self.P1 = np.linalg.inv(self.maa)
        self.P2 = self.X @ np.linalg.solve(self.mus, XT)  # X mus^-1 X^T, (N, m, m)
        self.qa = qs[:, s:]

    def gain_det(self, ke: float, ka: float, ku: float, KD: np.ndarray) -> np.ndarray:
        """det K(q_u) of eq. (15) [bark0] at every sample, (N,)."""
        K = ke * np.eye(self.m) + KD @ (ka * self.P1 + ku * self.P2)
        return np.linalg.det(K)

    def inertia_ratio(self, ke: float, ka: float, ku: float, KD: np.ndarray) -> np.ndarray:
        """min eig(M_d) / max |eig(M_d)| of eq. (32) [mdph] at every sample, (N,)."""
        A = ke * ku * self.mus + ke * ka * self.W + (ka - ku) ** 2 * (self.XT @ KD @ self.X)
        B = ke * ka * self.mau + ka * (ka - ku) * (KD @ self.X)
        D = ke * ka * self.maa + ka**2 * KD
        Md = np.concatenate(
            [np.concatenate([A, np.swapaxes(B, 1, 2)], axis=2), np.concatenate([B, D], axis=2)],
            axis=1,
        )
        w = np.linalg.eigvalsh(Md)
        return w[:, 0] / np.maximum(np.abs(w).max(axis=1), 1e-300)

    def potential(
        self,
        ke: float,
        ka: float,
        ku: float,
        KI: np.ndarray,
        qa_star: np.ndarray,
        VN_star: np.ndarray,
    ) -> np.ndarray:
        """V_d(q) of eq. (34) [vdph] at every sample, (N,)."""
        w = ka * (self.qa - qa_star) + (ka - ku) * (self.VN - VN_star)
        return ke * ku * self.Vu + 0.5 * np.einsum("ki,ij,kj->k", w, KI, w)


def _boundary_samples(
    rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray, count: int
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` seeded configurations on the faces of the box, and the face of each
    (index 2 i for q_i = lo_i, 2 i + 1 for q_i = hi_i), spread evenly over the faces."""
    n = len(lo)
    faces = np.arange(count) % (2 * n)
    qs = rng.uniform(lo, hi, size=(count, n))
    i = faces // 2
    qs[np.arange(count), i] = np.where(faces % 2 == 0, lo[i], hi[i])
    return qs, faces


# ---------------------------------------------------------------------------- result
@dataclass(frozen=True, repr=False)
class RegionEstimate(Result):
    """A certified estimate of the region of attraction: a sub-level set of a Lyapunov
    function (result of :func:`region_of_attraction`).

    Attributes:
        controller: description of the controller.
        lyapunov: the function whose sub-level set it is ("H_d (eq. (33) [tilhd])" or
            "x^T P x (LQR)").
        level: the certified level c (same units as the Lyapunov function).
        minimum: its value at the equilibrium, H_d(q*, 0) or 0; the region is empty when
            ``level <= minimum``.
        binding: what stops c from growing: ``"A5"`` (det K(q_u) -> 0), ``"A7"`` (M_d loses
            definiteness), ``"domain"`` (the box's boundary), ``"dV/dt"`` (the LQR's
            Lyapunov derivative stops being negative) or ``"equilibrium"`` (A7 fails at q*:
            empty region).
        binding_q: the configuration (n,) where it binds (paper order).
        binding_state: the state (2 n,) where it binds (LQR), else ``None``.
        detail: the binding constraint in words, with numbers.
        samples: interior samples it rests on; boundary_samples: samples on the box's faces.
        seed: their seed; domain: the box (lower, upper).
        fraction: fraction of the interior samples, at rest, that lie in the region.
        extent: (lower, upper) per coordinate of those samples (``None`` if there are none).
        coordinate_names: the coordinate order.
        robot_name: the controller's robot.

    Summaries, ``to_dict`` and ``to_json`` come from :class:`~pidpbc_pin.reports.Result`.
    """

    _css = "pidpbc-region"

    controller: str
    lyapunov: str
    level: float
    minimum: float
    binding: str
    binding_q: np.ndarray
    binding_state: np.ndarray | None
    detail: str
    samples: int
    boundary_samples: int
    seed: int
    domain: tuple[np.ndarray, np.ndarray]
    fraction: float
    extent: tuple[np.ndarray, np.ndarray] | None
    coordinate_names: tuple[str, ...]
    robot_name: str = ""
    _member: Callable[[np.ndarray, np.ndarray], bool] | None = field(default=None, compare=False)
    _draw: Callable[[np.random.Generator], tuple[np.ndarray, np.ndarray] | None] | None = field(
        default=None, compare=False
    )

    def __post_init__(self) -> None:
        if not (callable(self._member) and callable(self._draw)):
            raise ConfigurationError(
                "a RegionEstimate is made by pp.region_of_attraction(ctrl, domain, samples, "
                "seed), which gives it its membership test; it cannot be built from its "
                "fields alone"
            )

    @property
    def empty(self) -> bool:
        """No state but the equilibrium is certified."""
        return not self.level > self.minimum

    def contains(self, q: ArrayLike, v: ArrayLike | None = None) -> bool:
        """Whether the state (q, v) (v = 0 by default) lies in the certified region.

        Conservative: for the PID-PBC it tests ``H_d(q, v) <= level`` **and** that the
        segment from q* to q stays (at :data:`SEGMENT_POINTS` points) where
        ``V_d <= level``, A5 and A7 hold, so that (q, v) is joined to (q*, 0) inside the
        sub-level set (at rest along the segment, then v scaled up from 0): a state of
        another component of the sub-level set is never reported inside.
        """
        n = len(self.coordinate_names)
        q = np.asarray(q, dtype=float).reshape(-1)
        v = np.zeros(n) if v is None else np.asarray(v, dtype=float).reshape(-1)
        if q.shape != (n,) or v.shape != (n,):
            raise ConfigurationError(
                f"contains(q, v) needs q and v of shape ({n},) (coordinates "
                f"{self.coordinate_names}); got {q.shape} and {v.shape}"
            )
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))) or self.empty:
            return False
        lo, hi = self.domain
        if np.any(q < lo) or np.any(q > hi):
            return False
        assert self._member is not None  # checked in __post_init__
        return bool(self._member(q, v))

    def sample(self, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """``count`` seeded states (q (count, n), v (count, n)) inside the region: a
        configuration on a random ray from q* (towards a uniform point of the domain), before
        the ray leaves the region, and a velocity inside the kinetic-energy ellipsoid left
        there (the LQR: uniform in the ellipsoid); every one passes :meth:`contains`. Not
        uniform in the region: meant for tests and demonstrations."""
        count = validation.samples(count)
        rng = np.random.default_rng(validation.seed(seed))
        if self.empty:
            raise ConfigurationError("the certified region is empty: nothing to sample")
        assert self._draw is not None  # checked in __post_init__
        qs: list[np.ndarray] = []
        vs: list[np.ndarray] = []
        tries = 0
        while len(qs) < count:
            tries += 1
            if tries > 200 * count + 2000:
                raise ConfigurationError(
                    f"could not draw {count} states in the region by rejection after "
                    f"{tries} tries (it fills {self.fraction:.2%} of the domain); narrow the "
                    "domain around q*"
                )
            got = self._draw(rng)
            if got is not None and self.contains(*got):
                qs.append(got[0])
                vs.append(got[1])
        return np.array(qs), np.array(vs)

    # -------------------------------------------------------------- Result hooks
    def _title(self) -> str:
        return f"Certified region of attraction of {self.controller}"

    def _lines(self) -> list[str]:
        lines = [
            f"  {{{self.lyapunov} <= {self.level:.6g}}} around the equilibrium "
            f"(where it is {self.minimum:.6g})",
        ]
        if self.empty:
            lines.append("  EMPTY: no level above the equilibrium's value is certified")
        lines.append(
            f"  bound by {self.binding} at q = "
            + np.array2string(self.binding_q, precision=4, separator=", ")
            + f": {self.detail}"
        )
        if self.extent is not None:
            lines.append(
                "  at rest it reaches "
                + domain_text(self.coordinate_names, self.extent)
                + f" ({self.fraction:.1%} of the domain's samples)"
            )
        return lines

    def _footer(self) -> list[str]:
        boundary = (
            f"{self.boundary_samples} samples of the boundary"
            if self.boundary_samples
            else "the boundary in closed form"
        )
        return [
            evidence_text(
                self.samples, self.seed, self.coordinate_names, self.domain, also=f" and {boundary}"
            )
        ]

    def _repr_items(self) -> list[str]:
        return [
            self.controller,
            f"level={self.level:.6g}",
            f"binding={self.binding!r}",
            f"fraction={self.fraction:.3g}",
            f"samples={self.samples}",
        ]

    def _content(self) -> dict[str, object]:
        return {
            **evidence(self.samples, self.seed, self.domain),
            "controller": self.controller,
            "lyapunov": self.lyapunov,
            "level": self.level,
            "minimum": self.minimum,
            "empty": self.empty,
            "binding": self.binding,
            "binding_q": self.binding_q,
            "binding_state": self.binding_state,
            "detail": self.detail,
            "boundary_samples": self.boundary_samples,
            "fraction": self.fraction,
            "extent": None
            if self.extent is None
            else {"lower": self.extent[0], "upper": self.extent[1]},
        }


# ---------------------------------------------------------------------------- PID-PBC
class _PidpbcLevel:
    """Evaluation of the PID-PBC conditions and H_d for one controller (exact values, one
    configuration at a time, for refinement and membership)."""

    def __init__(self, ctrl: PIDPBC, det_margin: float) -> None:
        self.ctrl = ctrl
        self.det_star = ctrl.det_gain(ctrl.q_star)
        self.det_margin = det_margin
        self.level = -np.inf  # set once the level is known
        self.samples_ok: np.ndarray = np.zeros(0, dtype=bool)
        self.samples_Vd: np.ndarray = np.zeros(0)

    def det_ratio(self, q: np.ndarray) -> float:
        return self.ctrl.det_gain(q) / self.det_star

    def md_ratio(self, q: np.ndarray) -> float:
        w = np.linalg.eigvalsh(self.ctrl.desired_inertia(q))
        return float(w[0] / max(abs(w).max(), 1e-300))

    def good(self, q: np.ndarray) -> bool:
        return self.det_ratio(q) > self.det_margin and self.md_ratio(q) > MD_TOLERANCE

    def member(self, q: np.ndarray, v: np.ndarray) -> bool:
        """(q, v) in the certified set: H_d <= level, and the segment q* -> q where V_d <=
        level and A5, A7 hold (see RegionEstimate.contains)."""
        if not self.good(q) or self.ctrl.lyapunov(q, v) > self.level:
            return False
        points, Vd_seg = _segment_potential(self.ctrl, q, SEGMENT_POINTS)
        return bool(np.all(Vd_seg <= self.level) and all(self.good(p) for p in points))

    def draw(
        self, g: np.random.Generator, box: tuple[np.ndarray, np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """A state inside: on a random ray from q* towards a point of the box, before the
        ray leaves the region, and a velocity in the kinetic-energy ellipsoid left there."""
        ctrl, level = self.ctrl, self.level
        target = g.uniform(box[0], box[1])
        points, vals = _segment_potential(ctrl, target, SEGMENT_POINTS)
        ok = [bool(val <= level) and self.good(p) for p, val in zip(points, vals, strict=True)]
        prefix = ok.index(False) if False in ok else len(ok)
        if prefix == 0:
            return None
        q = ctrl.q_star + g.uniform(0.0, prefix / SEGMENT_POINTS) * (target - ctrl.q_star)
        gap = level - ctrl.desired_potential(q)
        try:
            L = np.linalg.cholesky(ctrl.desired_inertia(q))
        except np.linalg.LinAlgError:
            return None
        if gap <= 0:
            return None
        d = g.standard_normal(len(q))
        d /= np.linalg.norm(d)
        v = np.linalg.solve(L.T, d) * g.uniform(0.0, 1.0) * np.sqrt(2.0 * gap)
        return q, v


def _gains_at(ctrl: PIDPBC) -> tuple[float, float, float, np.ndarray, np.ndarray]:
    g = ctrl.gains
    return g.ke, g.ka, g.ku, ctrl.KI, ctrl.KD


def _refine_boundary(
    ctrl: PIDPBC, lo: np.ndarray, hi: np.ndarray, q0: np.ndarray, face: int
) -> np.ndarray:
    """Minimise V_d over one face of the box from a sample on it (L-BFGS-B)."""
    _progress.advance()
    from scipy.optimize import minimize

    i = face // 2
    free = np.array([j for j in range(len(lo)) if j != i], dtype=int)
    if free.size == 0:
        return q0

    def full(x: np.ndarray) -> np.ndarray:
        q = q0.copy()
        q[free] = x
        return q

    res = minimize(
        lambda x: ctrl.desired_potential(full(x)),
        q0[free],
        method="L-BFGS-B",
        bounds=list(zip(lo[free], hi[free], strict=True)),
        options={"maxiter": 60},
    )
    return full(np.asarray(res.x))


def _refine_bad(
    lev: _PidpbcLevel, lo: np.ndarray, hi: np.ndarray, q0: np.ndarray, which: str
) -> np.ndarray:
    """Minimise V_d over the set where ``which`` (A5 or A7) fails, from a sample in it
    (SLSQP); returns q0 when the minimiser leaves the set (by more than 1e-9)."""
    _progress.advance()
    from scipy.optimize import minimize

    ctrl = lev.ctrl
    if which == "A5":

        def cons(q: np.ndarray) -> float:
            return lev.det_margin - lev.det_ratio(q)
    else:

        def cons(q: np.ndarray) -> float:
            return MD_TOLERANCE - lev.md_ratio(q)

    try:
        res = minimize(
            ctrl.desired_potential,
            q0,
            method="SLSQP",
            bounds=list(zip(lo, hi, strict=True)),
            constraints=[{"type": "ineq", "fun": cons}],
            options={"maxiter": 60},
        )
    except (ValueError, np.linalg.LinAlgError):  # pragma: no cover - scipy failure modes
        return q0
    q = np.clip(np.asarray(res.x), lo, hi)
    # SLSQP ends on the constraint's boundary up to rounding (1e-14 here and there)
    return q if cons(q) >= -1e-9 else q0


def _pidpbc_candidates(
    lev: _PidpbcLevel,
    box: tuple[np.ndarray, np.ndarray],
    qs: np.ndarray,
    qb: np.ndarray,
    faces: np.ndarray,
    refine: bool,
) -> list[tuple[float, str, np.ndarray, str]]:
    """Levels that bound the region: (V_d, binding, q, detail) for A7 at q*, the lowest
    sample where A5 or A7 fails and the lowest samples of the boundary, each refined."""
    ctrl, robot = lev.ctrl, lev.ctrl.robot
    lo, hi = box
    ke, ka, ku, KI, KD = _gains_at(ctrl)
    s = robot.s
    inner, outer = _Bank(robot, qs), _Bank(robot, qb)
    det_r = inner.gain_det(ke, ka, ku, KD) / lev.det_star
    md_r = inner.inertia_ratio(ke, ka, ku, KD)
    Vd = inner.potential(ke, ka, ku, KI, ctrl.q_star[s:], ctrl.coupling_potential_star)
    Vb = outer.potential(ke, ka, ku, KI, ctrl.q_star[s:], ctrl.coupling_potential_star)
    lev.samples_ok = (det_r > lev.det_margin) & (md_r > MD_TOLERANCE)
    lev.samples_Vd = Vd
    out: list[tuple[float, str, np.ndarray, str]] = []
    if not lev.good(ctrl.q_star) or not _hessian_ok(ctrl):
        out.append(
            (
                ctrl.desired_potential(ctrl.q_star),
                "equilibrium",
                ctrl.q_star.copy(),
                "A7 fails at q* itself (M_d(q*) or the Hessian of V_d at q* is not "
                "positive definite)",
            )
        )
    for name, bad, what in (
        ("A5", det_r <= lev.det_margin, f"det K(q_u)/det K(q_u*) falls to {lev.det_margin:g}"),
        ("A7", md_r <= MD_TOLERANCE, "M_d(q_u) stops being positive definite"),
    ):
        if np.any(bad):
            k = int(np.flatnonzero(bad)[np.argmin(Vd[bad])])
            q = qs[k]
            if refine:
                qr = _refine_bad(lev, lo, hi, q, name)
                q = qr if ctrl.desired_potential(qr) < Vd[k] else q
            out.append((ctrl.desired_potential(q), name, q, what))
    for k in np.argsort(Vb)[: 2 if refine else 1]:
        q = qb[k]
        if refine:
            qr = _refine_boundary(ctrl, lo, hi, q, int(faces[k]))
            q = qr if ctrl.desired_potential(qr) < Vb[k] else q
        i = int(faces[k]) // 2
        side = "lower" if faces[k] % 2 == 0 else "upper"
        out.append(
            (
                ctrl.desired_potential(q),
                "domain",
                q,
                f"V_d reaches the level on the {side} face "
                f"{robot.coordinate_names[i]} = {q[i]:.4g} of the domain",
            )
        )
    return out


def _pidpbc_region(
    ctrl: PIDPBC,
    box: tuple[np.ndarray, np.ndarray],
    samples: int,
    seed: int,
    det_margin: float,
    refine: bool,
) -> RegionEstimate:
    """:func:`region_of_attraction` for a PID-PBC (see the module docstring)."""
    robot = ctrl.robot
    lo, hi = box
    rng = np.random.default_rng(seed)
    qs = rng.uniform(lo, hi, size=(samples, robot.n))
    nb = max(4 * robot.n, samples // 4)
    qb, faces = _boundary_samples(rng, lo, hi, nb)
    lev = _PidpbcLevel(ctrl, det_margin)
    Vd_star = ctrl.desired_potential(ctrl.q_star)
    candidates = _pidpbc_candidates(lev, box, qs, qb, faces, refine)
    level, binding, where, what = min(candidates, key=lambda c: c[0])
    if binding != "equilibrium" and any(c[1] == "equilibrium" for c in candidates):
        level, binding, where, what = next(c for c in candidates if c[1] == "equilibrium")
    lev.level = level = max(level, Vd_star)
    good = lev.samples_ok & (lev.samples_Vd <= level)
    inside = [] if level <= Vd_star else [q for q in qs[good] if lev.member(q, 0 * q)]
    extent = (np.min(inside, axis=0), np.max(inside, axis=0)) if inside else None
    return RegionEstimate(
        controller=repr(ctrl),
        lyapunov="H_d (eq. (33) [tilhd])",
        level=float(level),
        minimum=float(Vd_star),
        binding=binding,
        binding_q=np.asarray(where, dtype=float),
        binding_state=None,
        detail=what,
        samples=samples,
        boundary_samples=nb,
        seed=seed,
        domain=box,
        fraction=len(inside) / samples,
        extent=extent,
        coordinate_names=robot.coordinate_names,
        robot_name=robot.name,
        _member=lev.member,
        _draw=functools.partial(lev.draw, box=box),
    )


def _segment_potential(ctrl: PIDPBC, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """V_d at the k - 1 interior points t = j/k of the segment from q* to q, (k - 1, n) and
    (k - 1,).

    V_N along the segment is integrated from q_u* (path independent under A6):
    :math:`V_N(p_u(t)) = V_N(q_u^\\star) + \\int_0^t m_{aa}^{-1} m_{au}(p_u(\\tau))
    (q_u - q_u^\\star)\\,d\\tau`, by 4-point Gauss-Legendre on each of the k pieces (4 (k - 1)
    mass matrices instead of a quadrature from 0 at every point).
    """
    robot = ctrl.robot
    s = robot.s
    g = ctrl.gains
    dq = q - ctrl.q_star
    nodes, weights = np.polynomial.legendre.leggauss(4)
    VN = np.array(ctrl.coupling_potential_star, dtype=float)
    points, values = [], []
    for j in range(1, k):
        a, b = (j - 1) / k, j / k
        for x, w in zip(nodes, weights, strict=True):
            t = a + (b - a) * (x + 1.0) / 2.0
            VN = VN + (b - a) / 2.0 * w * (robot.coupling_matrix(ctrl.q_star + t * dq) @ dq[:s])
        p = ctrl.q_star + (j / k) * dq
        wv = g.ka * (p[s:] - ctrl.q_star[s:]) + (g.ka - g.ku) * (VN - ctrl.coupling_potential_star)
        points.append(p)
        values.append(g.ke * g.ku * robot.unactuated_potential(p[:s]) + 0.5 * wv @ ctrl.KI @ wv)
    return np.array(points), np.array(values)


def _hessian_ok(ctrl: PIDPBC) -> bool:
    """The Hessian of V_d at q* (A7's isolated minimum, see PIDPBC.check_gains) is > 0."""
    robot = ctrl.robot
    g, s, m = ctrl.gains, robot.s, robot.m
    X = robot.coupling_matrix(ctrl.q_star)
    J = np.hstack([(g.ka - g.ku) * X, g.ka * np.eye(m)])
    H = J.T @ ctrl.KI @ J
    H[:s, :s] += g.ke * g.ku * robot.potential_hessian(ctrl.q_star)[:s, :s]
    w = np.linalg.eigvalsh(H)
    return bool(w[0] > 1e-12 * max(abs(w[-1]), 1e-300))


# ---------------------------------------------------------------------------- quadratic
def _ball(rng: np.random.Generator, count: int, dim: int) -> np.ndarray:
    """``count`` points uniform in the unit ball of R^dim."""
    d = rng.standard_normal((count, dim))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d * rng.uniform(0.0, 1.0, (count, 1)) ** (1.0 / dim)


def _quadratic_region(
    ctrl: QuadraticLyapunov, box: Box, samples: int, seed: int, refine: bool
) -> RegionEstimate:
    """:func:`region_of_attraction` for a controller with a quadratic Lyapunov function
    :math:`V = \\tilde x^\\top P \\tilde x`, :math:`\\tilde x = (q - q^\\star, \\dot q)`.

    The ellipsoid :math:`\\{V \\le c\\}` is connected and convex. It stays in the box while
    :math:`c \\le \\min_{i, b} (b - q_i^\\star)^2 / (P^{-1})_{ii}` over the box's bounds b
    (the minimum of V on the face :math:`q_i = b`, closed form). Within it,
    :math:`\\dot V = 2\\tilde x^\\top P f(x)` of the nonlinear closed loop is evaluated at
    seeded states uniform in the ellipsoid (``ctrl.lyapunov_rate``), in two rounds, the
    second inside the level the first left; c is lowered to the smallest V where
    :math:`\\dot V \\ge 0`, then by SLSQP over that set from the best such state. Inside,
    V decreases strictly along every trajectory: asymptotic stability, no LaSalle needed.
    """
    robot = ctrl.robot
    n = robot.n
    lo, hi = box
    q_star = np.asarray(ctrl.q_star, dtype=float)
    P = np.asarray(ctrl.P, dtype=float)
    Pinv = np.linalg.inv(P)
    L = np.linalg.cholesky(P)
    faces = [
        (float((b - q_star[i]) ** 2 / Pinv[i, i]), i, b) for i in range(n) for b in (lo[i], hi[i])
    ]
    c_box, i_box, b_box = min(faces)
    e_box = Pinv[:, i_box] * (b_box - q_star[i_box]) / Pinv[i_box, i_box]  # argmin on the face
    level, binding, where = c_box, "domain", e_box
    detail = (
        f"the ellipsoid touches the face {robot.coordinate_names[i_box]} = {b_box:.4g} "
        "of the domain"
    )
    rng = np.random.default_rng(seed)

    def V(e: np.ndarray) -> float:
        return float(e @ P @ e)

    def rate(e: np.ndarray) -> float:
        return ctrl.lyapunov_rate(q_star + e[:n], e[n:])

    for _ in range(2):
        E = np.sqrt(level) * np.linalg.solve(L.T, _ball(rng, samples, 2 * n).T).T
        Vs = np.einsum("ki,ij,kj->k", E, P, E)
        rates = np.array([rate(e) for e in E])
        bad = (rates >= 0.0) & (Vs > 0.0)
        if np.any(bad):
            k = int(np.flatnonzero(bad)[np.argmin(Vs[bad])])
            e = E[k]
            if refine:
                e = _refine_rate(V, rate, e)
            if V(e) < level:
                level, binding, where = V(e), "dV/dt", e
                detail = f"dV/dt = {rate(e):.3g} >= 0 of the nonlinear closed loop at this state"

    def member(q: np.ndarray, v: np.ndarray) -> bool:
        return ctrl.lyapunov(q, v) <= level

    def draw(g: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | None:
        e = np.sqrt(level) * np.linalg.solve(L.T, _ball(g, 1, 2 * n)[0])
        return q_star + e[:n], e[n:]

    frac, extent = _ellipsoid_at_rest(P[:n, :n], q_star, box, level, samples, seed)
    return RegionEstimate(
        controller=repr(ctrl),
        lyapunov="x^T P x (LQR)",
        level=float(level),
        minimum=0.0,
        binding=binding,
        binding_q=q_star + where[:n],
        binding_state=np.concatenate([q_star + where[:n], where[n:]]),
        detail=detail,
        samples=2 * samples,
        boundary_samples=0,
        seed=seed,
        domain=box,
        fraction=frac,
        extent=extent,
        coordinate_names=robot.coordinate_names,
        robot_name=robot.name,
        _member=member,
        _draw=draw,
    )


def _ellipsoid_at_rest(
    Pqq: np.ndarray, q_star: np.ndarray, box: Box, level: float, samples: int, seed: int
) -> tuple[float, Box]:
    """The share of ``samples`` seeded configurations of the box, at rest, inside
    :math:`\\{\\tilde q^\\top P_{qq} \\tilde q \\le c\\}`, and that ellipse's extent
    per coordinate (its half-width :math:`\\sqrt{c\\,(P_{qq}^{-1})_{ii}}`), clipped to the
    box."""
    lo, hi = box
    qs = np.random.default_rng([seed, 2]).uniform(lo, hi, size=(samples, len(q_star)))
    frac = float(np.mean(np.einsum("ki,ij,kj->k", qs - q_star, Pqq, qs - q_star) <= level))
    half = np.sqrt(level * np.diag(np.linalg.inv(Pqq)))
    return frac, (np.maximum(q_star - half, lo), np.minimum(q_star + half, hi))


def _refine_rate(
    V: Callable[[np.ndarray], float], rate: Callable[[np.ndarray], float], e0: np.ndarray
) -> np.ndarray:
    """The state of smallest V where dV/dt >= 0, from e0 (SLSQP); e0 if it fails."""
    _progress.advance()
    from scipy.optimize import minimize

    try:
        res = minimize(
            V,
            e0,
            method="SLSQP",
            constraints=[{"type": "ineq", "fun": rate}],
            options={"maxiter": 60},
        )
    except (ValueError, np.linalg.LinAlgError, PidPbcError):  # pragma: no cover
        return e0
    e = np.asarray(res.x)
    return e if rate(e) >= 0.0 and V(e) > 0.0 else e0


# ---------------------------------------------------------------------------- entry point
@_progress.reports_progress("region_of_attraction", "minimisation")
def region_of_attraction(
    ctrl: Controller,
    domain: DomainLike = None,
    samples: int = 2048,
    seed: SeedLike = 0,
    *,
    progress: bool = False,
    det_margin: float = DET_MARGIN,
    refine: bool = True,
) -> RegionEstimate:
    """Certified region of attraction of a controller: the largest sub-level set of its
    Lyapunov function that lies in ``domain`` where the conditions behind it hold.

    * **PID-PBC** (:class:`~pidpbc_pin.PIDPBC`, exact derivative): the connected component
      around (q*, 0) of :math:`\\{H_d \\le c\\}` (eq. (33) [tilhd]), with c the smallest value of
      V_d
      (eq. (34) [vdph]) over the samples where A5 fails (:math:`\\det K(q_u)/\\det K(q_u^\\star)
      \\le`
      ``det_margin``, a floor that keeps the law far from singular) or A7 fails
      (:math:`M_d(q_u)` not positive definite, smallest eigenvalue under
      :data:`MD_TOLERANCE` of the largest), and over samples of the domain's boundary. The
      binding samples are refined by a local minimisation of V_d over the failing set or the
      face (L-BFGS-B, SLSQP), which can only lower c. If A7 fails at q* itself the region
      is empty. Inside, :math:`\\dot H_d = -\\|y_d\\|^2_{K_P} \\le 0` (eq. (29) [dotu]): the set is
      invariant and bounded, and the trajectories converge to q* by LaSalle's principle when
      y_d is detectable (Prop. 3 (ii); Prop. 5 under A9).
    * **A controller with a quadratic Lyapunov function** :math:`V = \\tilde x^\\top P
      \\tilde x` (the :class:`~pidpbc_pin.LQR` baseline, ``ctrl.P``, ``ctrl.lyapunov_rate``):
      the ellipsoid :math:`\\{V \\le c\\}`, c the largest level inside the domain (closed
      form) lowered to the smallest V at seeded states of the ellipsoid where the nonlinear
      closed loop's :math:`\\dot V = 2 \\tilde x^\\top P f(x) \\ge 0` (two rounds of
      ``samples`` states, then SLSQP from the best); inside, V decreases strictly.

    Args:
        ctrl: the controller.
        domain: configuration box, as for :func:`~pidpbc_pin.check_assumptions` (``None``:
            the robot's default domain; a dict joint -> (lower, upper); or a pair of arrays).
            It must contain q*.
        samples: interior samples (seeded, uniform in the box); a quarter as many more are
            drawn on its faces.
        seed: seed of the samples: an int, a ``numpy.random.Generator`` (drawn from once)
            or a ``numpy.random.SeedSequence``; the result records the int used.
        progress: a tqdm bar on stderr counting the local minimisations that lower the
            level (the slow steps).
        det_margin: floor of det K(q_u)/det K(q_u*) (PID-PBC only), in (0, 1).
        refine: lower the binding samples' level by local minimisation (recommended).

    Returns:
        A :class:`RegionEstimate` (``level``, ``contains(q, v)``, ``binding``, ``binding_q``,
        ``sample``, text and HTML summaries): evidence on samples, not a proof.

    Raises:
        ConfigurationError: a filtered-derivative PID-PBC (which has no H_d: its dynamic
            filter adds a state), a controller without a Lyapunov function, q* outside the
            domain, bad ``samples``, ``seed`` or ``det_margin``.
    """
    samples = validation.samples(samples)
    seed = validation.seed(seed)
    if isinstance(det_margin, bool) or not (
        isinstance(det_margin, (int, float)) and 0.0 < det_margin < 1.0
    ):
        raise ConfigurationError(f"det_margin must be a number in (0, 1), got {det_margin!r}")
    from ..controller import PIDPBC

    robot = getattr(ctrl, "robot", None)
    if robot is None:
        raise ConfigurationError(
            f"region_of_attraction needs a pidpbc_pin controller (PIDPBC or LQR), got "
            f"{type(ctrl).__name__}"
        )
    box = validation.domain(robot, domain)
    q_star = np.asarray(ctrl.q_star, dtype=float)
    if np.any(q_star < box[0]) or np.any(q_star > box[1]):
        raise ConfigurationError(
            "the domain must contain the equilibrium q* = "
            + np.array2string(q_star, precision=4, separator=", ")
            + "; it is "
            + domain_text(robot.coordinate_names, box)
        )
    if isinstance(ctrl, PIDPBC):
        if ctrl.derivative != "exact":
            raise ConfigurationError(
                "region_of_attraction needs the exact derivative (derivative='exact'): with "
                "the filtered derivative of eq. (17) [appdif] the filter state z2 enters the "
                "loop and H_d is no longer its Lyapunov function"
            )
        return _pidpbc_region(ctrl, box, samples, seed, float(det_margin), bool(refine))
    if isinstance(ctrl, QuadraticLyapunov):
        return _quadratic_region(ctrl, box, samples, seed, bool(refine))
    raise ConfigurationError(
        f"region_of_attraction does not know the Lyapunov function of {type(ctrl).__name__}; "
        "it takes a PIDPBC (H_d) or an LQR (x^T P x)"
    )
