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

from ..ida import IDAPBC
from ._box import SEGMENT_POINTS, Level, Rays, face_detail, face_samples, refine_face
from ._types import Box

__all__ = ["LYAPUNOV", "SEGMENT_POINTS", "ida_region"]

#: The Lyapunov function's name in :class:`~pidpbc_pin.RegionEstimate`.
LYAPUNOV = "H_d = 1/2 p^T M_d^-1 p + V_d (IDA-PBC)"


class _IdaLevel(Level):
    """H_d, V_d and the torque of one IDA-PBC on a box D' (q_r cut to the interval)."""

    ctrl: IDAPBC

    def inside(self, q: np.ndarray) -> bool:
        lo, hi = self.box
        a, b = self.ctrl.interval
        return bool(np.all(q >= lo) and np.all(q <= hi) and a < q[self.ctrl.r] < b)

    def segment_ok(self, q: np.ndarray) -> np.ndarray:
        """Per interior point of the segment q* -> q: inside D' with V_d <= level."""
        ctrl = self.ctrl
        t = np.arange(1, SEGMENT_POINTS) / SEGMENT_POINTS
        points = ctrl.q_star + t[:, None] * (q - ctrl.q_star)
        return np.array(
            [self.inside(p) and ctrl.desired_potential(p) <= self.level for p in points]
        )

    def member(self, q: np.ndarray, v: np.ndarray) -> bool:
        """H_d(q, v) <= level, and the segment q* -> q inside D' with V_d <= level."""
        if not self.inside(q) or self.ctrl.lyapunov(q, v) > self.level:
            return False
        return bool(self.segment_ok(q).all())

    def cholesky(self, q: np.ndarray) -> np.ndarray:
        """L with L L^T = M M_d^-1 M (the kinetic energy 1/2 qdot^T L L^T qdot of H_d)."""
        M = self.ctrl.robot.mass_matrix(q)
        K = M @ np.linalg.solve(self.ctrl.desired_inertia(q), M)
        return np.asarray(np.linalg.cholesky(0.5 * (K + K.T)))


def _cut_box(ctrl: IDAPBC, box: tuple[np.ndarray, np.ndarray], slack: float = 0.0) -> Box:
    """The box with q_r cut to the design's interval, ``slack`` times its length inside its
    ends (read-only arrays)."""
    lo, hi = np.array(box[0], dtype=float), np.array(box[1], dtype=float)
    a, b = ctrl.interval
    r = ctrl.r
    lo[r], hi[r] = max(lo[r], a + slack * (b - a)), min(hi[r], b - slack * (b - a))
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


def _rays(ctrl: IDAPBC, qs: np.ndarray, ws: np.ndarray) -> Rays:
    """The torque and H_d on qdot = alpha w at the samples: tau(alpha) = c + beta alpha +
    gamma alpha^2 from tau at alpha = 0, 1, -1, and H_d = V_d + kinetic alpha^2."""
    N, m = len(qs), ctrl.robot.m
    Vd, kin = np.empty(N), np.empty(N)
    c, beta, gamma = np.empty((N, m)), np.empty((N, m)), np.empty((N, m))
    for k, (q, w) in enumerate(zip(qs, ws, strict=True)):
        t0, tp, tm = ctrl.torque(q, 0 * w), ctrl.torque(q, w), ctrl.torque(q, -w)
        c[k], beta[k], gamma[k] = t0, 0.5 * (tp - tm), 0.5 * (tp + tm) - t0
        Vd[k] = ctrl.desired_potential(q)
        kin[k] = ctrl.lyapunov(q, w) - Vd[k]
    return Rays(qs, ws, Vd, kin, c, beta, gamma)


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
    n, r = robot.n, ctrl.r
    D = _cut_box(ctrl, box)
    lo, hi = D
    names = robot.coordinate_names
    unit = "m" if robot.joint_kinds[r] == "prismatic" else "rad"
    ends = [j for j in (0, 1) if D[j][r] == ctrl.interval[j]]  # the interval's, in the box
    candidates: list[tuple[float, str, np.ndarray, str]] = [
        (
            float(ctrl.table.values[-j, n]),
            "interval",
            _valley(ctrl, ctrl.interval[j]),
            f"V_p reaches the level at the {('lower', 'upper')[j]} end {names[r]} = "
            f"{ctrl.interval[j]:.4g} {unit} of the interval where the design holds (M_d > 0, "
            "V_d minimum, ODE solved)",
        )
        for j in ends
    ]
    faces = [2 * i + j for i in range(n) for j in (0, 1) if not (i == r and j in ends)]
    rng = np.random.default_rng(seed)
    qs = rng.uniform(lo, hi, size=(samples, n))
    qs[:, r] = np.clip(qs[:, r], *np.nextafter(ctrl.interval, np.mean(ctrl.interval)))
    nb = max(4 * n, samples // 4) if faces else 0
    if faces:
        qb, which = face_samples(rng, lo, hi, nb, faces)
        Vb = np.array([ctrl.desired_potential(q) for q in qb])
        for k in np.argsort(Vb)[: 2 if refine else 1]:
            q = refine_face(ctrl.desired_potential, D, qb[k], int(which[k])) if refine else qb[k]
            detail = face_detail(names, q, int(which[k]))
            candidates.append((ctrl.desired_potential(q), "domain", q, detail))
    level, binding, where, what = min(candidates, key=lambda c: c[0])
    ws = np.random.default_rng([seed, 3]).standard_normal((samples, n))
    ws /= np.linalg.norm(ws, axis=1, keepdims=True)
    rays = _rays(ctrl, qs, ws)
    lev = _IdaLevel(ctrl, D)
    state: np.ndarray | None = None
    hit = None
    if limit is not None:
        inner = _cut_box(ctrl, D, 1e-9) if refine else None
        hit = rays.binding(robot, limit, level, ctrl.lyapunov, ctrl.torque, inner)
    if hit is not None:
        level, state, what = hit
        binding, where = "torque", state[:n]
    lev.level = level = max(float(level), 0.0)
    peak = rays.peak(level)
    if peak is None:
        peak = np.abs(ctrl.torque(ctrl.q_star, np.zeros(n)))
    below = rays.Vd < level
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
