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
from itertools import islice
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from .. import _progress, law, validation
from .. import gains as gain_checks
from ..controller import PIDPBC, Gains
from ..errors import ConfigurationError
from ..ida import IDAPBC
from ..protocols import SeedLike
from ..reports import Result, domain_text, evidence, evidence_text
from ..robot import Robot
from ..simulation import Controller
from ._box import (
    SEGMENT_POINTS,
    Level,
    Rays,
    face_detail,
    face_samples,
    minimise,
    refine_face,
    unit_directions,
)
from ._types import Box, DomainLike, fields_of
from .region_ida import ida_region

__all__ = [
    "MD_TOLERANCE",
    "QuadraticLyapunov",
    "RegionEstimate",
    "TorqueLimitsLike",
    "region_of_attraction",
    "torque_limit",
]

#: ``torque_limits`` of the analysis functions: ``"urdf"`` (the URDF's ``<limit effort>``
#: where declared), ``None`` (no limit), a bound b > 0 (scalar or (m,), ``inf`` for none)
#: meaning :math:`|\tau_i| \le b_i` [N] or [N m].
TorqueLimitsLike = str | float | ArrayLike | None

#: Relative smallest eigenvalue of M_d under which M_d counts as not positive definite.
MD_TOLERANCE = 1e-9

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

    def lyapunov_rate(self, q: ArrayLike, v: ArrayLike) -> float:
        """dV/dt of the nonlinear closed loop at the state (q, v)."""


# ---------------------------------------------------------------------------- sample bank
class _Bank:
    """Gain-independent quantities of a robot at seeded configurations ``qs`` (N, n): M(q_u)
    and its blocks and, given q*, V_u(q_u) and V_N(q_u) (a quadrature each; A5 and A7 need M
    alone). From them K(q_u) of any gains (by the law, :func:`pidpbc_pin.law.gain_many`,
    eq. (15) [bark0]), M_d(q_u) (eq. (32) [mdph]) and V_d(q) (eq. (34) [vdph]) follow by a
    few vectorised products."""

    def __init__(self, robot: Robot, qs: np.ndarray, q_star: np.ndarray | None = None) -> None:
        s, m, n = robot.s, robot.m, robot.n
        self.qs, self.s, self.m = qs, s, m
        M = robot.mass_matrices(qs) if len(qs) else np.empty((0, n, n))
        self.mau, self.maa = M[:, s:, :s], M[:, s:, s:]
        self.X = np.linalg.solve(self.maa, self.mau)  # m_aa^-1 m_au, (N, m, s)
        self.W = np.swapaxes(self.mau, 1, 2) @ self.X  # m_au^T m_aa^-1 m_au, (N, s, s)
        self.mus = M[:, :s, :s] - self.W
        if q_star is not None:
            self.Vu = np.array([robot.unactuated_potential(q[:s]) if s else 0.0 for q in qs])
            VN = np.array([robot.coupling_potential(q[:s]) for q in qs]).reshape(len(qs), m)
            self.dqa = qs[:, s:] - q_star[s:]
            self.dVN = VN - robot.coupling_potential(q_star[:s])
        self.M = np.ascontiguousarray(M)
        self._order = np.arange(n)  # the law reads M in the paper's order (index i -> i)

    @functools.cached_property
    def Y(self) -> np.ndarray:
        """M^-1 G at every sample, (N, n, m), by the law (:func:`pidpbc_pin.law.evaluate_many`
        with the velocity, gravity and z1 zero)."""
        (N, n), m = self.qs.shape, self.m
        zero, zn = np.zeros((m, m)), np.zeros((N, n))
        P = law.pack(self.s, False, 1.0, 1.0, 0.0, 0.0, 0.0, zero, zero, zero, self._order)
        out = law.evaluate_outputs(N, n, m)
        law.load()
        law.evaluate_many(self.M, self.M[:1], zn, zn, zn, np.zeros((N, m)), P, False, out)
        return out[4]

    def gain(self, g: Gains, KD: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K(q_u), det K(q_u)) of eq. (15) [bark0] at every sample, (N, m, m) and (N,)
        (:func:`pidpbc_pin.law.gain_many`)."""
        N, m = len(self.qs), self.m
        zero = np.zeros((m, m))
        P = law.pack(self.s, False, g.ke, g.ka, g.ku, 0.0, 0.0, zero, zero, KD, self._order)
        K, det = np.empty((N, m, m)), np.empty(N)
        law.gain_many(np.ascontiguousarray(self.X), self.Y, P, K, det)
        return K, det

    def desired_inertia(self, g: Gains, KD: np.ndarray) -> np.ndarray:
        """M_d(q_u) of eq. (32) [mdph] at every sample, (N, n, n)."""
        ke, ka, ku = g.ke, g.ka, g.ku
        XT = self.X.swapaxes(1, 2)
        A = ke * ku * self.mus + ke * ka * self.W + (ka - ku) ** 2 * (XT @ KD @ self.X)
        B = ke * ka * self.mau + ka * (ka - ku) * (KD @ self.X)
        D = ke * ka * self.maa + ka**2 * KD
        return np.block([[A, B.swapaxes(1, 2)], [B, D]])

    def inertia_ratio(self, g: Gains, KD: np.ndarray) -> np.ndarray:
        """min eig(M_d) / max |eig(M_d)| of eq. (32) [mdph] at every sample, (N,)."""
        w = np.linalg.eigvalsh(self.desired_inertia(g, KD))
        return w[:, 0] / np.maximum(np.abs(w).max(axis=1), 1e-300)

    def integral(self, g: Gains) -> np.ndarray:
        """z_1 on its invariant (eq. (24) [z11]) at every sample, (N, m):
        k_a (q_a - q_a*) + (k_a - k_u)(V_N(q_u) - V_N(q_u*))."""
        return g.ka * self.dqa + (g.ka - g.ku) * self.dVN

    def potential(self, g: Gains, KI: np.ndarray) -> np.ndarray:
        """V_d(q) of eq. (34) [vdph] at every sample, (N,)."""
        w = self.integral(g)
        return g.ke * g.ku * self.Vu + 0.5 * np.einsum("ki,ij,kj->k", w, KI, w)


class _TorqueBank:
    """The torque of the exact-derivative law (eq. (14) [bark]) along velocity rays, for
    any gains, from gain-independent parts computed once.

    At each configuration q_k of a :class:`_Bank` and a direction w_k (N, n), on the ray
    :math:`\\dot q = \\alpha w_k` with the integrator on its invariant z_1(q) (eq. (24)
    [z11]), the torque is exactly quadratic in alpha:

    .. math::

        \\tau(\\alpha) = \\nabla_a V - K^{-1}\\big(K_I z_1 + K_D(k_a a_0 + (k_a - k_u) b_0)
        + \\alpha K_P (k_a w_a + (k_a - k_u) X w_u)
        + \\alpha^2 K_D (k_a a_2 + (k_a - k_u) b_2)\\big),

    since :math:`S = K_D(k_a a + (k_a - k_u) b)` (eq. (16) [bfS]) with
    :math:`a = \\ddot q_{0,a}`, :math:`b = X \\ddot q_{0,u} + \\dot X \\dot q_u`, both a
    constant plus a quadratic form in the velocity (:math:`C(q, \\dot q)\\dot q`,
    :math:`\\dot X \\dot q_u`). a and b are read off the law's own S
    (:func:`pidpbc_pin.law.evaluate_many` on the stack of samples) with (k_a, k_u, K_D) =
    (1, 1, I) and (0, -1, I), at v = 0 and v = w. Without cancellation the actuated gravity
    stays in :math:`\\ddot q_0` and :math:`K_I z_1^\\star = -k_e s_a`, s_a = grad V_a(q*).
    """

    def __init__(
        self, robot: Robot, bank: _Bank, ws: np.ndarray, cancel: bool, q_star: np.ndarray
    ) -> None:
        (N, n), s, m = bank.qs.shape, robot.s, robot.m
        self.bank, self.ws, self.cancel = bank, ws, cancel
        eye = np.eye(m)
        # the law's parameters at (k_a, k_u, K_D) = (1, 1, I) and (0, -1, I): S = a and b
        packs = [
            law.pack(s, cancel, 1.0, ka, ku, 0.0, 0.0, eye, eye, eye, robot.velocity_index)
            for ka, ku in ((1.0, 1.0), (0.0, -1.0))
        ]
        law.load()
        S = []
        for V in (np.zeros((N, n)), ws):
            terms = [
                [np.array(a) for a in robot.pinocchio_terms(q, v)]
                for q, v in zip(bank.qs, V, strict=True)
            ]
            MU, C, G, SPR = (np.array([t[i] for t in terms]) for i in range(4))
            for P in packs:
                out = law.evaluate_outputs(N, n, m)
                law.evaluate_many(MU, C, G, SPR, V, np.zeros((N, m)), P, True, out)
                S.append(out[8])
        self.a0, self.b0 = S[0], S[1]
        self.a2, self.b2 = S[2] - S[0], S[3] - S[1]
        self.gVa = np.array([robot.potential_gradient(q)[s:] for q in bank.qs])
        self.s_a = robot.potential_gradient(q_star)[s:]
        self.yw = np.einsum("kij,kj->ki", bank.X, ws[:, :s])  # X w_u, (N, m)
        self.wa = ws[:, s:]

    def coefficients(
        self, g: Gains, KP: np.ndarray, KI: np.ndarray, KD: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(c, beta, gamma), each (N, m): tau(alpha) = c + beta alpha + gamma alpha^2."""
        ka, kd = g.ka, g.ka - g.ku
        K, _ = self.bank.gain(g, KD)
        r0 = self.bank.integral(g) @ KI.T + (ka * self.a0 + kd * self.b0) @ KD.T
        if not self.cancel:
            r0 = r0 - g.ke * self.s_a
        r1 = (ka * self.wa + kd * self.yw) @ KP.T
        r2 = (ka * self.a2 + kd * self.b2) @ KD.T
        sol = np.linalg.solve(K, np.stack([r0, r1, r2], axis=2))  # (N, m, 3)
        c = -sol[:, :, 0] + (self.gVa if self.cancel else 0.0)
        return c, -sol[:, :, 1], -sol[:, :, 2]


def torque_limit(robot: Robot, torque_limits: object) -> np.ndarray | None:
    """The bound b (m,) [N] or [N m] of :math:`|\\tau_i| \\le b_i` from ``torque_limits``,
    or None when no coordinate is limited.

    ``"urdf"``: the URDF's ``<limit effort>`` of each actuated joint where it declares a
    finite one > 0 (``robot.effort_limits``), no limit elsewhere; ``None``: no limit; a
    number or (m,) numbers > 0 (``inf``: no limit on that coordinate).
    """
    if torque_limits is None:
        return None
    if isinstance(torque_limits, str) and torque_limits == "urdf":
        eff = np.asarray(robot.effort_limits, dtype=float)[robot.s :]
        lim = np.where(np.isfinite(eff) & (eff > 0), eff, np.inf)
    else:
        try:
            arr = np.asarray(torque_limits, dtype=float)
            lim = np.full(robot.m, arr) if arr.ndim == 0 else arr.copy()
        except (TypeError, ValueError, OverflowError):
            lim = np.zeros(0)  # refused below
        text = isinstance(torque_limits, (str, bool, np.bool_, bytes))
        if text or lim.shape != (robot.m,) or not np.all(lim > 0):  # NaN fails too
            raise ConfigurationError(
                f"torque_limits must be 'urdf', None or {robot.m} bound(s) > 0 [N] or [N m] (inf: "
                f"none), got {torque_limits!r:.60}"
            )
    if not np.any(np.isfinite(lim)):
        return None
    lim.setflags(write=False)
    return lim


# ---------------------------------------------------------------------------- result
def _vec(x: np.ndarray) -> str:
    return np.array2string(x, precision=4, separator=", ")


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
            Lyapunov derivative stops being negative), ``"torque"`` (a sampled state needs
            more than the torque limit), ``"equilibrium"`` (A7 fails at q*: empty region) or,
            for an IDA-PBC, ``"interval"`` (an end of the interval of q_r where its design
            holds).
        binding_q: the configuration (n,) where it binds (paper order).
        binding_state: the state (2 n,) where it binds (LQR), else ``None``.
        detail: the binding constraint in words, with numbers.
        samples: interior samples it rests on; boundary_samples: samples on the box's faces.
        seed: their seed; domain: the box (lower, upper).
        fraction: fraction of the interior samples, at rest, that lie in the region.
        extent: (lower, upper) per coordinate of those samples (``None`` if there are none).
        coordinate_names: the coordinate order.
        robot_name: the controller's robot.
        torque_limit: the bound b (m,) of :math:`|\\tau_i| \\le b_i` [N] or [N m] that the
            region honours (``inf``: none on that coordinate), or ``None``.
        peak_torque: max :math:`|\\tau_i|` (m,) over the region's states on the samples
            (configurations of the interior samples below the level, each with the
            velocities along one seeded direction up to the level; samples in other
            components of the sub-level set count too: an upper estimate) [N] or [N m];
            ``None`` when not computed (LQR).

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
    torque_limit: np.ndarray | None = None
    peak_torque: np.ndarray | None = None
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
        lo, hi = self.domain  # a NaN q is outside too
        if self.empty or not (np.all(np.isfinite(v)) and np.all((lo <= q) & (q <= hi))):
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
        tries = 200 * count + 2000
        draws = (self._draw(rng) for _ in range(tries))  # drawn until count are inside
        states = list(islice((x for x in draws if x is not None and self.contains(*x)), count))
        if len(states) == count:
            return np.array([q for q, _ in states]), np.array([v for _, v in states])
        raise ConfigurationError(
            f"could not draw {count} states in the region by rejection after {tries} tries "
            f"(it fills {self.fraction:.2%} of the domain); narrow the domain around q*"
        )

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
        lines.append(f"  bound by {self.binding} at q = {_vec(self.binding_q)}: {self.detail}")
        if self.peak_torque is not None:
            lim = "no torque limit"
            if self.torque_limit is not None:
                lim = f"limit |tau| <= {_vec(self.torque_limit)}"
            lines.append(f"  peak |tau| over the region {_vec(self.peak_torque)} [N]/[N m] ({lim})")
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
            **fields_of(self, "controller", "lyapunov", "level", "minimum", "empty", "binding"),
            **fields_of(self, "binding_q", "binding_state", "detail", "boundary_samples"),
            "fraction": self.fraction,
            "extent": None
            if self.extent is None
            else {"lower": self.extent[0], "upper": self.extent[1]},
            **fields_of(self, "torque_limit", "peak_torque"),
        }


# ---------------------------------------------------------------------------- PID-PBC
def _segment_potential(
    ctrl: PIDPBC, qs: np.ndarray, k: int = SEGMENT_POINTS
) -> tuple[np.ndarray, np.ndarray]:
    """The k - 1 interior points t = j/k of the segments from q* to each row of qs, (N, k - 1,
    n), and V_d there, (N, k - 1).

    V_N along a segment is integrated from q_u* (path independent under A6):
    :math:`V_N(p_u(t)) = V_N(q_u^\\star) + \\int_0^t m_{aa}^{-1} m_{au}(p_u(\\tau))
    (q_u - q_u^\\star)\\,d\\tau`, by 4-point Gauss-Legendre on each of the k pieces (4 (k - 1)
    mass matrices a segment, in one :class:`_Bank`, instead of a quadrature from 0 at every
    point).
    """
    robot, g = ctrl.robot, ctrl.gains
    (N, n), s, m = qs.shape, robot.s, robot.m
    q_star = np.asarray(ctrl.q_star, dtype=float)
    dq = qs - q_star  # (N, n)
    nodes, weights = np.polynomial.legendre.leggauss(4)
    a, b = np.arange(k - 1) / k, np.arange(1, k) / k  # the pieces, (k - 1,)
    t = a[:, None] + (b - a)[:, None] * (nodes + 1.0) / 2.0  # (k - 1, 4)
    nodes_q = q_star + t.reshape(1, -1, 1) * dq[:, None, :]  # (N, 4 (k - 1), n)
    X = _Bank(robot, nodes_q.reshape(-1, n)).X.reshape(N, k - 1, 4, m, s)
    f = np.einsum("cjpms,cs->cjpm", X, dq[:, :s])
    steps = np.einsum("cjpm,p->cjm", f, weights) * ((b - a) / 2.0)[None, :, None]
    dVN = np.cumsum(steps, axis=1)  # V_N - V_N(q_u*), (N, k - 1, m)
    points = q_star + b.reshape(1, -1, 1) * dq[:, None, :]  # (N, k - 1, n)
    Vu = np.array([robot.unactuated_potential(p[:s]) for p in points.reshape(-1, n)])
    w = g.ka * (points[:, :, s:] - q_star[s:]) + (g.ka - g.ku) * dVN
    Vd = g.ke * g.ku * Vu.reshape(N, k - 1) + 0.5 * np.einsum("cji,ik,cjk->cj", w, ctrl.KI, w)
    return points, Vd


class _PidpbcLevel(Level):
    """Evaluation of the PID-PBC conditions and H_d for one controller, for refinement,
    membership and drawing."""

    ctrl: PIDPBC

    def __init__(self, ctrl: PIDPBC, box: Box, det_margin: float) -> None:
        super().__init__(ctrl, box)
        self.det_star = ctrl.det_gain(ctrl.q_star)
        self.det_margin = det_margin

    def good(self, qs: np.ndarray) -> np.ndarray:
        """A5 (with the margin) and A7 at every row of qs (..., n), (...) bools."""
        ctrl = self.ctrl
        bank = _Bank(ctrl.robot, qs.reshape(-1, ctrl.robot.n))
        det_r = bank.gain(ctrl.gains, ctrl.KD)[1] / self.det_star
        md_r = bank.inertia_ratio(ctrl.gains, ctrl.KD)
        return ((det_r > self.det_margin) & (md_r > MD_TOLERANCE)).reshape(qs.shape[:-1])

    def members(self, qs: np.ndarray, vs: np.ndarray | None = None) -> np.ndarray:
        """(q, v) in the certified set at every row (v = 0 by default), (N,) bools: H_d <=
        level, and the segment q* -> q (at :data:`SEGMENT_POINTS` points) where V_d <=
        level and A5, A7 hold (see RegionEstimate.contains)."""
        vs = np.zeros_like(qs) if vs is None else vs  # (none at all: (0,) bools)
        points, Vd = _segment_potential(self.ctrl, qs)
        H = np.array([self.ctrl.lyapunov(q, v) for q, v in zip(qs, vs, strict=True)])
        own = self.good(qs) & (H <= self.level)
        return own & np.all((Vd <= self.level) & self.good(points), axis=1)

    def member(self, q: np.ndarray, v: np.ndarray) -> bool:
        return bool(self.members(q[None], v[None])[0])

    def segment_ok(self, q: np.ndarray) -> np.ndarray:
        points, Vd = _segment_potential(self.ctrl, q[None])
        return np.asarray((Vd[0] <= self.level) & self.good(points[0]))

    def cholesky(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(np.linalg.cholesky(self.ctrl.desired_inertia(q)))


def _refine_bad(lev: _PidpbcLevel, box: Box, q0: np.ndarray, which: str) -> np.ndarray:
    """Minimise V_d over the set where ``which`` (A5 or A7) fails, from a sample in it
    (SLSQP); returns q0 when the minimiser leaves the set (by more than 1e-9)."""
    ctrl = lev.ctrl

    def cons(q: np.ndarray) -> float:
        if which == "A5":
            return lev.det_margin - ctrl.det_gain(q) / lev.det_star
        w = np.linalg.eigvalsh(ctrl.desired_inertia(q))
        return MD_TOLERANCE - float(w[0] / max(abs(w).max(), 1e-300))

    x = minimise(ctrl.desired_potential, q0, "SLSQP", list(zip(*box, strict=True)), cons)
    q = q0 if x is None else np.clip(x, *box)
    # SLSQP ends on the constraint's boundary up to rounding (1e-14 here and there)
    return q if cons(q) >= -1e-9 else q0


def _pidpbc_region(
    ctrl: PIDPBC,
    box: Box,
    samples: int,
    seed: int,
    det_margin: float,
    refine: bool,
    limit: np.ndarray | None = None,
) -> RegionEstimate:
    """:func:`region_of_attraction` for a PID-PBC (see the module docstring)."""
    robot, g, KI, KD = ctrl.robot, ctrl.gains, ctrl.KI, ctrl.KD
    n, V = robot.n, ctrl.desired_potential
    rng = np.random.default_rng(seed)
    qs = rng.uniform(box[0], box[1], size=(samples, n))
    nb = max(4 * n, samples // 4)
    qb, faces = face_samples(rng, box[0], box[1], nb)
    lev = _PidpbcLevel(ctrl, box, det_margin)
    Vd_star = V(ctrl.q_star)
    bank, outer = _Bank(robot, qs, ctrl.q_star), _Bank(robot, qb, ctrl.q_star)
    det_r = bank.gain(g, KD)[1] / lev.det_star
    md_r = bank.inertia_ratio(g, KD)
    Vd = bank.potential(g, KI)
    level, binding, where, what = _pidpbc_bound(
        lev, refine, qs, Vd, det_r, md_r, qb, faces, outer.potential(g, KI)
    )
    good = (det_r > det_margin) & (md_r > MD_TOLERANCE)
    state: np.ndarray | None = None
    # the torque on one seeded velocity ray per interior sample (_TorqueBank)
    ws = unit_directions(np.random.default_rng([seed, 3]), samples, n)
    tb = _TorqueBank(robot, bank, ws, ctrl.cancel_potential, ctrl.q_star)
    c, beta, gamma = tb.coefficients(g, ctrl.KP, KI, KD)
    kinetic = 0.5 * np.einsum("ki,kij,kj->k", ws, bank.desired_inertia(g, KD), ws)
    rays = Rays(qs, ws, np.where(good & (kinetic > 0), Vd, np.inf), kinetic, c, beta, gamma)
    if limit is not None and binding != "equilibrium":
        hit = rays.binding(
            robot, limit, level, ctrl.lyapunov, ctrl.static_torque, box if refine else None
        )
        if hit is not None:
            level, state, what = hit
            binding, where = "torque", state[:n]
    lev.level = level = max(level, Vd_star)
    peak = rays.peak(level)  # the open set: its boundary may reach the limit
    if peak is None:
        peak = np.abs(ctrl.static_torque(ctrl.q_star, np.zeros(n)))
    good = good & (Vd <= level)
    inside = qs[good][lev.members(qs[good])] if level > Vd_star else qs[:0]
    extent = (np.min(inside, axis=0), np.max(inside, axis=0)) if len(inside) else None
    return RegionEstimate(
        controller=repr(ctrl),
        lyapunov="H_d (eq. (33) [tilhd])",
        level=float(level),
        minimum=float(Vd_star),
        binding=binding,
        binding_q=np.asarray(where, dtype=float),
        binding_state=state,
        detail=what,
        samples=samples,
        boundary_samples=nb,
        seed=seed,
        domain=box,
        fraction=len(inside) / samples,
        extent=extent,
        coordinate_names=robot.coordinate_names,
        robot_name=robot.name,
        torque_limit=None if limit is None else np.array(limit),
        peak_torque=np.asarray(peak, dtype=float),
        _member=lev.member,
        _draw=lev.draw,
    )


def _pidpbc_bound(
    lev: _PidpbcLevel,
    refine: bool,
    qs: np.ndarray,
    Vd: np.ndarray,
    det_r: np.ndarray,
    md_r: np.ndarray,
    qb: np.ndarray,
    faces: np.ndarray,
    Vb: np.ndarray,
) -> tuple[float, str, np.ndarray, str]:
    """The level that bounds a PID-PBC's region before torque limits, (V_d, binding, q,
    detail): the lowest of the interior sample where A5 or A7 fails (V_d ``Vd``, ratios
    ``det_r``, ``md_r`` at ``qs``) and the lowest boundary samples (``qb`` on ``faces``, V_d
    ``Vb``), each refined with ``refine``; V_d(q*) itself when A7 fails at q*."""
    ctrl, box, det_margin = lev.ctrl, lev.box, lev.det_margin
    V = ctrl.desired_potential
    candidates: list[tuple[float, str, np.ndarray, str]] = []
    for name, bad, what in (
        ("A5", det_r <= det_margin, f"det K(q_u)/det K(q_u*) falls to {det_margin:g}"),
        ("A7", md_r <= MD_TOLERANCE, "M_d(q_u) stops being positive definite"),
    ):
        if np.any(bad):
            k = int(np.flatnonzero(bad)[np.argmin(Vd[bad])])
            q = _refine_bad(lev, box, qs[k], name) if refine else qs[k]
            q = q if V(q) < Vd[k] else qs[k]
            candidates.append((V(q), name, q, what))
    for k in np.argsort(Vb)[: 2 if refine else 1]:
        q = refine_face(V, box, qb[k], int(faces[k])) if refine else qb[k]
        detail = face_detail(ctrl.robot.coordinate_names, q, int(faces[k]))
        candidates.append((V(q), "domain", q, detail))
    hessian_ratio = gain_checks.spectrum(gain_checks.vd_hessian_of(ctrl))[1]
    if not (lev.good(ctrl.q_star[None])[0] and hessian_ratio > gain_checks.HESSIAN_RTOL):
        return (
            V(ctrl.q_star),
            "equilibrium",
            ctrl.q_star.copy(),
            "A7 fails at q* itself (M_d(q*) or the Hessian of V_d at q* is not positive definite)",
        )
    return min(candidates, key=lambda c: c[0])


# ---------------------------------------------------------------------------- quadratic
def _ball(rng: np.random.Generator, count: int, dim: int) -> np.ndarray:
    """``count`` points uniform in the unit ball of R^dim."""
    return unit_directions(rng, count, dim) * rng.uniform(0.0, 1.0, (count, 1)) ** (1.0 / dim)


def _quadratic_region(
    ctrl: QuadraticLyapunov,
    box: Box,
    samples: int,
    seed: int,
    refine: bool,
    limit: np.ndarray | None = None,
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
    robot, n, (lo, hi) = ctrl.robot, ctrl.robot.n, box
    q_star, P = np.asarray(ctrl.q_star, dtype=float), np.asarray(ctrl.P, dtype=float)
    Pinv, L = np.linalg.inv(P), np.linalg.cholesky(P)
    # the largest ellipsoid in the box touches the face q_i = b of least (b - q_i*)^2 / Pinv_ii
    level, i, b = min(
        (float((b - q_star[i]) ** 2 / Pinv[i, i]), i, b) for i in range(n) for b in (lo[i], hi[i])
    )
    binding, where = "domain", Pinv[:, i] * (b - q_star[i]) / Pinv[i, i]  # argmin on the face
    detail = f"the ellipsoid touches the face {robot.coordinate_names[i]} = {b:.4g} of the domain"
    rng = np.random.default_rng(seed)

    def V(e: np.ndarray) -> float:
        return float(e @ P @ e)

    def rate(e: np.ndarray) -> float:
        return ctrl.lyapunov_rate(q_star + e[:n], e[n:])

    torque = getattr(ctrl, "torque", None)
    for _ in range(2):
        E = np.sqrt(level) * np.linalg.solve(L.T, _ball(rng, samples, 2 * n).T).T
        Vs = np.einsum("ki,ij,kj->k", E, P, E)
        if limit is not None and torque is not None:
            over = np.array([np.max(np.abs(torque(q_star + e[:n], e[n:])) / limit) for e in E])
            hit = (over > 1.0) & (Vs < level)
            if np.any(hit):
                k = int(np.flatnonzero(hit)[np.argmin(Vs[hit])])
                level, binding, where = float(Vs[k]), "torque", E[k]
                detail = f"|tau| reaches {over[k]:.3g} times its limit at this state"
        bad = (np.array([rate(e) for e in E]) >= 0.0) & (Vs > 0.0)
        if np.any(bad):
            e = E[np.flatnonzero(bad)[np.argmin(Vs[bad])]]
            if refine:  # the state of smallest V where dV/dt >= 0, from e (SLSQP)
                x = minimise(V, e, "SLSQP", constraint=rate)
                e = x if x is not None and rate(x) >= 0.0 and V(x) > 0.0 else e
            if V(e) < level:
                level, binding, where = V(e), "dV/dt", e
                detail = f"dV/dt = {rate(e):.3g} >= 0 of the nonlinear closed loop at this state"

    def draw(g: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | None:
        e = np.sqrt(level) * np.linalg.solve(L.T, _ball(g, 1, 2 * n)[0])
        return q_star + e[:n], e[n:]

    # the share of seeded configurations of the box, at rest, in the ellipsoid, and the
    # extent of its section at rest (half-width sqrt(c (P_qq^-1)_ii)), clipped to the box
    qs = np.random.default_rng([seed, 2]).uniform(lo, hi, size=(samples, n))
    frac = float(np.mean(np.einsum("ki,ij,kj->k", qs - q_star, P[:n, :n], qs - q_star) <= level))
    half = np.sqrt(level * np.diag(np.linalg.inv(P[:n, :n])))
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
        extent=(np.maximum(q_star - half, lo), np.minimum(q_star + half, hi)),
        coordinate_names=robot.coordinate_names,
        robot_name=robot.name,
        torque_limit=None if limit is None else np.array(limit),
        _member=lambda q, v: ctrl.lyapunov(q, v) <= level,
        _draw=draw,
    )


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
    torque_limits: TorqueLimitsLike = "urdf",
) -> RegionEstimate:
    """Certified region of attraction of a controller: the largest sub-level set of its
    Lyapunov function that lies in ``domain`` where the conditions behind it hold and, with
    torque limits, on whose sampled states the torque stays within them.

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
    * **IDA-PBC** (:class:`~pidpbc_pin.IDAPBC`): the sub-level set of its H_d inside the
      box with q_r cut to the design's interval (:mod:`pidpbc_pin.analysis.region_ida`).
    * **Torque limits** :math:`|\\tau_i| \\le b_i` (``torque_limits``): the level is further
      lowered to the smallest value of the Lyapunov function over sampled states whose
      torque exceeds the limit, so that on the samples the torque stays within it in the
      region. PID-PBC: at each interior sample q_k, along one seeded velocity direction
      w_k, the torque on :math:`\\dot q = \\alpha w_k` with the integrator on its invariant
      (eq. (24) [z11]) is exactly quadratic in alpha, so the first alpha where a
      component reaches its bound is solved in closed form and gives
      :math:`H_d = V_d(q_k) + \\tfrac12\\alpha^2 w_k^\\top M_d w_k`; the smallest such H_d
      (then SLSQP over (q, v) from it) caps the level. ``peak_torque`` is the largest
      :math:`|\\tau_i|` over those rays inside the final level. LQR: the sampled states of
      the ellipsoid where :math:`|\\tau_i| > b_i` cap the level the same way.

    Args:
        ctrl: the controller.
        domain: configuration box, as for :func:`~pidpbc_pin.check_assumptions` (``None``:
            the robot's default domain centred on q*, see
            :func:`~pidpbc_pin.validation.centred_domain`; a dict joint -> (lower, upper);
            or a pair of arrays). It must contain q*.
        samples: interior samples (seeded, uniform in the box); a quarter as many more are
            drawn on its faces.
        seed: seed of the samples: an int, a ``numpy.random.Generator`` (drawn from once)
            or a ``numpy.random.SeedSequence``; the result records the int used.
        progress: a tqdm bar on stderr counting the local minimisations that lower the
            level (the slow steps).
        det_margin: floor of det K(q_u)/det K(q_u*) (PID-PBC only), in (0, 1).
        refine: lower the binding samples' level by local minimisation (recommended).
        torque_limits: ``"urdf"`` (default: the URDF's ``<limit effort>`` of the actuated
            joints where declared, none elsewhere), ``None`` (ignore limits), or bounds
            b > 0, a number or (m,) [N] or [N m] (``inf``: none on that coordinate).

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
    det_margin = validation.tolerance(det_margin, "det_margin", DET_MARGIN)
    if not isinstance(ctrl, (IDAPBC, PIDPBC, QuadraticLyapunov)):
        raise ConfigurationError(
            f"region_of_attraction needs a pidpbc_pin controller with a Lyapunov function, a "
            f"PIDPBC or LQR (H_d, x^T P x) or an IDAPBC (its H_d), got {type(ctrl).__name__}"
        )
    if isinstance(ctrl, PIDPBC) and ctrl.derivative != "exact":
        raise ConfigurationError(
            "region_of_attraction needs the exact derivative (derivative='exact'): with "
            "the filtered derivative of eq. (17) [appdif] the filter state z2 enters the "
            "loop and H_d is no longer its Lyapunov function"
        )
    robot, q_star = ctrl.robot, np.asarray(ctrl.q_star, dtype=float)
    box = validation.domain(robot, domain, centre=q_star)
    validation.require_inside(robot, q_star, box, "the equilibrium q*")
    limit = torque_limit(robot, torque_limits)
    if isinstance(ctrl, IDAPBC):  # its H_d: pidpbc_pin.analysis.region_ida
        return RegionEstimate(**ida_region(ctrl, box, samples, seed, bool(refine), limit))
    if isinstance(ctrl, PIDPBC):
        return _pidpbc_region(ctrl, box, samples, seed, det_margin, bool(refine), limit)
    return _quadratic_region(ctrl, box, samples, seed, bool(refine), limit)
