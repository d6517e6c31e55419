"""The conditions of an IDA-PBC design for underactuation degree one, checked once.

:func:`design` walks the conditions of :mod:`pidpbc_pin.ida.matching` in order and stops at
the first structural one that fails (the later ones are then undefined):

1. ``degree one``: s = 1 unactuated coordinate;
2. ``M on one coordinate``: dM/dq_k = 0 on the samples for every k but q_r;
3. ``potential on q_r``: :math:`\\partial V/\\partial q_1` depends on q_r alone (its
   gradient has no entry but the r-th), so that (PE) has the closed solution of
   :mod:`~pidpbc_pin.ida.matching`;
4. ``equilibrium``: :math:`\\partial V/\\partial q_1(q^\\star) = 0` (q* assignable);
5. ``ODE solvable``: :math:`w_r \\ne 0` over the interval of q_r (where it vanishes, the
   kinetic ODE and the characteristics are singular);
6. ``M_d > 0``: :math:`\\lambda_{min}(M_d(q_r)) > 0` on the grid of the interval;
7. ``V_d minimum``: :math:`V_p''(q_r^\\star) > 0`, the Hessian of V_d at q* positive definite,
   and :math:`V_p'(s)/(s - q_r^\\star) > 0` on the grid (V_d's minimum strict over the
   interval).

With ``domain=None`` the interval is the largest one about q_r* inside the robot's default
range of q_r (:meth:`Robot.default_domain <pidpbc_pin.Robot.default_domain>`) on which 5-7
hold, and the ODEs are solved again on it; with a given interval every condition is
checked on the whole of it and the report says where it first fails.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigurationError
from ..reports import AssumptionResult
from ..robot import Robot
from . import matching
from .matching import STRUCTURE_TOLERANCE, MatchingTable

__all__ = ["MARGIN", "Design", "check_inertia", "condition", "design", "square"]

#: Relative margin of ``M_d > 0`` (lambda_min(M_d(q_r)) / lambda_min(M_d*)) and of
#: ``V_d minimum`` (V_p'(s) / ((s - s*) V_p''(s*))): a grid point counts as valid when its
#: margin is at least this, which keeps M_d^-1 and the design away from their singular ends.
MARGIN = 1e-3

#: Order and meaning of the conditions.
DESCRIPTIONS = {
    "degree one": "underactuation degree one: s = 1 unactuated coordinate",
    "M on one coordinate": "M(q) depends on one coordinate q_r at most",
    "potential on q_r": "dV/dq_u depends on q_r alone",
    "equilibrium": "q* assignable: dV/dq_u(q*) = 0",
    "ODE solvable": "w_r = (M^-1 M_d e_1)_r keeps its sign over the interval of q_r",
    "M_d > 0": "M_d(q_r) positive definite over the interval of q_r",
    "V_d minimum": "V_d has a strict minimum at q* over the interval of q_r",
}


def condition(
    name: str,
    holds: object,
    residual: object,
    tolerance: object,
    worst_q: object,
    message: str,
    sense: str = "<=",
    structural: bool = False,
) -> AssumptionResult:
    """One checked condition (see :data:`DESCRIPTIONS`) as the report's row: ``holds`` iff
    ``residual <= tolerance`` (``sense "<="``) or ``>=``."""
    return AssumptionResult(
        name,
        DESCRIPTIONS[name],
        bool(holds),
        float(residual),  # type: ignore[arg-type]
        float(tolerance),  # type: ignore[arg-type]
        None if worst_q is None else np.array(worst_q, dtype=float),
        message,
        sense,
        structural,
    )


@dataclass
class Design:
    """What :func:`design` found: the conditions and, when they all hold, the pieces."""

    conditions: list[AssumptionResult] = field(default_factory=list)
    r: int = 0
    Md_star: np.ndarray | None = None
    P: np.ndarray | None = None
    K_v: np.ndarray | None = None
    table: MatchingTable | None = None
    interval: tuple[float, float] | None = None
    requested: tuple[float, float] | None = None
    range: tuple[float, float] = (0.0, 0.0)

    @property
    def holds(self) -> bool:
        return len(self.conditions) == len(DESCRIPTIONS) and all(c.holds for c in self.conditions)

    def first_failure(self) -> AssumptionResult | None:
        return next((c for c in self.conditions if not c.holds), None)


def _samples(robot: Robot, q_star: np.ndarray, samples: int, seed: int) -> np.ndarray:
    lo, hi = robot.default_domain()
    rng = np.random.default_rng(seed)
    Q = lo + (hi - lo) * rng.random((samples, robot.n))
    return np.vstack([q_star, Q])


def square(name: str, x: object, size: int, strict: bool) -> np.ndarray:
    """A scalar, (size,) diagonal or (size, size) symmetric (semi-)definite matrix."""
    try:
        A = np.array(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{name} must be a number or a matrix, got {x!r:.60}") from exc
    if A.ndim == 0:
        A = A * np.eye(size)
    elif A.shape == (size,):
        A = np.diag(A)
    if A.shape != (size, size) or not np.all(np.isfinite(A)):
        raise ConfigurationError(
            f"{name} must be a scalar, ({size},) or ({size}, {size}), finite; got shape {A.shape}"
        )
    if not np.allclose(A, A.T):
        raise ConfigurationError(f"{name} must be symmetric")
    lam = float(np.linalg.eigvalsh(A)[0]) if size else 1.0
    if lam <= 0 if strict else lam < 0:
        raise ConfigurationError(
            f"{name} must be positive {'definite' if strict else 'semi-definite'}; its smallest "
            f"eigenvalue is {lam:.3g}"
        )
    return A


def check_inertia(Md: object, n: int) -> np.ndarray:
    """``Md`` as a symmetric positive definite (n, n) float matrix, or ConfigurationError."""
    try:
        A = np.array(Md, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"inertia must be an (n, n) matrix, got {Md!r:.60}") from exc
    if A.shape != (n, n) or not np.all(np.isfinite(A)):
        raise ConfigurationError(f"inertia must be a finite ({n}, {n}) matrix, got shape {A.shape}")
    if not np.allclose(A, A.T, rtol=1e-12, atol=1e-14 * np.abs(A).max()):
        raise ConfigurationError("inertia (M_d at q*) must be symmetric")
    if np.linalg.eigvalsh(A)[0] <= 0:
        raise ConfigurationError(
            f"inertia (M_d at q*) must be positive definite; its smallest eigenvalue is "
            f"{np.linalg.eigvalsh(A)[0]:.3g}"
        )
    return A


def design(
    robot: Robot,
    q_star: np.ndarray,
    inertia: np.ndarray | None = None,
    domain: tuple[float, float] | None = None,
    samples: int = 64,
    seed: int = 0,
    potential_gain: np.ndarray | None = None,
    damping: np.ndarray | None = None,
) -> Design:
    """Check the conditions in order; solve the matching ODEs where they allow it."""
    d = Design()
    add = d.conditions.append
    n, s = robot.n, robot.s
    if s != 1:
        add(
            condition(
                "degree one",
                False,
                float(s),
                1.0,
                None,
                f"{s} unactuated coordinates ({', '.join(robot.coordinate_names[:s])}); the "
                "matching equations reduce to ODEs only for s = 1 (Acosta et al. 2005)",
                structural=True,
            )
        )
        return d
    add(
        condition(
            "degree one",
            True,
            1.0,
            1.0,
            None,
            f"structural: one unactuated coordinate ({robot.coordinate_names[0]})",
            structural=True,
        )
    )
    Q = _samples(robot, q_star, samples, seed)
    st = matching.structure(robot, Q)
    d.r = r = st.r
    names = robot.coordinate_names
    ok = len(st.depends) <= 1
    dep = ", ".join(names[k] for k in st.depends) or "none (M constant)"
    add(
        condition(
            "M on one coordinate",
            ok,
            st.inertia_residual,
            STRUCTURE_TOLERANCE,
            st.worst_inertia,
            f"M depends on {dep}"
            + ("" if ok else f": |dM/dq_k|/|M| up to {st.inertia_residual:.3g} off q_r"),
        )
    )
    if not ok:
        return d
    ok = st.potential_residual <= STRUCTURE_TOLERANCE
    add(
        condition(
            "potential on q_r",
            ok,
            st.potential_residual,
            STRUCTURE_TOLERANCE,
            st.worst_potential,
            f"q_r = {names[r]}; dV/dq_u depends on "
            + (", ".join(names[k] for k in st.potential) or "nothing")
            + (
                ""
                if ok
                else f": |d^2V/dq_u dq_k| / scale = {st.potential_residual:.3g} for k != r, "
                "outside the closed solution of the potential PDE used here"
            ),
        )
    )
    if not ok:
        return d
    g = robot.potential_gradient(q_star)
    gscale = max(float(np.abs(robot.potential_hessian(q_star)).max()), 1e-300)
    res = abs(float(g[0])) / gscale
    ok = res <= 1e-9
    add(
        condition(
            "equilibrium",
            ok,
            res,
            1e-9,
            q_star,
            f"dV/dq_u(q*) = {g[0]:.3g}" + ("" if ok else ": q* is not an equilibrium for any u"),
        )
    )
    if not ok:
        return d
    Md, d.P, d.K_v = matching.default_design(robot, q_star, r, inertia, potential_gain, damping)
    d.Md_star = Md
    lo_r, hi_r = robot.default_domain()
    wanted = (float(lo_r[r]), float(hi_r[r])) if domain is None else domain
    d.requested = domain
    d.range = (float(lo_r[r]), float(hi_r[r]))
    s0 = float(q_star[r])
    if not wanted[0] <= s0 <= wanted[1]:
        raise ConfigurationError(f"domain {wanted} must contain q_r* = {s0:.6g} ({names[r]})")
    w0 = np.linalg.solve(robot.mass_matrix(q_star), Md[:, 0])
    if abs(w0[r]) <= 1e-12 * np.abs(w0).max():
        add(
            condition(
                "ODE solvable",
                False,
                0.0,
                0.0,
                q_star,
                f"w_r = 0 at q*: M_d's first column is orthogonal to row {names[r]} of M^-1",
                sense=">=",
            )
        )
        return d
    table, reached = matching.solve(robot, q_star, r, Md, wanted)
    margins = _margins(table, Md, s0, n)
    target = wanted
    if domain is None:
        lo, hi = _valid(table.grid, margins, s0)
        if hi - lo > 1e-3 * (wanted[1] - wanted[0]):
            target = (lo, hi)
            if (lo, hi) != reached:
                table, reached = matching.solve(robot, q_star, r, Md, (lo, hi))
                margins = _margins(table, Md, s0, n)
    d.table, d.interval = table, reached
    _conditions(d, robot, q_star, target, reached, margins, table, Md)
    return d


def _margins(table: MatchingTable, Md: np.ndarray, s0: float, n: int) -> dict[str, np.ndarray]:
    """Per grid point: lambda_min(M_d) / lambda_min(M_d*) and V_p'(s) / ((s - s0) V_p''(s0))."""
    A = np.broadcast_to(Md, (len(table.grid), n, n)).copy()
    A[:, 0, 0] = table.values[:, 0]
    lam = np.linalg.eigvalsh(A)[:, 0] / np.linalg.eigvalsh(Md)[0]
    ds = table.grid - s0
    slope = table.slopes[:, n]
    with np.errstate(divide="ignore", invalid="ignore"):
        curv = np.where(np.abs(ds) > 1e-9 * max(1.0, abs(s0)), slope / ds, np.nan)
    k0 = int(np.nanargmin(np.where(np.isnan(curv), np.inf, np.abs(ds))))
    ref = abs(curv[k0]) if np.isfinite(curv[k0]) and curv[k0] != 0 else 1.0
    return {"M_d > 0": lam, "V_d minimum": curv / ref}


def _valid(grid: np.ndarray, margins: dict[str, np.ndarray], s0: float) -> tuple[float, float]:
    """The largest sub-interval about s0 of the grid where every margin is positive (NaN,
    at s0 itself, counts as positive), shrunk to 98 % of its reach from s0."""
    good = np.ones(len(grid), bool)
    for m in margins.values():
        good &= np.isnan(m) | (m >= MARGIN)
    k0 = int(np.argmin(np.abs(grid - s0)))
    i = k0
    while i > 0 and good[i - 1]:
        i -= 1
    j = k0
    while j < len(grid) - 1 and good[j + 1]:
        j += 1
    lo = grid[0] if i == 0 else s0 + 0.98 * (grid[i] - s0)
    hi = grid[-1] if j == len(grid) - 1 else s0 + 0.98 * (grid[j] - s0)
    return float(min(lo, s0)), float(max(hi, s0))


def _conditions(
    d: Design,
    robot: Robot,
    q_star: np.ndarray,
    wanted: tuple[float, float],
    reached: tuple[float, float],
    margins: dict[str, np.ndarray],
    table: MatchingTable,
    Md: np.ndarray,
) -> None:
    add = d.conditions.append
    r = d.r
    unit = "m" if robot.joint_kinds[r] == "prismatic" else "rad"
    name = robot.coordinate_names[r]

    def at(s: float) -> np.ndarray:
        q = q_star.copy()
        q[r] = s
        return q

    span = max(wanted[1] - wanted[0], 1e-300)
    short = max(reached[0] - wanted[0], wanted[1] - reached[1], 0.0) / span
    ok = short <= 1e-12
    where = reached[0] if reached[0] - wanted[0] >= wanted[1] - reached[1] else reached[1]
    add(
        condition(
            "ODE solvable",
            ok,
            short,
            1e-12,
            None if ok else at(where),
            f"solved on {name} in [{reached[0]:.4g}, {reached[1]:.4g}] {unit}"
            + (
                f" of the wanted [{wanted[0]:.4g}, {wanted[1]:.4g}]"
                if not ok
                else (
                    " (the domain asked for)"
                    if d.requested is not None
                    else f": the largest interval about q_r* in {name}'s range "
                    f"[{d.range[0]:.4g}, {d.range[1]:.4g}] {unit} where w_r keeps its sign and "
                    f"the margins of M_d > 0 and V_d minimum stay >= {MARGIN:g}"
                )
            ),
        )
    )
    for key in ("M_d > 0", "V_d minimum"):
        m = margins[key]
        finite = np.isfinite(m)
        k = int(np.argmin(np.where(finite, m, np.inf)))
        worst = float(m[k])
        ok = worst >= MARGIN
        msg = (
            f"lambda_min(M_d) / lambda_min(M_d*) >= {worst:.3g}, reached at {name} = "
            f"{table.grid[k]:.4g} {unit}"
            if key == "M_d > 0"
            else f"V_p'(s) / ((s - s*) V_p''(s*)) >= {worst:.3g} (at {name} = "
            f"{table.grid[k]:.4g} {unit})"
        )
        bad = np.flatnonzero(finite & (m < MARGIN))
        if len(bad):
            first = table.grid[bad[np.argmin(np.abs(table.grid[bad] - q_star[r]))]]
            msg += f"; below {MARGIN:g} from {name} = {first:.4g} {unit} on (nearest q_r*)"
        if key == "V_d minimum":
            hess = _vd_hessian_min(robot, q_star, r, Md)
            ok = ok and hess > 0
            msg += f"; smallest eigenvalue of the Hessian of V_d at q*: {hess:.3g}"
        add(condition(key, ok, worst, MARGIN, at(float(table.grid[k])), msg, sense=">="))


def _vd_hessian_min(robot: Robot, q_star: np.ndarray, r: int, Md: np.ndarray) -> float:
    """Smallest eigenvalue of V_p'' e_r e_r^T + J_z^T J_z at q* (P = I; the sign is P's
    for any P > 0), relative to V_p''."""
    w = np.linalg.solve(robot.mass_matrix(q_star), Md[:, 0])
    vpp = float(robot.potential_hessian(q_star)[0, r]) / w[r]
    others = [k for k in range(robot.n) if k != r]
    J = np.eye(robot.n)[others]
    J[:, r] -= w[others] / w[r]
    H = vpp * np.outer(np.eye(robot.n)[r], np.eye(robot.n)[r]) + abs(vpp) * J.T @ J
    return float(np.linalg.eigvalsh(H)[0]) / abs(vpp) if vpp != 0 else 0.0
