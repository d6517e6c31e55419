"""The matching equations of IDA-PBC for underactuation degree one, solved along q_r.

Setting (Acosta, Ortega, Astolfi, Mahindrakar, IEEE TAC 50(12), 2005, "Acosta 2005" below):
a mechanical system with n coordinates, ``s = 1`` of them unactuated, in the paper's order
q = (q_u, q_a) (q_u = q_1), so that the input matrix is :math:`G = [0;\\ I_m]` and its
annihilator :math:`G^\\perp = e_1^\\top`; its inertia matrix depends on one coordinate
:math:`q_r` (actuated or not) at most, :math:`M = M(q_r)`. In momenta
:math:`p = M(q)\\dot q`, :math:`H = \\tfrac12 p^\\top M^{-1} p + V(q)`.

**The target** (the port-Hamiltonian closed loop of Ortega, Spong, Gomez-Estern,
Blankenstein, IEEE TAC 47(8), 2002, "Ortega 2002" below, taken up by Acosta 2005):

.. math::

    \\begin{bmatrix}\\dot q \\\\ \\dot p\\end{bmatrix} =
    \\begin{bmatrix} 0 & M^{-1} M_d \\\\ -M_d M^{-1} & J_2 - G K_v G^\\top \\end{bmatrix}
    \\begin{bmatrix}\\nabla_q H_d \\\\ \\nabla_p H_d\\end{bmatrix},\\qquad
    H_d = \\tfrac12 p^\\top M_d^{-1}(q) p + V_d(q),

which the law of :mod:`pidpbc_pin.ida.controller` gives iff the **matching equations**
(the kinetic- and potential-energy PDEs of both papers) hold:

.. math::

    \\text{(KE)}\\quad G^\\perp\\big\\{\\nabla_q(p^\\top M^{-1}p) - M_d M^{-1}
        \\nabla_q(p^\\top M_d^{-1} p) + 2 J_2 M_d^{-1} p\\big\\} = 0, \\qquad
    \\text{(PE)}\\quad G^\\perp\\big\\{\\nabla V - M_d M^{-1}\\nabla V_d\\big\\} = 0.

**Kinetic energy: a PDE becomes one ODE.** Write :math:`\\tilde p = M_d^{-1} p`,
:math:`\\delta = 1` if :math:`r = 1` (q_r is the unactuated coordinate) else 0, a prime
for :math:`d/dq_r`, and

.. math::

    w(q_r) = M^{-1} M_d\\, e_1 \\in \\mathbb R^n,\\qquad
    \\gamma_i = e_1^\\top M_d M^{-1} e_i = w_i

(M, M_d symmetric). With M and M_d functions of q_r alone, only the r-th entry of each
gradient in (KE) is non-zero: :math:`e_1^\\top\\nabla_q(p^\\top M^{-1}p) = \\delta\\,
\\tilde p^\\top M_d (M^{-1})' M_d \\tilde p` and :math:`e_1^\\top M_d M^{-1}\\nabla_q(p^\\top
M_d^{-1} p) = -w_r\\, \\tilde p^\\top M_d' \\tilde p`. Take, in the spirit of Acosta
2005's parametrisation of J_2,
:math:`J_2` with only its first row and column non-zero, :math:`(J_2)_{1k} = \\tilde p^\\top
\\alpha_k = -(J_2)_{k1}` (k = 2..n), and let A be the n x n matrix of columns
:math:`(0, \\alpha_2, \\ldots, \\alpha_n)`; then :math:`2 e_1^\\top J_2\\tilde p =
\\tilde p^\\top (A + A^\\top)\\tilde p` and (KE) reads, for every :math:`\\tilde p`,

.. math::

    S + A + A^\\top = 0,\\qquad
    S(q_r) = \\delta\\, M_d (M^{-1})' M_d + w_r M_d'
           = -\\delta\\, (M^{-1}M_d)^\\top M' (M^{-1}M_d) + w_r M_d'.

Every entry of :math:`A + A^\\top` is free but the (1,1) one, which is 0 (the first column
of A is 0). So (KE) is **one ODE** (for this J_2 and M_d' = m_d11' e_1 e_1^T, see below),

.. math::

    w_r(q_r)\\, m_{d,11}'(q_r) = \\delta\\; w^\\top M'(q_r)\\, w, \\tag{ODE-KE}

and the rest of S fixes A: :math:`A_{1k} = -S_{1k}`, :math:`A_{ik} = -S_{ik}/2`
(i, k >= 2). The other entries of M_d are free functions of q_r; this module keeps them
constant (those of the design matrix :math:`M_d^\\star = M_d(q_r^\\star)`), so
:math:`M_d' = m_{d,11}'\\, e_1 e_1^\\top` and only :math:`m_{d,11}` is integrated. (ODE-KE)
needs :math:`w_r \\ne 0` (**solvability**): where it vanishes the ODE is singular, and so is
the potential equation below.

**Potential energy: characteristics.** (PE) is the linear first-order PDE
:math:`w(q_r)^\\top\\nabla V_d = \\partial V/\\partial q_1`. When
:math:`\\partial V/\\partial q_1` depends on q_r alone (gravity on a pendulum, an incline's
slope on a cart), its general solution, by the method of characteristics as in Acosta 2005, is

.. math::

    V_d(q) = V_p(q_r) + \\Phi(z(q)),\\qquad
    V_p(q_r) = \\int_{q_r^\\star}^{q_r}\\frac{\\partial_1 V(s)}{w_r(s)}\\,ds,\\qquad
    z_i = q_i - q_i^\\star - \\Gamma_i(q_r),\\quad
    \\Gamma_i(q_r) = \\int_{q_r^\\star}^{q_r}\\frac{w_i(s)}{w_r(s)}\\,ds\\quad (i \\ne r),

z the n - 1 characteristic coordinates (:math:`w^\\top\\nabla z_i = 0`) and Φ free. This
module takes :math:`\\Phi(z) = \\tfrac12 z^\\top P z`, P > 0. Then :math:`\\nabla V_d =
V_p' e_r + J_z^\\top P z` with :math:`J_z = \\partial z/\\partial q`, and (PE) holds exactly:
:math:`w^\\top\\nabla V_d = w_r V_p' = \\partial_1 V`. **Strict minimum at q***: q* must
be an equilibrium (:math:`\\partial_1 V(q^\\star) = 0`, so :math:`V_p'(q_r^\\star) = 0`); the
Hessian :math:`V_p''(q_r^\\star)e_r e_r^\\top + J_z^\\top P J_z` is positive definite iff
:math:`V_p''(q_r^\\star) = \\partial_r\\partial_1 V(q^\\star)/w_r(q_r^\\star) > 0` (on the
null direction w / w_r of J_z it is :math:`V_p''`); and the minimum is strict over an
interval of q_r iff :math:`V_p'(s)(s - q_r^\\star) > 0` there (V_p increasing away from
q_r*).

**Numerics.** :func:`solve` integrates the state :math:`y = (m_{d,11}, \\Gamma_{i \\ne r},
V_p)` in q_r from q_r* to each end of the interval (``scipy.integrate.solve_ivp``, DOP853,
rtol 1e-11, stopped where :math:`w_r` vanishes), samples it on a uniform grid and
interpolates it by cubic Hermite polynomials with the exact slopes of the right-hand side
(:class:`MatchingTable`). M(q_r) is Pinocchio's ``crba`` and dM/dq_r its analytical
derivative (:meth:`Robot.mass_matrix_derivatives <pidpbc_pin.Robot.mass_matrix_derivatives>`,
from ``pin.computeRNEADerivatives``), at q* with q_r moved.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._lazy import LazyModule
from ..errors import IdaPbcError
from ..robot import Robot

#: scipy.integrate, imported by the first solve (``pp.IDAPBC`` does not pay for it on access)
integrate = LazyModule("scipy.integrate")

__all__ = [
    "MatchingTable",
    "Structure",
    "default_design",
    "default_inertia",
    "linear_closed_loop",
    "ode_rhs",
    "solve",
]

#: Relative size below which an entry of dM/dq_k or of the Hessian of V counts as zero.
STRUCTURE_TOLERANCE = 1e-9
#: Grid points of the tabulated solution (uniform in q_r).
GRID_POINTS = 2001


@dataclass(frozen=True)
class Structure:
    """Which coordinate the matching ODEs run along.

    Attributes:
        r: index of q_r in the paper's order (0 is the unactuated q_1).
        depends: indices k with dM/dq_k not zero on the samples (at most one in the setting).
        potential: indices k with d^2 V / dq_1 dq_k not zero on the samples.
        inertia_residual: max over samples and over k != r of the Frobenius norm of dM/dq_k
            over that of M.
        potential_residual: max over samples and over k != r of abs(d^2V/dq_1 dq_k) over the
            largest entry of grad V and of its Hessian (0 when V has neither).
        worst_inertia, worst_potential: the samples where those are largest (or None).
    """

    r: int
    depends: tuple[int, ...]
    potential: tuple[int, ...]
    inertia_residual: float
    potential_residual: float
    worst_inertia: np.ndarray | None
    worst_potential: np.ndarray | None


def structure(robot: Robot, Q: np.ndarray) -> Structure:
    """Find q_r from the samples Q (N, n): the coordinate M depends on, or, for a constant M
    (the inertia-wheel pendulum), the one :math:`\\partial V / \\partial q_1` depends on (the
    first coordinate where neither depends on any)."""
    n = robot.n
    dm = np.zeros((len(Q), n))
    dv = np.zeros((len(Q), n))
    for j, q in enumerate(Q):
        M = robot.mass_matrix(q)
        D = robot.mass_matrix_derivatives(q)
        dm[j] = np.linalg.norm(D, axis=(0, 1)) / np.linalg.norm(M)
        H = robot.potential_hessian(q)
        scale = max(float(np.abs(H).max()), float(np.abs(robot.potential_gradient(q)).max()))
        dv[j] = np.abs(H[0]) / scale if scale > 0 else 0.0
    dm_max, dv_max = dm.max(axis=0), dv.max(axis=0)
    depends = tuple(int(k) for k in np.flatnonzero(dm_max > STRUCTURE_TOLERANCE))
    potential = tuple(int(k) for k in np.flatnonzero(dv_max > STRUCTURE_TOLERANCE))
    if depends:
        r = depends[int(np.argmax(dm_max[list(depends)]))]
    elif potential:
        r = potential[int(np.argmax(dv_max[list(potential)]))]
    else:
        r = 0
    others = [k for k in range(n) if k != r]
    res_m = float(dm[:, others].max()) if others else 0.0
    res_v = float(dv[:, others].max()) if others else 0.0
    wm = Q[int(np.argmax(dm[:, others].max(axis=1)))] if others else None
    wv = Q[int(np.argmax(dv[:, others].max(axis=1)))] if others else None
    return Structure(r, depends, potential, res_m, res_v, wm, wv)


def default_inertia(
    robot: Robot, q_star: np.ndarray, r: int, kappa: float = 1.0, beta: float = 2.0
) -> np.ndarray:
    """A design :math:`M_d^\\star = M_d(q_r^\\star)` (n, n) [kg], [kg m] or [kg m^2].

    Chosen so that :math:`V_p''(q_r^\\star) = |\\partial_r\\partial_1 V(q^\\star)|` (V_d has
    a minimum at q* whether the open loop has one or not): its first column is
    :math:`c = M(q^\\star) w^\\star` with :math:`w^\\star = \\sigma e_r + t e_a`, σ the sign of
    :math:`\\partial_r \\partial_1 V(q^\\star)`, a the actuated coordinate with the largest
    coupling :math:`|m_{1a}|` (a = 1 when r is actuated) and t such that
    :math:`c_1 = \\kappa\\, m_{11}(q^\\star)`; the lower block is
    :math:`M_{aa}(q^\\star) + \\beta\\, c_{2:} c_{2:}^\\top / c_1` (β > 1), whose Schur complement
    :math:`M_{aa} + (\\beta - 1) c_{2:} c_{2:}^\\top / c_1` is positive definite, so
    :math:`M_d^\\star > 0`.

    Raises:
        IdaPbcError: no inertial coupling of q_1 with any actuated coordinate at q*
            (:math:`m_{1a} = 0`), or a potential without curvature there.
    """
    M = robot.mass_matrix(q_star)
    H = robot.potential_hessian(q_star)
    h = float(H[0, r])
    scale = max(float(np.abs(H).max()), 1e-300)
    if abs(h) <= STRUCTURE_TOLERANCE * scale:
        raise IdaPbcError(
            "V_d minimum",
            f"d^2 V / dq_1 dq_r = {h:.3g} at q*: the potential gives no curvature along the "
            "characteristic direction, so no V_d of this family has a strict minimum at q*",
        )
    sigma = 1.0 if h > 0 else -1.0
    n = robot.n
    w = np.zeros(n)
    w[r] = sigma
    if r == 0:
        a = 1 + int(np.argmax(np.abs(M[0, 1:])))
        if abs(M[0, a]) <= STRUCTURE_TOLERANCE * M[0, 0]:
            raise IdaPbcError(
                "inertial coupling",
                "m_1a = 0 for every actuated coordinate at q*: the actuators do not move "
                "q_1 through the inertia, and the default M_d does not exist; pass inertia=",
            )
        w[a] = (kappa - sigma) * M[0, 0] / M[0, a]
    else:
        w[0] = (kappa * M[0, 0] - sigma * M[0, r]) / M[0, 0]
    c = M @ w
    Md = np.empty((n, n))
    Md[:, 0] = c
    Md[0, :] = c
    Md[1:, 1:] = M[1:, 1:] + beta * np.outer(c[1:], c[1:]) / c[0]
    return Md


def linear_closed_loop(
    M: np.ndarray,
    Md: np.ndarray,
    r: int,
    curvature: float,
    P: np.ndarray,
    Kv: np.ndarray,
) -> np.ndarray:
    """The closed loop linearised at (q*, 0) in x = (q - q*, qdot), (2n, 2n), in closed form.

    At p = 0 the terms quadratic in p (J_2 p~, grad of p^T M^-1 p) drop out of the target,
    which linearises to :math:`\\delta\\dot q = \\dot q`,
    :math:`\\ddot q = -M^{-1}M_d M^{-1} K_d\\, \\delta q - M^{-1} G K_v G^\\top M_d^{-1} M \\dot q`,
    :math:`K_d = \\nabla^2 V_d(q^\\star) = V_p'' e_r e_r^\\top + J_z^\\top P J_z`
    (``curvature`` = V_p''(q_r*), M and M_d at q*).
    """
    n = len(M)
    m = len(Kv)
    w = np.linalg.solve(M, Md[:, 0])
    others = [k for k in range(n) if k != r]
    J = np.eye(n)[others]
    J[:, r] -= w[others] / w[r]
    Kd = J.T @ P @ J
    Kd[r, r] += curvature
    G = np.vstack([np.zeros((n - m, m)), np.eye(m)])
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -np.linalg.solve(M, Md @ np.linalg.solve(M, Kd))
    A[n:, n:] = -np.linalg.solve(M, G @ Kv @ G.T @ np.linalg.solve(Md, M))
    return A


#: The grids of the default design (:func:`default_design`): the first-column scale κ of
#: :func:`default_inertia` and the damping K_v relative to λ_max(M_d*) (|V_p''| / m_11)^(1/2).
KAPPAS = np.logspace(-2.0, 0.0, 9)
DAMPINGS = np.logspace(-3.0, 3.0, 25)
#: The grid of P relative to |V_p''(q_r*)| (the curvature of V_d along z against that along q_r).
POTENTIAL_GAINS = np.logspace(-2.0, 0.0, 5)
#: The default design's decay target, relative to the open loop's rate sqrt(abs(V_p'') / m_11):
#: among the designs reaching it, the one with the smallest linear feedback gain (its
#: Frobenius norm).
DECAY_TARGET = 0.5


def default_design(
    robot: Robot,
    q_star: np.ndarray,
    r: int,
    inertia: np.ndarray | None,
    potential_gain: np.ndarray | None,
    damping: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M_d*, P, K_v): the given ones, and a grid point for each one left ``None``.

    The grid is :data:`KAPPAS` x :data:`POTENTIAL_GAINS` x :data:`DAMPINGS` (P relative to
    :math:`|V_p''(q_r^\\star)| I`). Chosen: the design whose :func:`linear_closed_loop` decays
    fastest (largest -max Re of its eigenvalues) up to :data:`DECAY_TARGET` times the open
    loop's rate :math:`(|\\partial_r\\partial_1 V| / m_{11})^{1/2}`; among those reaching it,
    the one with the smallest linear feedback gain (Frobenius norm of du/dx at q*, mixed
    units: a tie-break, not an optimum). Deterministic: no random draw."""
    M = robot.mass_matrix(q_star)
    h = float(robot.potential_hessian(q_star)[0, r])
    n, m = robot.n, robot.m
    rate0 = np.sqrt(abs(h) / M[0, 0])
    cands = (
        [inertia]
        if inertia is not None
        else [default_inertia(robot, q_star, r, float(k)) for k in KAPPAS]
    )
    HV = robot.potential_hessian(q_star)
    G = np.vstack([np.zeros((n - m, m)), np.eye(m)])
    target = DECAY_TARGET * rate0
    best: tuple[float, float, np.ndarray, np.ndarray, np.ndarray] | None = None
    for Md in cands:
        w = np.linalg.solve(M, Md[:, 0])
        vpp = h / w[r]
        Ps = (
            [f * abs(vpp) * np.eye(n - 1) for f in POTENTIAL_GAINS]
            if potential_gain is None
            else [potential_gain]
        )
        scale = float(np.linalg.eigvalsh(Md)[-1]) * rate0
        kvs = [damping] if damping is not None else [f * scale * np.eye(m) for f in DAMPINGS]
        for P, Kv in ((P, Kv) for P in Ps for Kv in kvs):
            A = linear_closed_loop(M, Md, r, vpp, P, Kv)
            rate = min(-float(np.linalg.eigvals(A).real.max()), target)
            # the linear feedback u - u* = K (x - x*): G K = M (A_cl - A_open) on the qdd rows
            GK = M @ A[n:] - np.hstack([-HV, np.zeros((n, n))])
            gain = float(np.linalg.norm(G.T @ GK))
            if (
                best is None
                or rate > best[0] * (1 + 1e-9)
                or (rate >= best[0] * (1 - 1e-9) and gain < best[1])
            ):
                best = (rate, gain, Md, P, Kv)
    assert best is not None
    return best[2], best[3], best[4]


def ode_rhs(
    robot: Robot, q_star: np.ndarray, r: int, Md_star: np.ndarray, s: float, md11: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """(w, dy/dq_r, dV/dq_1) at q_r = s for :math:`m_{d,11}` = md11: w = M^-1 M_d e_1 and the
    slopes of y = (m_d11, Gamma_{i != r}, V_p) of the module docstring (ODE-KE), (PE)."""
    q = q_star.copy()
    q[r] = s
    M = robot.mass_matrix(q)
    c = Md_star[:, 0].copy()
    c[0] = md11
    w = np.linalg.solve(M, c)
    dy = np.empty(robot.n + 1)
    if r == 0:
        Mp = robot.mass_matrix_derivatives(q)[:, :, 0]
        dy[0] = float(w @ Mp @ w) / w[0]
    else:
        dy[0] = 0.0
    others = [k for k in range(robot.n) if k != r]
    dy[1 : robot.n] = w[others] / w[r]
    dV1 = float(robot.potential_gradient(q)[0])
    dy[robot.n] = dV1 / w[r]
    return w, dy, dV1


@dataclass(frozen=True)
class MatchingTable:
    """The solution y(q_r) = (m_d11, Gamma_{i != r}, V_p) on a uniform grid, with its slopes.

    Evaluated by cubic Hermite interpolation (:meth:`__call__`); only on
    ``[lower, upper]`` (the interval the ODEs were solved on).

    Attributes:
        grid: (N,) q_r values [rad] or [m]; values, slopes: (N, n + 1).
        lower, upper: the interval [rad] or [m].
    """

    grid: np.ndarray
    values: np.ndarray
    slopes: np.ndarray

    @property
    def lower(self) -> float:
        return float(self.grid[0])

    @property
    def upper(self) -> float:
        return float(self.grid[-1])

    def __call__(self, s: float) -> np.ndarray:
        """y(s), (n + 1,), by the cubic Hermite polynomial of the grid cell holding s.

        Raises:
            IdaPbcError: s outside [lower, upper].
        """
        g = self.grid
        if not g[0] <= s <= g[-1]:
            raise IdaPbcError(
                "domain",
                f"q_r = {s:.6g} is outside the interval [{g[0]:.6g}, {g[-1]:.6g}] on which the "
                "matching ODEs were solved (IDAPBC(domain=...) sets it; pp.check_idapbc "
                "says how far they can go)",
            )
        i = min(int((s - g[0]) * self._inv_h), len(g) - 2)
        t = (s - g[i]) * self._inv_h
        c = self._coefficients[i]
        return c[0] + t * (c[1] + t * (c[2] + t * c[3]))

    @property
    def _inv_h(self) -> float:
        return (len(self.grid) - 1) / (self.grid[-1] - self.grid[0])

    @property
    def _coefficients(self) -> np.ndarray:
        """Per cell, the Hermite cubic in t = (s - s_i)/h: (N - 1, 4, n + 1), cached."""
        c = self.__dict__.get("_c")
        if c is None:
            h = 1.0 / self._inv_h
            Y0, Y1 = self.values[:-1], self.values[1:]
            D0, D1 = h * self.slopes[:-1], h * self.slopes[1:]
            c = np.stack([Y0, D0, 3 * (Y1 - Y0) - 2 * D0 - D1, 2 * (Y0 - Y1) + D0 + D1], axis=1)
            object.__setattr__(self, "_c", c)
        return c


def solve(
    robot: Robot,
    q_star: np.ndarray,
    r: int,
    Md_star: np.ndarray,
    interval: tuple[float, float],
    points: int = GRID_POINTS,
) -> tuple[MatchingTable, tuple[float, float]]:
    """Integrate (ODE-KE) and the quadratures of (PE) over ``interval`` (containing q_r*).

    Returns the table on the part of ``interval`` reached and that part (lower, upper): the
    integration in each direction stops where :math:`w_r` vanishes (the ODE is singular
    there; the table then ends 98 % of the way from q_r* to that point).
    """
    s0 = float(q_star[r])
    n = robot.n
    y0 = np.zeros(n + 1)
    y0[0] = Md_star[0, 0]

    def rhs(s: float, y: np.ndarray) -> np.ndarray:
        return ode_rhs(robot, q_star, r, Md_star, s, float(y[0]))[1]

    def w_r(s: float, y: np.ndarray) -> float:
        return float(ode_rhs(robot, q_star, r, Md_star, s, float(y[0]))[0][r])

    w_r.terminal = True  # type: ignore[attr-defined]
    ends: list[float] = []
    sols: list[Any] = []  # scipy OdeResult, or None where the interval ends at q_r*
    for end in (interval[0], interval[1]):
        if end == s0:
            ends.append(s0)
            sols.append(None)
            continue
        sol = integrate.solve_ivp(
            rhs,
            (s0, end),
            y0,
            method="DOP853",
            rtol=1e-11,
            atol=1e-12 * max(1.0, abs(y0[0])),
            dense_output=True,
            events=w_r,
        )
        reached = float(sol.t[-1])
        if sol.status == 1:  # stopped at w_r = 0: keep clear of the singular point
            reached = s0 + 0.98 * (reached - s0)
        ends.append(reached)
        sols.append(sol)
    lo, hi = ends
    grid = np.linspace(lo, hi, points)
    values = np.empty((points, n + 1))
    for k, s in enumerate(grid):
        sol = sols[0] if s < s0 else sols[1]
        values[k] = y0 if sol is None or s == s0 else sol.sol(s)
    slopes = np.array([rhs(float(s), y) for s, y in zip(grid, values, strict=True)])
    for arr in (grid, values, slopes):
        arr.setflags(write=False)
    return MatchingTable(grid, values, slopes), (lo, hi)
