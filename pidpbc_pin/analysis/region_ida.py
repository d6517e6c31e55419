"""The certified region of attraction of an :class:`~pidpbc_pin.IDAPBC`: the largest
sub-level set of its H_d inside the domain where the design holds.

Along the IDA-PBC closed loop (:mod:`pidpbc_pin.ida.controller`)

.. math::

    H_d = \\tfrac12 p^\\top M_d^{-1}(q_r) p + V_d(q),\\qquad
    \\dot H_d = -\\tilde p^\\top G K_v G^\\top \\tilde p \\le 0,

wherever the design holds: q_r inside the interval on which the matching ODEs were solved
and on whose grid M_d > 0 and V_d's minimum is strict (:func:`~pidpbc_pin.check_idapbc`).
With M_d > 0, :math:`H_d \\ge V_d`, so the component around (q*, 0) of
:math:`\\{H_d \\le c\\}` projects onto the component of :math:`\\{V_d \\le c\\}` around q*. It
is compact and positively invariant (every run from it stays where the design holds) when
c is below V_d on the boundary of D' = the configuration box with q_r cut to the interval:

.. math::

    c^\\star = \\min\\Big(V_p(q_r^{lo}),\\ V_p(q_r^{hi}),\\
        \\min_{q \\in \\partial D',\\ q_r \\ne q_r^{lo}, q_r^{hi}} V_d(q)\\Big),

the first two being the exact minima of V_d on the interval's ends
(:math:`V_d = V_p(q_r) + \\tfrac12 z^\\top P z \\ge V_p(q_r)`, equal on the valley z = 0:
:meth:`IDAPBC.certified_level <pidpbc_pin.IDAPBC.certified_level>` is their minimum, so
the region's level is at most it), the last one estimated on seeded samples of the other
faces and lowered by a local minimisation (L-BFGS-B) from the lowest. **Torque limits**
:math:`|\\tau_i| \\le b_i`: on the ray :math:`\\dot q = \\alpha w_k` at an interior sample
q_k, the law is exactly quadratic in alpha (every term of the bracket is a constant, or
quadratic in :math:`\\tilde p`, and :math:`K_v \\tilde p` is linear), so
:math:`\\tau(\\alpha) = c + \\beta\\alpha + \\gamma\\alpha^2` from three evaluations of the
torque, the first alpha at a bound is solved in closed form, and
:math:`H_d = V_d(q_k) + \\tfrac12\\alpha^2 w_k^\\top M M_d^{-1} M w_k` there caps c (then
SLSQP over (q, v) lowers it). Evidence on samples, not a proof; convergence inside rests on
LaSalle's argument, which runs check.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import _progress
from .._lazy import LazyModule
from ..errors import PidPbcError
from ..ida import IDAPBC

#: scipy.optimize, imported by the first search (the analysis layer loads without it)
optimize = LazyModule("scipy.optimize")

__all__ = ["LYAPUNOV", "SEGMENT_POINTS", "ida_region"]

#: The Lyapunov function's name in :class:`~pidpbc_pin.RegionEstimate`.
LYAPUNOV = "H_d = 1/2 p^T M_d^-1 p + V_d (IDA-PBC)"
#: Points of the segment from q* to q that the membership test checks.
SEGMENT_POINTS = 24


class _IdaLevel:
    """H_d, V_d and the torque of one IDA-PBC on a box D' (q_r cut to the interval)."""

    def __init__(self, ctrl: IDAPBC, box: tuple[np.ndarray, np.ndarray]) -> None:
        self.ctrl = ctrl
        self.box = box
        self.level = 0.0

    def inside(self, q: np.ndarray) -> bool:
        lo, hi = self.box
        a, b = self.ctrl.interval
        r = self.ctrl.r
        return bool(np.all(q >= lo) and np.all(q <= hi) and a < q[r] < b)

    def member(self, q: np.ndarray, v: np.ndarray) -> bool:
        """H_d(q, v) <= level, and the segment q* -> q inside D' with V_d <= level."""
        ctrl = self.ctrl
        if not self.inside(q) or ctrl.lyapunov(q, v) > self.level:
            return False
        t = np.arange(1, SEGMENT_POINTS) / SEGMENT_POINTS
        return all(
            ctrl.desired_potential(ctrl.q_star + s * (q - ctrl.q_star)) <= self.level for s in t
        )

    def kinetic_cholesky(self, q: np.ndarray) -> np.ndarray:
        """L with L L^T = M M_d^-1 M (the kinetic energy 1/2 qdot^T L L^T qdot of H_d)."""
        M = self.ctrl.robot.mass_matrix(q)
        K = M @ np.linalg.solve(self.ctrl.desired_inertia(q), M)
        return np.asarray(np.linalg.cholesky(0.5 * (K + K.T)))

    def draw(self, g: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | None:
        """A state on a random ray from q* before it leaves the region, with a velocity in
        the kinetic-energy ellipsoid left there."""
        ctrl = self.ctrl
        target = g.uniform(*self.box)
        t = np.arange(1, SEGMENT_POINTS) / SEGMENT_POINTS
        ok = [
            self.inside(p) and ctrl.desired_potential(p) <= self.level
            for p in (ctrl.q_star + s * (target - ctrl.q_star) for s in t)
        ]
        prefix = ok.index(False) if False in ok else len(ok)
        if prefix == 0:
            return None
        q = ctrl.q_star + g.uniform(0.0, prefix / SEGMENT_POINTS) * (target - ctrl.q_star)
        gap = self.level - ctrl.desired_potential(q)
        if gap <= 0:
            return None
        d = g.standard_normal(len(q))
        d /= np.linalg.norm(d)
        v = np.linalg.solve(self.kinetic_cholesky(q).T, d) * g.uniform() * np.sqrt(2.0 * gap)
        return q, v


def _cut_box(ctrl: IDAPBC, box: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The box with q_r cut to the design's interval (read-only arrays)."""
    lo, hi = np.array(box[0], dtype=float), np.array(box[1], dtype=float)
    r = ctrl.r
    lo[r] = max(lo[r], ctrl.interval[0])
    hi[r] = min(hi[r], ctrl.interval[1])
    lo.setflags(write=False)
    hi.setflags(write=False)
    return lo, hi


def _valley(ctrl: IDAPBC, s: float) -> np.ndarray:
    """The configuration with q_r = s on V_d's valley z = 0 (V_d = V_p(s) there)."""
    q = np.array(ctrl.q_star, dtype=float)
    q[ctrl.r] = s
    others = [k for k in range(ctrl.robot.n) if k != ctrl.r]
    q[others] -= ctrl.characteristic(q)
    return q


def _face_samples(
    rng: np.random.Generator, box: tuple[np.ndarray, np.ndarray], faces: list[int], count: int
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` seeded configurations spread evenly over the given faces (2 i: q_i = lo_i,
    2 i + 1: q_i = hi_i)."""
    lo, hi = box
    which = np.array(faces, dtype=int)[np.arange(count) % len(faces)]
    qs = rng.uniform(lo, hi, size=(count, len(lo)))
    i = which // 2
    qs[np.arange(count), i] = np.where(which % 2 == 0, lo[i], hi[i])
    return qs, which


def _refine_face(
    ctrl: IDAPBC, box: tuple[np.ndarray, np.ndarray], q0: np.ndarray, face: int
) -> np.ndarray:
    """V_d minimised over one face from q0 (L-BFGS-B); q0 when it does not go lower."""
    _progress.advance()
    lo, hi = box
    i = face // 2
    free = np.array([j for j in range(len(lo)) if j != i], dtype=int)

    def full(x: np.ndarray) -> np.ndarray:
        q = q0.copy()
        q[free] = x
        return q

    def f(x: np.ndarray) -> float:
        try:
            return ctrl.desired_potential(full(x))
        except PidPbcError:
            return np.inf

    res = optimize.minimize(
        f,
        q0[free],
        method="L-BFGS-B",
        bounds=list(zip(lo[free], hi[free], strict=True)),
        options={"maxiter": 60},
    )
    q = full(np.clip(np.asarray(res.x), lo[free], hi[free]))
    return q if f(q[free]) < ctrl.desired_potential(q0) else q0


def _rays(
    ctrl: IDAPBC, qs: np.ndarray, ws: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(V_d, c, beta, gamma, kinetic) at the samples: tau(alpha) = c + beta alpha + gamma
    alpha^2 on qdot = alpha w (from tau at alpha = 0, 1, -1), H_d = V_d + kinetic alpha^2."""
    N, m = len(qs), ctrl.robot.m
    Vd, kin = np.empty(N), np.empty(N)
    c, beta, gamma = np.empty((N, m)), np.empty((N, m)), np.empty((N, m))
    for k, (q, w) in enumerate(zip(qs, ws, strict=True)):
        t0, tp, tm = ctrl.torque(q, 0 * w), ctrl.torque(q, w), ctrl.torque(q, -w)
        c[k], beta[k], gamma[k] = t0, 0.5 * (tp - tm), 0.5 * (tp + tm) - t0
        Vd[k] = ctrl.desired_potential(q)
        kin[k] = ctrl.lyapunov(q, w) - Vd[k]
    return Vd, c, beta, gamma, kin


def _crossing(c: np.ndarray, beta: np.ndarray, gamma: np.ndarray, limit: np.ndarray) -> float:
    """The smallest alpha >= 0 where some |c_i + beta_i alpha + gamma_i alpha^2| reaches
    limit_i on one ray (0 when it is already there, inf when never)."""
    if np.any(np.abs(c) >= limit):
        return 0.0
    roots = [
        x.real
        for i in range(len(c))
        if np.isfinite(limit[i])
        for b in (limit[i], -limit[i])
        for x in np.roots(np.trim_zeros([gamma[i], beta[i], c[i] - b], "f") or [1.0])
        if abs(x.imag) <= 1e-12 * max(1.0, abs(x.real)) and x.real >= 0.0
    ]
    return float(min(roots, default=np.inf))


def _peak(c: np.ndarray, beta: np.ndarray, gamma: np.ndarray, amax: np.ndarray) -> np.ndarray:
    """max over rows and alpha in [0, amax] of |c + beta alpha + gamma alpha^2|, (m,)."""
    a = amax[:, None]
    vals = [np.abs(c), np.abs(c + beta * a + gamma * a**2)]
    with np.errstate(divide="ignore", invalid="ignore"):
        av = np.where(gamma != 0, -beta / (2.0 * np.where(gamma != 0, gamma, 1.0)), -1.0)
    av = np.clip(av, 0.0, a)
    vals.append(np.abs(c + beta * av + gamma * av**2))
    return np.asarray(np.max(np.max(vals, axis=0), axis=0))


def _refine_torque(lev: _IdaLevel, x0: np.ndarray, i: int, sign: float, limit: float) -> np.ndarray:
    """The state (q, v) of smallest H_d with sign tau_i >= limit, from x0 (SLSQP, q in the
    box); x0 when the minimiser fails or does not go lower."""
    _progress.advance()
    ctrl, n = lev.ctrl, lev.ctrl.robot.n

    def cons(x: np.ndarray) -> float:
        try:
            return float(sign * ctrl.torque(x[:n], x[n:])[i] - limit)
        except PidPbcError:
            return -1.0

    def H(x: np.ndarray) -> float:
        try:
            return float(ctrl.lyapunov(x[:n], x[n:]))
        except PidPbcError:
            return np.inf

    a, b = ctrl.interval
    lo, hi = np.array(lev.box[0]), np.array(lev.box[1])
    lo[ctrl.r], hi[ctrl.r] = (
        max(lo[ctrl.r], a + 1e-9 * (b - a)),
        min(hi[ctrl.r], b - 1e-9 * (b - a)),
    )
    bounds = list(zip(lo, hi, strict=True)) + [(None, None)] * n
    try:
        res = optimize.minimize(
            H, x0, method="SLSQP", bounds=bounds,
            constraints=[{"type": "ineq", "fun": cons}], options={"maxiter": 60},
        )  # fmt: skip
    except (ValueError, np.linalg.LinAlgError):  # pragma: no cover - scipy failure modes
        return x0
    x = np.asarray(res.x, dtype=float).copy()
    x[:n] = np.clip(x[:n], lo, hi)
    return x if cons(x) >= -1e-9 * max(limit, 1.0) and H(x) < H(x0) else x0


def ida_region(
    ctrl: IDAPBC,
    box: tuple[np.ndarray, np.ndarray],
    samples: int,
    seed: int,
    refine: bool,
    limit: np.ndarray | None,
) -> dict[str, Any]:
    """The fields of :class:`~pidpbc_pin.RegionEstimate` for an IDA-PBC (module docstring):
    ``samples`` seeded interior samples of D' (the box, q_r cut to the interval), a quarter
    as many on its faces other than the interval's ends, one seeded velocity ray each."""
    robot = ctrl.robot
    n, r, s = robot.n, ctrl.r, robot.s
    D = _cut_box(ctrl, box)
    lo, hi = D
    names = robot.coordinate_names
    unit = "m" if robot.joint_kinds[r] == "prismatic" else "rad"
    candidates: list[tuple[float, str, np.ndarray, str]] = []
    ends = ((0, ctrl.interval[0], "lower"), (-1, ctrl.interval[1], "upper"))
    for k, end, side in ends:
        if (lo[r] <= end) if side == "lower" else (hi[r] >= end):
            candidates.append(
                (
                    float(ctrl.table.values[k, n]),
                    "interval",
                    _valley(ctrl, end),
                    f"V_p reaches the level at the {side} end {names[r]} = {end:.4g} {unit} of "
                    "the interval where the design holds (M_d > 0, V_d minimum, ODE solved)",
                )
            )
    faces = [
        2 * i + j
        for i in range(n)
        for j in (0, 1)
        if not (i == r and (lo[r], hi[r])[j] == ctrl.interval[j])
    ]
    rng = np.random.default_rng(seed)
    qs = rng.uniform(lo, hi, size=(samples, n))
    qs[:, r] = np.clip(qs[:, r], *np.nextafter(ctrl.interval, np.mean(ctrl.interval)))
    nb = max(4 * n, samples // 4) if faces else 0
    if faces:
        qb, which = _face_samples(rng, D, faces, nb)
        Vb = np.array([ctrl.desired_potential(q) for q in qb])
        for k in np.argsort(Vb)[: 2 if refine else 1]:
            q = _refine_face(ctrl, D, qb[k], int(which[k])) if refine else qb[k]
            i = int(which[k]) // 2
            side = "lower" if which[k] % 2 == 0 else "upper"
            candidates.append(
                (
                    ctrl.desired_potential(q),
                    "domain",
                    q,
                    f"V_d reaches the level on the {side} face {names[i]} = {q[i]:.4g} of the "
                    "domain",
                )
            )
    level, binding, where, what = min(candidates, key=lambda c: c[0])
    ws = np.random.default_rng([seed, 3]).standard_normal((samples, n))
    ws /= np.linalg.norm(ws, axis=1, keepdims=True)
    Vd, c, beta, gamma, kin = _rays(ctrl, qs, ws)
    lev = _IdaLevel(ctrl, D)
    state: np.ndarray | None = None
    if limit is not None:
        alpha = np.full(samples, np.inf)
        for j in np.flatnonzero(Vd < level):
            alpha[j] = _crossing(c[j], beta[j], gamma[j], limit)
        H = np.where(np.isfinite(alpha), Vd + kin * alpha**2, np.inf)
        k = int(np.argmin(H))
        if H[k] < level:
            x = np.concatenate([qs[k], alpha[k] * ws[k]])
            tau = c[k] + beta[k] * alpha[k] + gamma[k] * alpha[k] ** 2
            i = int(np.argmax(np.abs(tau) / limit))
            if refine:
                x = _refine_torque(lev, x, i, 1.0 if tau[i] >= 0 else -1.0, float(limit[i]))
            level, binding, where, state = ctrl.lyapunov(x[:n], x[n:]), "torque", x[:n], x
            tu = "N" if robot.joint_kinds[s + i] == "prismatic" else "N m"
            what = (
                f"|tau| of {names[s + i]} reaches its limit {float(limit[i]):.4g} {tu} at this "
                "state (qdot = " + np.array2string(x[n:], precision=4, separator=", ") + ")"
            )
    lev.level = level = max(float(level), 0.0)
    below = Vd < level
    amax = np.sqrt(np.maximum(level - Vd, 0.0) / kin)
    peak = (
        _peak(c[below], beta[below], gamma[below], amax[below])
        if np.any(below)
        else np.abs(ctrl.torque(ctrl.q_star, np.zeros(n)))
    )
    inside = np.array([bool(b) and lev.member(q, 0 * q) for q, b in zip(qs, below, strict=True)])
    extent = (qs[inside].min(axis=0), qs[inside].max(axis=0)) if np.any(inside) else None
    return {
        "controller": repr(ctrl),
        "lyapunov": LYAPUNOV,
        "level": float(level),
        "minimum": 0.0,
        "binding": binding,
        "binding_q": np.asarray(where, dtype=float),
        "binding_state": state,
        "detail": what,
        "samples": samples,
        "boundary_samples": nb,
        "seed": seed,
        "domain": D,
        "fraction": float(np.mean(inside)),
        "extent": extent,
        "coordinate_names": robot.coordinate_names,
        "robot_name": robot.name,
        "torque_limit": None if limit is None else np.array(limit),
        "peak_torque": np.asarray(peak, dtype=float),
        "_member": lev.member,
        "_draw": lev.draw,
    }
