"""Gain synthesis for the PID-PBC of Romero, Donaire, Ortega (2018).

:func:`tune_gains` searches the signs and magnitudes of (k_e, k_a, k_u) and K_P, K_I, K_D so
that A5 (det K(q_u) != 0, eq. (15) [bark0]), A7 (M_d(q_u) > 0, eq. (32) [mdph], and V_d with an
isolated
minimum at q*, eq. (34) [vdph]) and, where it can hold together with A7, the sign condition of
Lemma 1 (eq. (18) [sigcon]) hold on seeded samples of a domain, and maximises the decay rate of the
closed loop linearised at q* (or the certified region of attraction). Without a domain it
first finds one: the largest box around q* on which such gains exist (:class:`DomainSearch`
says where each side stops and why); with torque limits (the URDF's efforts by default) the
certified region and, when they bind, the search honour them.

**Two symmetries fix two gains.** The law :math:`k_e u = -(K_P y_d + K_I z_1 + K_D \\dot y_d)`
with :math:`y_d = k_a y_a + k_u y_u` is unchanged when (k_e, K_P, K_I, K_D) are multiplied by
c > 0, when (k_a, k_u) are multiplied by c > 0 and (K_P, K_I, K_D) divided by c, and when
(k_e, k_a, k_u) all change sign (y_d and z_1 change sign with them); H_d = U is only scaled,
so its sub-level sets do not change either. The tuner therefore fixes k_e = 1 and |k_a| = 1
and searches sign(k_a), sign(k_u) and the log-magnitudes of k_u, K_P, K_I, K_D (scalars, or
diagonals with ``diagonal=True``). The paper's Sec. 6.2 gains (5, 50, -500, 1, 2, 0.1) are,
in this form, (1, 1, -10, 10, 20, 1).

**Which signs.** On the null space of :math:`J = [(k_a-k_u) m_{aa}^{-1}m_{au}(q_u^\\star),\\
k_a I]` the Hessian of V_d at q* is :math:`k_e k_u \\nabla^2 V_u(q_u^\\star)`, so A7 needs
:math:`k_e k_u \\nabla^2 V_u(q_u^\\star) > 0`: k_e k_u > 0 at a minimum of V_u (a hanging
load), k_e k_u < 0 at a maximum (an upright pendulum, where Lemma 1's sign condition then
cannot hold: remark R2 of the paper), and no gains at all at a saddle or where V_u is flat.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from .. import _progress, validation
from .. import gains as gain_checks
from .._lazy import LazyModule
from ..assumptions import AssumptionReport, check_assumptions, energy_scale
from ..controller import PIDPBC, GainReport, Gains
from ..errors import ConfigurationError, GainError, PidPbcError
from ..protocols import SeedLike
from ..reports import Result, domain_text, evidence
from ..robot import Robot, require_robot
from ..simulation import Controller, Solver, simulate
from ._box import face_samples, first_crossing, unit_directions
from ._types import DomainLike, fields_of
from .region import (
    DET_MARGIN,
    RegionEstimate,
    TorqueLimitsLike,
    _Bank,
    _TorqueBank,
    region_of_attraction,
    torque_limit,
)
from .tune_ida import IdaTuningResult, tune_idapbc

#: A gain as :class:`~pidpbc_pin.Gains` holds it: a number or an (m, m) matrix.
GainValue = float | np.ndarray
#: The gains' names, in the order of :class:`~pidpbc_pin.Gains`.
_GAIN_NAMES = ("ke", "ka", "ku", "KP", "KI", "KD")

#: scipy.optimize, loaded with the first search
_optimize = LazyModule("scipy.optimize")

__all__ = ["DomainSearch", "DomainSide", "NominalRun", "TuningResult", "nominal_run", "tune_gains"]

#: Floor of min eig(M_d)/max eig(M_d) on the samples that the tuner asks for (A7).
TUNE_MD_FLOOR = 1e-6
#: Floor of min eig/max eig of the Hessian of V_d at q* that the tuner asks for (A7).
TUNE_HESSIAN_FLOOR = 1e-6
#: Bounds of the log10-magnitudes searched: |k_u|, K_P, K_I, K_D (k_e = |k_a| = 1).
LOG_BOUNDS = {"ku": (-2.0, 3.0), "KP": (-2.0, 3.0), "KI": (-2.0, 3.0), "KD": (-4.0, 2.0)}

#: Default fraction of the way from q* to the certified region's boundary at which
#: :func:`nominal_run` starts.
NOMINAL_STEP = 0.5

_OBJECTIVES = ("decay", "region")
_MIX_TERMS = ("decay", "region", "torque")
#: Objective evaluations of the second stage of a mixed objective (one nominal run each).
MIX_EVALUATIONS = 40
#: The methods of :func:`tune_gains`.
METHODS = ("pidpbc", "idapbc")


def _vec(x: ArrayLike | None, precision: int = 4) -> str:
    return "-" if x is None else np.array2string(np.asarray(x), precision=precision, separator=", ")


# ---------------------------------------------------------------------------- nominal run
@dataclass(frozen=True, repr=False)
class NominalRun(Result):
    """Peak torque of a nominal closed-loop run (see :func:`nominal_run`).

    Attributes:
        q0: initial configuration (from rest) [rad], [m].
        t_final: duration [s].
        status: the simulation's status (``"success"`` when it ran to the end).
        peak_torque: max |tau_i| over the run per actuated coordinate (m,) [N], [N m].
        final_error: max |q(t_final) - q*| [rad]/[m].
        robot_name, coordinate_names: the robot and its coordinate order.
    """

    q0: np.ndarray
    t_final: float
    status: str
    peak_torque: np.ndarray
    final_error: float

    robot_name: str = ""
    coordinate_names: tuple[str, ...] = ()

    def _title(self) -> str:
        return f"Nominal run of {self.robot_name!r}"

    def _lines(self) -> list[str]:
        return [
            f"  from rest at q0 = {_vec(self.q0)} for {self.t_final:g} s: {self.status}",
            f"  peak |tau| = {_vec(self.peak_torque)}",
            f"  final error max |q - q*| = {self.final_error:.3g} [rad]/[m]",
        ]

    def _repr_items(self) -> list[str]:
        return [
            repr(self.robot_name),
            f"status={self.status!r}",
            f"peak_torque={_vec(self.peak_torque)}",
            f"final_error={self.final_error:.3g}",
        ]

    def _content(self) -> dict[str, object]:
        return fields_of(self, "q0", "t_final", "status", "peak_torque", "final_error")


def nominal_run(
    ctrl: Controller,
    q0: ArrayLike | None = None,
    t_final: float = 10.0,
    domain: DomainLike = None,
    step: float = NOMINAL_STEP,
    *,
    region: RegionEstimate | None = None,
) -> NominalRun:
    """Peak |tau| of a nominal run of a controller: from rest at ``q0``, ``t_final`` seconds.

    The default run starts inside the certified region, near q*: along the direction
    :math:`d` from q* to the upper corner of the region's extent at rest
    (``region.extent``; the domain's half-widths when the region has no extent), at
    ``step`` (default half) of the way from q* to where that ray leaves the region
    (:meth:`RegionEstimate.contains`, bisection): a step from rest such as a first test on
    a bench would make, from a state the certificate covers, so that its peak torque is
    a meaningful figure (never a tenth of a long rail away). ``region``: the certified
    region to use (default: :func:`region_of_attraction` of ``ctrl`` on ``domain`` with
    512 samples). The run is ``pp.simulate`` with tight tolerances.
    """
    robot = getattr(ctrl, "robot", None)
    if not isinstance(robot, Robot) or not hasattr(ctrl, "q_star"):
        raise ConfigurationError(
            f"nominal_run needs a controller with .robot and .q_star (PIDPBC, LQR...), got "
            f"{type(ctrl).__name__} {ctrl!r:.40}"
        )
    step = validation.number("step", step, low=0.0, high=1.0, open_low=True)
    t_final = validation.positive("t_final", t_final, unit="[s]")
    if region is not None and not isinstance(region, RegionEstimate):
        raise ConfigurationError(
            "region must be a RegionEstimate (pp.region_of_attraction) or None, got "
            f"{type(region).__name__} {region!r:.40}"
        )
    q_star = np.asarray(ctrl.q_star, dtype=float)
    lo, hi = validation.domain(robot, domain, centre=q_star)
    if q0 is None:
        if region is None:
            region = region_of_attraction(ctrl, (lo, hi), samples=512)
        q0 = _nominal_start(region, q_star, step)
    q0 = robot.check_vector(q0, "q0")
    traj = simulate(ctrl, q0, t_final=t_final, solver=Solver(n_out=401, rtol=1e-8, atol=1e-10))
    peak = np.abs(traj.tau).max(axis=0) if len(traj) else np.full(robot.m, np.nan)
    err = float(np.abs(traj.q[-1] - ctrl.q_star).max()) if len(traj) else float("nan")
    return NominalRun(
        q0.copy(), float(t_final), traj.status, peak, err, robot.name, robot.coordinate_names
    )


def _nominal_start(region: RegionEstimate, q_star: np.ndarray, step: float) -> np.ndarray:
    """q* + step t_b d: d from q* to the upper corner of the region's extent at rest (the
    domain's half-widths without one), t_b where the ray leaves the region (bisection on
    ``region.contains`` at rest, 30 steps); q* itself for an empty region."""
    lo, hi = region.domain
    if region.empty:
        return q_star.copy()
    d = (region.extent[1] - q_star) if region.extent is not None else (hi - lo) / 2.0
    if not np.any(np.abs(d) > 0):
        d = (hi - lo) / 2.0
    t_in = 1.0
    if not region.contains(q_star + d):
        t_in = _bisect(lambda t: region.contains(q_star + t * d), 0.0, 1.0, 30)[0]
    return np.clip(q_star + step * t_in * d, lo, hi)


# ---------------------------------------------------------------------------- result
@dataclass(frozen=True, repr=False)
class TuningResult(Result):
    """Result of :func:`tune_gains`.

    Attributes:
        gains: the tuned :class:`~pidpbc_pin.Gains` (k_e = 1, |k_a| = 1, see the module
            docstring), rounded to 4 (else 6) significant digits when the rounded gains still pass.
        controller: the :class:`~pidpbc_pin.PIDPBC` with them.
        decay_rate: :math:`-\\max \\mathrm{Re}\\,\\lambda` over ``controller.poles()`` [1/s].
        poles: those poles.
        report: :meth:`PIDPBC.check_gains` on the tuning domain and samples (a
            :class:`~pidpbc_pin.GainReport`).
        region: the certified region of attraction (:func:`region_of_attraction`).
        nominal: the peak torque of the nominal run (:func:`nominal_run`).
        objective: what was maximised; value: its value.
        domain, samples, seed: of the gain conditions.
        sign_pattern: signs of (k_e, k_a, k_u).
        lemma1: whether Lemma 1's sign condition holds; notes: why not, and other remarks.
        evaluations: objective evaluations; wall_time: tuning time [s].
        domain_search: how the domain was found when none was given (a
            :class:`DomainSearch`: the box and, per side, why it stops), else ``None``.
        torque_limit: the bound (m,) of |tau_i| honoured [N]/[N m] (``inf``: none on that
            coordinate), or ``None``.
        peak_torque: max |tau_i| (m,) over the certified region's sampled states
            (``region.peak_torque``) [N]/[N m].

    Summaries, ``to_dict`` and ``to_json`` come from :class:`~pidpbc_pin.reports.Result`.
    """

    _css = "pidpbc-tuning"

    gains: Gains
    controller: PIDPBC
    decay_rate: float
    poles: np.ndarray
    report: GainReport
    region: RegionEstimate
    nominal: NominalRun
    objective: str
    value: float
    domain: tuple[np.ndarray, np.ndarray]
    samples: int
    seed: int
    sign_pattern: str
    lemma1: bool
    notes: tuple[str, ...]
    evaluations: int
    wall_time: float
    domain_search: DomainSearch | None = None
    torque_limit: np.ndarray | None = None
    peak_torque: np.ndarray | None = None

    def gains_text(self) -> str:
        """The gains in the ``--gains`` syntax of ``pidpbc simulate`` (scalar gains)."""
        return gains_text(self.gains)

    @property
    def robot_name(self) -> str:
        """The robot's name."""
        return str(self.controller.robot.name)

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        """The coordinate order q = (q_u, q_a)."""
        return tuple(self.controller.robot.coordinate_names)

    # -------------------------------------------------------------- Result hooks
    def _title(self) -> str:
        return f"Tuned PID-PBC gains for {self.robot_name!r} at q* = {_vec(self.controller.q_star)}"

    def _lines(self) -> list[str]:
        limit = f" within the limit {_vec(self.torque_limit)}"
        lines = [
            f"  gains        {_gains_repr(self.gains)}",
            f"  signs        (ke, ka, ku) = {self.sign_pattern}; Lemma 1 sign condition: "
            f"{'yes' if self.lemma1 else 'no'}",
            f"  decay rate   {self.decay_rate:.4g} 1/s (-max Re of the closed-loop poles)",
            f"  A5, A7       {'hold' if self.report.lyapunov_stable else 'FAIL'} on "
            f"{self.samples} samples (seed {self.seed}) of "
            f"{domain_text(self.coordinate_names, self.domain)}",
            f"  region       level {self.region.level:.4g} of H_d, bound by "
            f"{self.region.binding}; {self.region.fraction:.1%} of the domain's samples at rest",
            f"  torque       peak |tau| over the region {_vec(self.peak_torque)}"
            f"{' (no limit)' if self.torque_limit is None else limit}",
            f"  nominal run  from rest at q0 = {_vec(self.nominal.q0, 3)}: "
            f"{self.nominal.status}, peak |tau| = {_vec(self.nominal.peak_torque)}",
            f"  search       objective {self.objective!r} = {self.value:.4g}; "
            f"{self.evaluations} evaluations in {self.wall_time:.2f} s",
        ]
        if self.domain_search is not None:
            lines[4:4] = [
                "  domain       found by the search (none given): "
                + domain_text(self.coordinate_names, self.domain)
            ] + [
                f"               {d.coordinate} {d.side} {d.bound:.4g} stops at {d.reason}: "
                f"{d.detail}"
                for d in self.domain_search.sides
            ]
        return lines + [f"  note         {x}" for x in self.notes]

    @property
    def domain_reason(self) -> str:
        """Why the domain stops where it does (per side), or that it was given."""
        return "given by the caller" if self.domain_search is None else self.domain_search.reason()

    def _repr_items(self) -> list[str]:
        return [repr(self.robot_name), _gains_repr(self.gains), f"decay_rate={self.decay_rate:.4g}"]

    def _content(self) -> dict[str, object]:
        return {
            **evidence(self.samples, self.seed, self.domain),
            "q_star": self.controller.q_star,
            "gains": fields_of(self.gains, *_GAIN_NAMES),
            "decay_rate": self.decay_rate,
            "poles": {"real": self.poles.real, "imag": self.poles.imag},
            **fields_of(self, "objective", "value", "sign_pattern", "lemma1", "notes"),
            "gain_report": self.report,
            "region": self.region,
            "nominal_run": self.nominal,
            **fields_of(self, "evaluations", "wall_time", "domain_search", "domain_reason"),
            **fields_of(self, "torque_limit", "peak_torque"),
        }


def _gains_repr(g: Gains) -> str:
    def fmt(x: ArrayLike) -> str:
        a = np.asarray(x, dtype=float)
        if a.ndim == 0:
            return f"{float(a):.4g}"
        if np.allclose(a, np.diag(np.diag(a))):
            return "diag(" + ", ".join(f"{v:.4g}" for v in np.diag(a)) + ")"
        return np.array2string(a, precision=4)

    return ", ".join(f"{k}={fmt(getattr(g, k))}" for k in _GAIN_NAMES)


def gains_text(gains: Gains) -> str:
    """``ke=..,ka=..,ku=..,KP=..,KI=..,KD=..``, the ``--gains`` syntax of ``pidpbc
    simulate``, with every digit kept (the line reproduces the gains exactly).

    Raises:
        ConfigurationError: a matrix gain (the CLI syntax takes scalars only).
    """
    parts = []
    for name in _GAIN_NAMES:
        a = np.asarray(getattr(gains, name), dtype=float)
        if a.ndim and not np.array_equal(a, a[0, 0] * np.eye(len(a))):
            raise ConfigurationError(
                f"gain {name} is a matrix; the --gains syntax takes scalars only"
            )
        parts.append(f"{name}={float(a.flat[0])!r}")
    return ",".join(parts)


# ---------------------------------------------------------------------------- the search
#: Objective value of an infeasible candidate (plus its violation): above any feasible one.
_INFEASIBLE = 1e6


@dataclass(frozen=True)
class _Problem:
    """Everything the objective needs, fixed before the search, on the box ``bank_box``;
    the samples are drawn on first use. ``probe``: a feasibility probe of the domain search
    (A5 and A7 only: the bank without potentials; the domain search gives it the budget
    :data:`PROBE_MAXITER`, :data:`PROBE_POPSIZE`)."""

    robot: Robot
    q_star: np.ndarray
    cancel: bool
    report: AssumptionReport
    bank_box: tuple[np.ndarray, np.ndarray]  # the domain of the samples
    samples: int
    seed: int
    det_margin: float
    diagonal: bool
    objective: str
    limit: np.ndarray | None  # torque bound (m,) or None
    patterns: list[tuple[float, float]]  # the sign patterns (k_a, sign k_u) searched
    maxiter: int  # differential evolution's budget
    popsize: int
    probe: bool = False

    @functools.cached_property
    def bounds(self) -> list[tuple[float, float]]:
        """Of the log10-magnitudes searched: |k_u|, then K_P, K_I, K_D (scalars or diagonals)."""
        k = self.robot.m if self.diagonal else 1
        return [LOG_BOUNDS["ku"]] + [LOG_BOUNDS[g] for g in ("KP", "KI", "KD") for _ in range(k)]

    def controller(self, g: Gains) -> PIDPBC:
        """The PID-PBC with gains g at q* (the class check already done)."""
        return PIDPBC(self.robot, g, self.q_star, self.cancel, _report=self.report)

    @functools.cached_property
    def bank(self) -> _Bank:
        """The samples of the gain conditions: those of PIDPBC.check_gains(samples, box, seed)."""
        lo, hi = self.bank_box
        qs = np.random.default_rng(self.seed).uniform(lo, hi, size=(self.samples, self.robot.n))
        return _Bank(self.robot, qs, None if self.probe else self.q_star)

    @functools.cached_property
    def boundary(self) -> _Bank:
        """Samples of the domain's faces."""
        nb = max(4 * self.robot.n, self.samples // 4)
        qb, _ = face_samples(np.random.default_rng([self.seed, 1]), *self.bank_box, nb)
        return _Bank(self.robot, qb, self.q_star)

    @functools.cached_property
    def star(self) -> _Bank:
        """q* alone."""
        return _Bank(self.robot, self.q_star[None, :], self.q_star)

    @functools.cached_property
    def Hu_star(self) -> np.ndarray:
        """Hessian of V_u at q_u*, (s, s)."""
        return self.robot.potential_hessian(self.q_star)[: self.robot.s, : self.robot.s]

    @functools.cached_property
    def torque(self) -> _TorqueBank | None:
        """Torque along a seeded velocity ray at each of the bank's samples (with a limit)."""
        if self.limit is None:
            return None
        ws = unit_directions(np.random.default_rng([self.seed, 3]), self.samples, self.robot.n)
        return _TorqueBank(self.robot, self.bank, ws, self.cancel, self.q_star)


def _unpack(x: np.ndarray, ka: float, sku: float, diagonal: bool) -> Gains:
    """Gains (k_e = 1, k_a = +-1) from the log10-magnitudes x = (|k_u|, K_P, K_I, K_D)."""
    KP, KI, KD = (np.diag(10.0**v) if diagonal else float(10.0 ** v[0]) for v in np.split(x[1:], 3))
    return Gains(ke=1.0, ka=ka, ku=float(sku * 10.0 ** x[0]), KP=KP, KI=KI, KD=KD)


#: The tuner's constraints: name -> (margin, worst sample); each margin must be >= 0.
_Margins = dict[str, tuple[float, np.ndarray]]


def _margins(p: _Problem, g: Gains) -> _Margins:
    """The tuner's constraints for gains g as (margin, worst sample): each margin must be
    >= 0. A5: min det K(q_u)/det K(q_u*) - det_margin; A7: min eig(M_d)/max eig(M_d) -
    TUNE_MD_FLOOR on the samples, and the same for the Hessian of V_d at q*."""
    m = p.robot.m
    _, KI, KD = g.matrices(m)
    d_star = float(p.star.gain(g, KD)[1][0])
    ratio = gain_checks.spectrum(gain_checks.vd_hessian(g, KI, p.star.X[0], p.Hu_star))[1]
    out: _Margins = {"hessian": (ratio - TUNE_HESSIAN_FLOOR, p.q_star)}
    if not abs(d_star) > 1e-9 * abs(g.ke) ** m:
        out["A5"] = (-1.0, p.q_star)
        return out
    dets = p.bank.gain(g, KD)[1] / d_star
    md = p.bank.inertia_ratio(g, KD)
    i, j = int(np.argmin(dets)), int(np.argmin(md))
    out["A5"] = (float(dets[i] - p.det_margin), p.bank.qs[i])
    out["A7"] = (float(md[j] - TUNE_MD_FLOOR), p.bank.qs[j])
    return out


def _violation(margins: _Margins) -> float:
    return float(sum(max(0.0, -v) for v, _ in margins.values()))


def decay_rate(ctrl: PIDPBC) -> tuple[float, np.ndarray]:
    """(-max Re lambda, poles) of the PID-PBC linearised at (q*, 0, z1*): ``ctrl.poles()``."""
    poles = np.asarray(ctrl.poles())
    return float(-poles.real.max()), poles


def _region_fraction(p: _Problem, g: Gains) -> float:
    """Fraction of the samples at rest below the smallest V_d on the domain's boundary (the
    region's level once A5 and A7 hold on the samples; connectivity is not checked here)."""
    _, KI, _ = g.matrices(p.robot.m)
    return float(np.mean(p.bank.potential(g, KI) < p.boundary.potential(g, KI).min()))


def _limited_region(p: _Problem, g: Gains) -> tuple[float, float]:
    """(fraction, kept) of the region under the torque limit, on the bank's samples.

    The level is the smallest V_d on the boundary samples, capped by the smallest H_d at
    which the torque along a sample's velocity ray reaches the limit (exact on the ray,
    :class:`~pidpbc_pin.analysis.region._TorqueBank`); fraction: the samples at rest below
    it; kept: :math:`(c_\\tau - V_d^\\star)/(c_0 - V_d^\\star)`, the share of the level
    height above V_d(q*) that the limit leaves (1: the limit does not bind)."""
    assert p.torque is not None and p.limit is not None
    KP, KI, KD = g.matrices(p.robot.m)
    Vd = p.bank.potential(g, KI)
    c0 = float(p.boundary.potential(g, KI).min())
    c, beta, gamma = p.torque.coefficients(g, KP, KI, KD)
    ws = p.torque.ws
    kin = 0.5 * np.einsum("ki,kij,kj->k", ws, p.bank.desired_inertia(g, KD), ws)
    alpha = first_crossing(c, beta, gamma, p.limit)
    H = np.where(np.isfinite(alpha) & (kin > 0), Vd + kin * alpha**2, np.inf)
    ct = min(c0, float(H.min()))
    Vd_star = g.ke * g.ku * p.star.Vu[0]
    kept = (ct - Vd_star) / (c0 - Vd_star) if c0 > Vd_star else 0.0
    return float(np.mean(Vd < ct)), float(min(max(kept, 0.0), 1.0))


class _Objective:
    """The function the optimiser minimises: -objective for feasible candidates, a value
    above :data:`_INFEASIBLE` growing with the violation of the constraints for the rest.

    ``mode``: ``"objective"`` (the problem's objective), ``"limited"`` (the decay rate times
    the torque-limited region's share, :func:`_limited_region`) or ``"feasibility"`` (a
    domain probe: the first feasible candidate is kept in ``found`` and scores below every
    other, and the optimiser is stopped at the end of that generation)."""

    def __init__(self, p: _Problem, ka: float, sku: float, mode: str = "objective") -> None:
        self.p, self.ka, self.sku, self.mode = p, ka, sku, mode
        self.found: np.ndarray | None = None
        self.evaluations = 0
        self.least: tuple[float, Gains, _Margins] | None = None  # least-violating
        self._cache: dict[bytes, float] = {}

    def stop(self, intermediate_result: object) -> None:
        """Differential evolution's callback (scipy's form): stops it, by StopIteration, once
        a feasible candidate was found."""
        if self.found is not None:
            raise StopIteration

    def gains(self, x: np.ndarray) -> Gains:
        return _unpack(np.asarray(x, dtype=float), self.ka, self.sku, self.p.diagonal)

    def __call__(self, x: np.ndarray) -> float:
        x = np.asarray(x, dtype=float)
        key = x.tobytes()
        if key not in self._cache:
            self.evaluations += 1
            _progress.advance()
            self._cache[key] = self._evaluate(x)
        return self._cache[key]

    def _evaluate(self, x: np.ndarray) -> float:
        p = self.p
        try:
            g = self.gains(x)
        except GainError:
            return 10.0 * _INFEASIBLE
        marg = _margins(p, g)
        viol = _violation(marg)
        if viol > 0.0:
            if self.least is None or viol < self.least[0]:
                self.least = (viol, g, marg)
            return _INFEASIBLE + viol
        if self.mode == "feasibility":
            self.found = x.copy() if self.found is None else self.found
            return -1.0
        try:
            ctrl = p.controller(g)
            rate, _ = decay_rate(ctrl)
        except (PidPbcError, np.linalg.LinAlgError):
            return 2.0 * _INFEASIBLE
        if self.mode == "limited":
            fraction, kept = _limited_region(p, g)
            return -(rate * (fraction + kept / p.samples))
        if p.objective == "region":
            fraction = _limited_region(p, g)[0] if p.torque is not None else _region_fraction(p, g)
            return -(fraction + 1e-3 * rate / (1.0 + abs(rate)))
        return -rate


def _evolve(obj: _Objective, x0: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Seeded differential evolution (Latin hypercube start, no polish) on the
    log-magnitudes, with the problem's budget; ``x0``, when given, replaces the first member
    of the initial population. A feasibility probe runs to the end of its budget (no
    convergence test) unless a feasible candidate stops it (:meth:`_Objective.stop`)."""
    p = obj.p
    res = _optimize.differential_evolution(
        obj,
        p.bounds,
        seed=p.seed,
        maxiter=p.maxiter,
        popsize=p.popsize,
        tol=0.0 if p.probe else 1e-8,
        polish=False,
        init="latinhypercube",
        updating="immediate",
        x0=x0,
        callback=obj.stop if p.probe else None,
    )
    return np.asarray(res.x), float(res.fun)


def _polish(
    p: _Problem, f: Callable[[np.ndarray], float], x: np.ndarray, fx: float, fev: int, fatol: float
) -> tuple[np.ndarray, float]:
    """Nelder-Mead from x (where f is fx) within the bounds of p, at most ``fev``
    evaluations: the better of x and where it ends."""
    options = {"maxfev": fev, "xatol": 1e-4, "fatol": fatol}
    res = _optimize.minimize(f, x, method="Nelder-Mead", bounds=p.bounds, options=options)
    return (np.asarray(res.x), float(res.fun)) if float(res.fun) < fx else (x, fx)


def _search(obj: _Objective, x0: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """:func:`_evolve` with the problem's budget, then Nelder-Mead from its best."""
    x, f = _evolve(obj, x0)
    return _polish(obj.p, obj, x, f, 30 * len(x), 1e-7) if f < _INFEASIBLE else (x, f)


def _best(
    p: _Problem, mode: str, start: tuple[tuple[float, float], np.ndarray] | None
) -> tuple[tuple[float, _Objective, np.ndarray], list[_Objective]]:
    """The best feasible (value, objective, x) of a :func:`_search` per sign pattern, and
    the objectives; ``start``: (pattern, x0) to start from. GainError when none is
    feasible (:func:`_infeasible`)."""
    best: tuple[float, _Objective, np.ndarray] | None = None
    objs = [_Objective(p, *pattern, mode) for pattern in p.patterns]
    for pattern, obj in zip(p.patterns, objs, strict=True):
        x, f = _search(obj, start[1] if start is not None and start[0] == pattern else None)
        if f < _INFEASIBLE and (best is None or f < best[0]):
            best = (f, obj, x)
    if best is None:
        raise _infeasible(objs)
    return best, objs


# ---------------------------------------------------------------------------- structure
def _sign_of_keku(robot: Robot, q_star: np.ndarray) -> float:
    """sign(k_e k_u) that A7 asks for, from the Hessian of V_u at q_u* (module docstring).

    Raises:
        GainError: V_u flat along a direction at q_u*, or a saddle: no gains satisfy A7.
    """
    s = robot.s
    Hu = robot.potential_hessian(q_star)[:s, :s]
    lam, vec = np.linalg.eigh(0.5 * (Hu + Hu.T))
    scale = max(float(np.abs(lam).max()), energy_scale(robot), 1e-300)
    names = robot.coordinate_names[:s]  # the eigenvectors in words:
    dirs = [", ".join(f"{c}: {v:+.3g}" for c, v in zip(names, col, strict=True)) for col in vec.T]
    flat = np.abs(lam) <= 1e-8 * scale
    if np.any(flat):
        k = int(np.flatnonzero(flat)[0])
        raise GainError(
            f"A7 cannot hold at q* for any gains: V_u is flat at q_u* along the direction "
            f"({dirs[k]}) (eigenvalue {lam[k]:.3g} of its Hessian), so along the null space "
            "of J = [(ka - ku) m_aa^-1 m_au, ka I] the Hessian of V_d at q*, ke ku "
            "Hess V_u(q_u*), is singular whatever the gains: V_d has no strict minimum there "
            "(add a spring on that joint, or pick another q*)"
        )
    if lam[0] < 0 < lam[-1]:
        raise GainError(
            "A7 cannot hold at q* for any gains: V_u has a saddle at q_u* (Hessian eigenvalues "
            f"{lam[0]:.3g} along ({dirs[0]}) and {lam[-1]:.3g} along ({dirs[-1]})), "
            "so ke ku Hess V_u(q_u*) is indefinite for either sign of ke ku and V_d cannot have "
            "a minimum at q*"
        )
    return 1.0 if lam[0] > 0 else -1.0


def _patterns(
    sigma: float, lemma1: bool | Literal["auto"]
) -> tuple[list[tuple[float, float]], bool, list[str]]:
    """Sign patterns (k_a, sign k_u) to search with k_e = 1, whether Lemma 1 holds on them,
    and notes."""
    if sigma > 0:  # lemma1 False: both signs of k_a; "auto" or True: Lemma 1's alone
        return ([(1.0, 1.0), (-1.0, 1.0)], False, []) if not lemma1 else ([(1.0, 1.0)], True, [])
    why = (
        "V_u has a maximum at q_u* (e.g. an upright pendulum): A7 needs ke ku < 0, so "
        "sign(ke) = sign(ka) = sign(ku) (Lemma 1, eq. (18) [sigcon]) cannot hold with it (remark "
        "R2 of the paper); the passivity argument of Sec. 3 is given up, Prop. 3's "
        "Lyapunov argument is kept"
    )
    if lemma1 and not isinstance(lemma1, str):  # True (NumPy's too)
        raise GainError(f"Lemma 1's sign condition and A7 cannot both hold: {why}")
    return [(1.0, -1.0), (-1.0, -1.0)], False, [why]


def _failure(objs: list[_Objective]) -> tuple[str, str, np.ndarray, Gains] | None:
    """The worst constraint of the least violating gains the objectives (of one problem)
    saw (None if they saw none): the condition (``"A5"`` or ``"A7"``), what fails in words,
    the configuration where it is worst, and the gains."""
    det_margin = objs[0].p.det_margin
    least = min((o.least for o in objs if o.least is not None), key=lambda t: t[0], default=None)
    if least is None:
        return None
    _, g, marg = least
    name, (val, q) = min(marg.items(), key=lambda kv: kv[1][0])
    what = {
        "A5": f"det K(q_u)/det K(q_u*) >= {det_margin:g} (A5, well-posedness with a margin): "
        f"the least violating gains reach {val + det_margin:.3g} at q = {_vec(q)}, K(q_u) "
        "near singular",
        "A7": "M_d(q_u) > 0 (A7): the least violating gains reach min eig/max eig "
        f"{val + TUNE_MD_FLOOR:.3g} at q = {_vec(q)}",
        "hessian": "an isolated minimum of V_d at q* (A7): its Hessian stays indefinite",
    }[name]
    return ("A5" if name == "A5" else "A7"), what, q, g


def _infeasible(objs: list[_Objective]) -> GainError:
    """The GainError for a search (the objectives of one problem) that found no gains
    meeting the conditions on the problem's domain."""
    failure = _failure(objs)
    where = domain_text(objs[0].p.robot.coordinate_names, objs[0].p.bank_box)
    if failure is None:
        return GainError(f"no gains could be evaluated on the domain {where}")
    condition, what, _, g = failure
    return GainError(
        f"no gains meet A5 and A7 on the domain {where}: the condition that fails is "
        f"{condition}, {what} (least violating gains: {_gains_repr(g)}); narrow the domain "
        "around q*, e.g. where the coupling m_au(q_u) keeps its rank"
    )


def _rounded(p: _Problem, g: Gains) -> Gains:
    """g with every gain rounded to 4 significant digits if that still meets the
    constraints, else to 6, else g itself."""
    for digits in (4, 6):

        def r(x: GainValue, d: int = digits) -> GainValue:  # a 0-d result as NumPy's float
            return np.vectorize(lambda v: float(f"{v:.{d}g}"), otypes=[float])(x)[()]

        try:
            h = g.replace(**{k: r(getattr(g, k)) for k in _GAIN_NAMES})
        except GainError:
            continue
        if _violation(_margins(p, h)) == 0.0:
            return h
    return g


# ---------------------------------------------------------------------------- domain search
#: Smallest singular value of m_aa^-1 m_au(q_u), relative to its value at q*, below which
#: the domain search's gain-independent pre-bound stops a half-width (upright pendulums).
RANK_FLOOR = 0.02
#: Points per half-width at which the pre-bound looks at the coupling.
RANK_GRID = 128
#: Bisection steps on the common scale of the unactuated half-widths (resolution 2^-6).
BISECT_STEPS = 6
#: Bisection steps when one side alone is grown afterwards.
GROW_STEPS = 3
#: Share of the largest feasible half-width that the gains are tuned on, on a side that
#: A5 or A7 stops (a side that stops at a limit keeps it): at the feasibility edge every
#: feasible gain is pinned by it (the bundled cart-pole: decay 0.22 1/s, the certified
#: region 0.8 % of the box, +-0.013 rad of pole), on half of it the decay is 2.3 1/s and
#: the region reaches +-0.46 rad (42 % of the box).
DOMAIN_MARGIN = 0.5
#: Differential evolution's budget in a feasibility probe (generations, population factor).
PROBE_MAXITER = 8
PROBE_POPSIZE = 6


@dataclass(frozen=True)
class DomainSide:
    """Where one side of the found domain stops, and why.

    Attributes:
        coordinate: the unactuated coordinate.
        side: ``"lower"`` or ``"upper"``.
        bound: the domain's bound there [rad]/[m] (the gains are tuned on it).
        feasible_bound: the largest bound on which the probes found gains meeting A5 and
            A7 (``bound`` is :data:`DOMAIN_MARGIN` of the way to it from q* on a side that
            A5 or A7 stops).
        reason: ``"limit"`` (the joint's limit, or the default span around q* of a joint
            without one), ``"coupling"`` (the gain-independent pre-bound: m_au(q_u) falls
            towards rank loss, where A7 cannot hold at a maximum of V_u), ``"A5"`` or
            ``"A7"`` (a probe just beyond found no gains meeting it).
        detail: the reason in words, with the numbers.
        q: the configuration where the condition fails for the least violating gains
            (``None`` for a limit).
    """

    coordinate: str
    side: str
    bound: float
    reason: str
    detail: str
    q: np.ndarray | None = None
    feasible_bound: float = float("nan")


@dataclass(frozen=True, repr=False)
class DomainSearch(Result):
    """How :func:`tune_gains` found its domain when none was given.

    Attributes:
        domain: the box the gains are tuned on (lower, upper), (n,) each.
        feasible: the largest box found on which gains meeting A5 and A7 exist.
        start: the box the search started from (:func:`~pidpbc_pin.validation.
            centred_domain`, with the coupling pre-bound on the unactuated coordinates).
        sides: a :class:`DomainSide` per side of each unactuated coordinate.
        probes: feasibility probes run; wall_time: their time [s].
        coordinate_names, robot_name: the robot.
    """

    domain: tuple[np.ndarray, np.ndarray]
    feasible: tuple[np.ndarray, np.ndarray]
    start: tuple[np.ndarray, np.ndarray]
    sides: tuple[DomainSide, ...]
    probes: int
    wall_time: float
    coordinate_names: tuple[str, ...] = ()
    robot_name: str = ""

    def reason(self) -> str:
        """One line per side: where it stops and why."""
        return "; ".join(f"{d.coordinate} {d.side} {d.bound:.4g}: {d.reason}" for d in self.sides)

    def _title(self) -> str:
        return f"Domain found for {self.robot_name!r}"

    def _lines(self) -> list[str]:
        lines = [f"  {domain_text(self.coordinate_names, self.domain)}"]
        lines += [f"  {d.coordinate} {d.side} bound {d.bound:.4g}: {d.detail}" for d in self.sides]
        lines.append(f"  {self.probes} feasibility probes in {self.wall_time:.2f} s")
        return lines

    def _repr_items(self) -> list[str]:
        return [repr(self.robot_name), f"probes={self.probes}"]

    def _content(self) -> dict[str, object]:
        boxes = {"domain": self.domain, "feasible": self.feasible, "start": self.start}
        return {
            **{k: {"lower": lo, "upper": hi} for k, (lo, hi) in boxes.items()},
            "sides": [asdict(d) for d in self.sides],
            **fields_of(self, "probes", "wall_time"),
        }


def _coupling_cap(robot: Robot, q_star: np.ndarray, i: int, sign: float, width: float) -> float:
    """The distance from q*_i (towards ``sign``) at which the smallest singular value of
    m_aa^-1 m_au(q_u) first falls under :data:`RANK_FLOOR` of its value at q*, on
    :data:`RANK_GRID` points of the half-width (``width`` if it never does)."""
    ts = np.linspace(0.0, width, RANK_GRID + 1)
    qs = np.tile(q_star, (len(ts), 1))
    qs[:, i] += sign * ts
    sv = np.linalg.svd(_Bank(robot, qs).X, compute_uv=False).min(axis=1)
    if not sv[0] > 0.0:
        return width
    low = np.flatnonzero(sv[1:] < RANK_FLOOR * sv[0])
    return float(ts[1 + low[0]]) if low.size else width


def _bisect(
    inside: Callable[[float], bool], good: float, bad: float, steps: int
) -> tuple[float, float]:
    """(good, bad) after ``steps`` bisections of [good, bad] on the test ``inside``."""
    for _ in range(steps):
        t = 0.5 * (good + bad)
        good, bad = (t, bad) if inside(t) else (good, t)
    return good, bad


class _DomainSearch:
    """The documented search of :func:`tune_gains` for the largest feasible box."""

    def __init__(
        self, robot: Robot, q_star: np.ndarray, make: Callable[..., _Problem], upright: bool
    ) -> None:
        self.robot, self.q_star, self.make = robot, q_star, make
        self.probes = 0
        self.hint: tuple[tuple[float, float], np.ndarray] | None = None
        self.failed: list[_Objective] = []  # the objectives of the last failed probe
        self.lo0, self.hi0 = validation.domain(robot, None, centre=q_star)
        limited = np.isfinite(robot.position_limits()[0])
        # per unactuated coordinate and side (0 lower, 1 upper): the capped half-width
        self.cap = np.zeros((robot.s, 2))
        self.cap_reason: dict[tuple[int, int], tuple[str, str]] = {}
        for i, j in np.ndindex(robot.s, 2):
            sign = 2.0 * j - 1.0
            width = float(sign * ((self.lo0, self.hi0)[j][i] - q_star[i]))
            span = "pi" if robot.joint_kinds[i] != "prismatic" else f"{width:g} m"
            why = f"the default span q* +- {span} (no usable joint limit)"
            self.cap_reason[i, j] = ("limit", "the joint's URDF limit" if limited[i] else why)
            cap = _coupling_cap(robot, q_star, i, sign, width) if upright else width
            self.cap[i, j] = cap
            if cap < width:
                self.cap_reason[i, j] = (
                    "coupling",
                    f"m_aa^-1 m_au(q_u) falls under {RANK_FLOOR:g} of its value at q* at "
                    f"{robot.coordinate_names[i]} = {q_star[i] + sign * cap:.4g}: near its rank "
                    "loss A7 cannot hold for any gains at a maximum of V_u (M_d's block "
                    "ke ku m_uu < 0 on the null space of m_au)",
                )

    def box(self, ext: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = self.robot.s
        lo, hi = self.lo0.copy(), self.hi0.copy()
        lo[:s] = self.q_star[:s] - ext[:, 0] * self.cap[:, 0]
        hi[:s] = self.q_star[:s] + ext[:, 1] * self.cap[:, 1]
        return lo, hi

    def fits(self, ext: np.ndarray) -> bool:
        """Whether gains meeting A5 and A7 on the samples of box(ext) were found by a small
        differential evolution (stopped at the first feasible candidate; the last feasible
        gains are tried first); the objectives of a failed probe are kept in ``failed``."""
        self.probes += 1
        p = self.make(self.box(ext), probe=True, maxiter=PROBE_MAXITER, popsize=PROBE_POPSIZE)
        order = sorted(p.patterns, key=lambda pat: self.hint is None or pat != self.hint[0])
        objs = [_Objective(p, *pattern, mode="feasibility") for pattern in order]
        for pattern, obj in zip(order, objs, strict=True):
            if self.hint is not None and self.hint[0] == pattern:
                obj(self.hint[1])
            if obj.found is None:
                _evolve(obj)
            if obj.found is not None:
                self.hint = (pattern, obj.found)
                return True
        self.failed = objs
        return False

    def _why(self) -> tuple[str, str, np.ndarray | None]:
        """Why the last failed probe failed: (condition, text, where)."""
        failure = _failure(self.failed)
        if failure is None:
            return "A5", "no gains could be evaluated just beyond", None
        condition, what, q, _ = failure
        return condition, f"just beyond, no gains were found meeting {what}", q

    def _grow(
        self, ext: np.ndarray, i: int, j: int, bad: float
    ) -> tuple[np.ndarray, tuple[str, str, np.ndarray | None] | None]:
        """ext with side (i, j) grown alone: to the common scale ``bad`` that failed, to the
        full width, else bisected between; and why it stops (``None``: at the full width)."""

        def grown(t: float) -> np.ndarray:  # ext with entry (i, j) (row-major 2 i + j) at t
            return np.where(np.arange(ext.size).reshape(ext.shape) == 2 * i + j, t, ext)

        if not self.fits(grown(bad)):
            return ext, self._why()
        if self.fits(grown(1.0)):
            return grown(1.0), None
        return grown(_bisect(lambda t: self.fits(grown(t)), bad, 1.0, GROW_STEPS)[0]), self._why()

    def run(self) -> DomainSearch:
        """The DomainSearch of the largest feasible box found; GainError when even the
        smallest box tried fails."""
        t0 = time.perf_counter()
        s = self.robot.s
        ext = ones = np.ones((s, 2))
        why: dict[tuple[int, int], tuple[str, str, np.ndarray | None] | None] = {}
        if not self.fits(ones):
            # a common scale of the half-widths by bisection, then each side grown alone
            good, bad = _bisect(lambda t: self.fits(t * ones), 0.0, 1.0, BISECT_STEPS)
            if good == 0.0:
                raise _infeasible(self.failed)  # on the smallest box tried, bad * ones
            ext = good * ones
            for i, j in np.ndindex(s, 2):
                ext, why[i, j] = self._grow(ext, i, j, bad)
        flo, fhi = self.box(ext)
        lo, hi = self.box(np.where(ext >= 1.0, ext, DOMAIN_MARGIN * ext))
        sides = []
        for i, j in np.ndindex(s, 2):
            edge = float((flo, fhi)[j][i])
            stop = why.get((i, j))
            reason, detail, q = stop or (*self.cap_reason[i, j], None)
            if stop:
                detail = (
                    f"{DOMAIN_MARGIN:g} of the way to {edge:.4g}, the largest bound with "
                    f"feasible gains; {detail}"
                )
            name = self.robot.coordinate_names[i]
            bound = float((lo, hi)[j][i])
            sides.append(DomainSide(name, ("lower", "upper")[j], bound, reason, detail, q, edge))
        for b in (lo, hi, flo, fhi):
            b.setflags(write=False)
        return DomainSearch(
            domain=(lo, hi),
            feasible=(flo, fhi),
            start=self.box(ones),
            sides=tuple(sides),
            probes=self.probes,
            wall_time=time.perf_counter() - t0,
            coordinate_names=self.robot.coordinate_names,
            robot_name=self.robot.name,
        )


# ---------------------------------------------------------------------------- entry point
#: The integer options of :func:`tune_gains` and their least values.
_INTEGER_OPTIONS = (("maxiter", 1), ("popsize", 4), ("mix_evaluations", 1))


def _options(objective: object, lemma1: object, *integers: object) -> dict[str, float] | None:
    """The options of :func:`tune_gains` checked (``integers``: those of
    :data:`_INTEGER_OPTIONS`, in order); the weights of a mixed objective (a mapping), or
    None for "decay" / "region"."""
    if not (isinstance(lemma1, (bool, np.bool_)) or (isinstance(lemma1, str) and lemma1 == "auto")):
        raise ConfigurationError(f"lemma1 must be 'auto', True or False, got {lemma1!r}")
    for (name, lo), val in zip(_INTEGER_OPTIONS, integers, strict=True):
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < lo:
            raise ConfigurationError(f"{name} must be an integer >= {lo}, got {val!r}")
    if isinstance(objective, str) and objective in _OBJECTIVES:
        return None
    if not isinstance(objective, Mapping):
        raise ConfigurationError(
            f"objective must be one of {', '.join(map(repr, _OBJECTIVES))} or a mapping of "
            f"weights over {', '.join(map(repr, _MIX_TERMS))}, got {objective!r}"
        )
    out: dict[str, float] = {}
    for key, w in objective.items():
        if key not in _MIX_TERMS:
            raise ConfigurationError(
                f"objective weight {key!r} is unknown; the terms are "
                + ", ".join(map(repr, _MIX_TERMS))
            )
        out[key] = validation.number(f"objective weight {key!r}", w, low=0.0)
    if not any(out.values()):
        raise ConfigurationError(f"objective weights must not all be 0, got {objective!r}")
    return out


@_progress.reports_progress("tune_gains", "evaluation")
def tune_gains(
    robot: Robot,
    q_star: ArrayLike | str,
    domain: DomainLike = None,
    objective: str | Mapping[str, float] = "decay",
    cancel_potential: bool = True,
    samples: int = 256,
    seed: SeedLike = 0,
    *,
    progress: bool = False,
    diagonal: bool = False,
    lemma1: bool | Literal["auto"] = "auto",
    det_margin: float = DET_MARGIN,
    maxiter: int = 30,
    popsize: int = 8,
    region_samples: int = 1024,
    mix_evaluations: int = MIX_EVALUATIONS,
    q_star_guess: ArrayLike | None = None,
    torque_limits: TorqueLimitsLike = "urdf",
    method: str = "pidpbc",
) -> TuningResult | IdaTuningResult:
    """Gains of the PID-PBC that satisfy A5, A7 (and Lemma 1 where possible) on a domain,
    maximising the decay rate of the linearised closed loop or the certified region.

    **Constraints**, on the ``samples`` seeded configurations that
    :meth:`PIDPBC.check_gains` uses for the same ``domain`` and ``seed`` (so its report
    agrees), with margins so that the gains do not sit on a boundary:

    * A5 with a margin: :math:`\\det K(q_u) / \\det K(q_u^\\star) \\ge` ``det_margin``
      (K of eq. (15) [bark0] keeps its sign and stays away from singular);
    * A7: :math:`\\lambda_{\\min}(M_d)/\\lambda_{\\max}(M_d) \\ge 10^{-6}` (eq. (32) [mdph]) and the
      same for the Hessian of V_d at q* (eq. (34) [vdph]), the test of ``check_gains``;
    * Lemma 1 (eq. (18) [sigcon]) when ``lemma1`` is ``"auto"`` and V_u has a minimum at q_u*, or
      ``True``; it cannot hold with A7 at a maximum of V_u (module docstring).

    **Objective**: ``"decay"``: :math:`-\\max \\mathrm{Re}\\,\\lambda` over ``ctrl.poles()``
    [1/s]; ``"region"``: the fraction of the samples, at rest, below the smallest V_d on the
    domain's boundary, capped by the torque limit when one is set (the certified region's
    share of the domain; ties broken by the decay rate); a mapping of weights such as
    ``{"decay": 1, "torque": 0.5}`` over ``"decay"``, ``"region"`` and ``"torque"``: after
    the decay search, ``mix_evaluations`` Nelder-Mead evaluations from its optimum maximise
    :math:`w_d\\,\\text{decay}/\\text{decay}_0 + w_r\\,\\text{fraction}
    - w_t \\max|\\tau|/\\max|\\tau|_0`, the peak torque from :func:`nominal_run` (one run per
    candidate), both normalised by their values at the decay optimum.

    **Search**: k_e = 1 and |k_a| = 1 (two exact symmetries of the law, module docstring);
    for each admissible sign pattern of (k_a, k_u), a seeded
    ``scipy.optimize.differential_evolution`` (``maxiter`` generations of ``popsize`` x
    dims candidates, Latin hypercube start) over the log10-magnitudes of |k_u|, K_P, K_I,
    K_D in :data:`LOG_BOUNDS` (4 numbers, or 1 + 3 m with ``diagonal=True``), infeasible
    candidates ranked by their constraint violation below every feasible one; then
    Nelder-Mead from the best. Deterministic for a given seed. The gains are rounded to 4
    (else 6) significant digits when the rounded gains still meet the constraints.

    **Domain search** (``domain=None``): the largest box around q* on which gains meeting
    A5 and A7 exist, per side of each unactuated coordinate, within the joint limits (the
    default box centred on q*: :func:`~pidpbc_pin.validation.centred_domain`; the actuated
    coordinates keep it: M, K and M_d do not depend on them). At a maximum of V_u (an
    upright pendulum) a gain-independent pre-bound first stops each half-width where the
    smallest singular value of :math:`m_{aa}^{-1} m_{au}(q_u)` along the axis falls under
    :data:`RANK_FLOOR` of its value at q*: where m_au loses rank, M_d's block
    :math:`k_e k_u m_{uu} < 0` on its null space and A7 fails for any gains. Then
    feasibility probes, each a small differential evolution (:data:`PROBE_MAXITER`
    generations of :data:`PROBE_POPSIZE` x dims) on the A5/A7 margins alone over the same
    seeded samples, stopped at the first feasible gains and started from the last feasible
    ones: the whole box, else :data:`BISECT_STEPS` bisections of a common scale of the
    half-widths, then each side grown alone (one probe at the failed scale, then
    :data:`GROW_STEPS` bisections). The gains are tuned on :data:`DOMAIN_MARGIN` of the
    largest feasible half-width on each side that A5 or A7 stops (at the feasibility edge
    every feasible gain is pinned by it: decay and region collapse), the full width on a
    side that stops at a limit. ``result.domain`` is that box, ``result.domain_search``
    says per side where it stops and why (limit, coupling pre-bound, A5 or A7 with the
    configuration where the least violating gains fail). A given domain keeps its meaning.

    **Torque limits** (``torque_limits``, default ``"urdf"``: the URDF's ``<limit
    effort>`` of the actuated joints where declared): the certified region is the largest
    sub-level set of H_d on whose sampled states :math:`|\\tau_i| \\le b_i`
    (:func:`region_of_attraction`, ``torque_limits``), and ``result.peak_torque`` the
    largest torque over it. When the limit binds at the decay optimum (it lowers the
    region's level on the search's samples), a second search from that optimum maximises
    the decay rate times the share of the samples, at rest, in the torque-limited region
    (its level from the exact torque along one seeded velocity ray per sample); a
    GainError says so, with the limit and the torque the best gains need, when no sample
    of the domain lies in it. ``None`` ignores limits.

    **Cost** (measured on the bundled models, 2 cores shared with other work, warm
    caches): a default one-call tune takes 3-20 s: the domain search 0-7 s (1 probe when
    the whole box is feasible, 13 for the cart-pole, 19 for the spherical pendulum, each
    0.1-0.5 s), the gain search 2-10 s (about 1200 evaluations), the certified region and
    nominal run about 1 s; a binding torque limit adds a second gain search.

    Args:
        robot: a :class:`~pidpbc_pin.Robot` in the class.
        q_star: the equilibrium (n,), assignable (eq. (25) [nabvu1]), or ``"nearest"``
            (the assignable equilibrium nearest to ``q_star_guess``, as in
            :class:`~pidpbc_pin.PIDPBC`).
        domain: configuration box where the conditions must hold (as for
            :func:`~pidpbc_pin.check_assumptions`, the joints not named taking the default
            box centred on q*); ``None``: found by the domain search (above).
        objective: ``"decay"``, ``"region"`` or a mapping of weights (above).
        cancel_potential: the variant of Prop. 3 (True) or Prop. 4 (False, needs A8).
        samples, seed: of the gain conditions (``seed``: an int, a ``numpy.random.Generator``,
            drawn from once, or a ``numpy.random.SeedSequence``; the result records the int).
        progress: a tqdm bar on stderr counting the objective evaluations.
        diagonal: diagonal K_P, K_I, K_D (m > 1) instead of scalars.
        lemma1: ``"auto"``, ``True`` (required; GainError when impossible), ``False``.
        det_margin: floor of det K(q_u)/det K(q_u*), in (0, 1).
        maxiter, popsize: differential evolution's budget.
        region_samples: samples of the certified region computed for the result.
        mix_evaluations: budget of the second stage of a mixed objective.
        q_star_guess: with ``q_star="nearest"``: where to look (n,) (default q = 0).
        torque_limits: ``"urdf"``, ``None`` or bounds b > 0 (a number or (m,), ``inf``:
            none on that coordinate) [N] or [N m] (above).
        method: ``"pidpbc"`` (this function) or ``"idapbc"``: the free parameters of an
            :class:`~pidpbc_pin.IDAPBC` (:mod:`pidpbc_pin.analysis.tune_ida`; it uses
            ``domain``, ``objective`` (``"decay"`` or ``"region"``: decay x region),
            ``samples``, ``seed``, ``maxiter``, ``popsize``, ``torque_limits`` and returns
            an :class:`~pidpbc_pin.analysis.tune_ida.IdaTuningResult`).

    Returns:
        A :class:`TuningResult`: gains, controller, decay rate, GainReport, domain (and how
        it was found), certified region, peak torque over it, nominal-run peak torque,
        summary.

    Raises:
        NotInClassError: the robot is outside the class (or A8 fails without cancellation).
        EquilibriumError: q* is not assignable.
        GainError: no gains can meet the conditions; the message names the condition and
            why (V_u flat or a saddle at q_u*; K(q_u) singular or M_d indefinite somewhere in
            the given domain, or in the smallest box the search tried, for every gain tried;
            a torque limit no gains keep anywhere on the domain).
        ConfigurationError: bad arguments.
    """
    if method not in METHODS:
        raise ConfigurationError(f"method must be one of {METHODS}, got {method!r:.60}")
    if method == "idapbc":
        return tune_idapbc(
            robot,
            q_star,
            domain,
            samples,
            validation.seed(seed),
            maxiter=maxiter,
            popsize=popsize,
            torque_limits=torque_limits,
            objective=str(objective),
        )
    t0 = time.perf_counter()
    robot = require_robot(robot)
    samples, seed = validation.samples(samples), validation.seed(seed)
    det_margin = validation.tolerance(det_margin, "det_margin", DET_MARGIN)
    weights = _options(objective, lemma1, maxiter, popsize, mix_evaluations)
    report = check_assumptions(robot, samples=64, seed=0)
    report.raise_if_not_in_class()
    any_gains = Gains(ke=1.0, ka=1.0, ku=2.0)  # q* resolved and checked as PIDPBC does
    q_eq = PIDPBC(
        robot, any_gains, q_star, cancel_potential, q_star_guess=q_star_guess, _report=report
    ).q_star
    limit = torque_limit(robot, torque_limits)
    sigma = _sign_of_keku(robot, q_eq)
    patterns, holds1, notes = _patterns(sigma, lemma1)
    label = "decay" if weights else str(objective)
    make = functools.partial(
        _Problem,
        robot,
        q_eq,
        bool(cancel_potential),
        report,
        samples=samples,
        seed=seed,
        det_margin=det_margin,
        diagonal=bool(diagonal) and robot.m > 1,
        objective=label,
        limit=limit,
        patterns=patterns,
        maxiter=int(maxiter),
        popsize=int(popsize),
    )

    search: DomainSearch | None = None
    if domain is None:
        finder = _DomainSearch(robot, q_eq, make, sigma < 0)
        search = finder.run()
        box, hint = search.domain, finder.hint
    else:
        box, hint = validation.domain(robot, domain, centre=q_eq), None
        validation.require_inside(robot, q_eq, box)
    p = make(box)
    best, objs = _best(p, "objective", hint)
    if limit is not None and label == "decay" and not weights:
        best, label = _limited_search(p, best, notes)
    gains, mix = best[1].gains(best[2]), None
    if weights:
        mix = _Mix(best[1], weights, int(mix_evaluations))
        gains = mix.run(best[2])
        label = "mix(" + ", ".join(f"{k}={w:g}" for k, w in weights.items()) + ")"
    evaluations = sum(o.evaluations for o in objs) + (mix.evaluations if mix else 0)
    return _result(
        p, _rounded(p, gains), label, holds1, notes, mix, region_samples, evaluations, t0, search
    )


def _limited_search(
    p: _Problem, best: tuple[float, _Objective, np.ndarray], notes: list[str]
) -> tuple[tuple[float, _Objective, np.ndarray], str]:
    """With a torque limit: if it binds at the decay optimum, a second search maximising
    the decay rate times the torque-limited region's share (started from that optimum),
    noted in ``notes``; and the objective's label. GainError when no gains leave any sample
    of the domain in the torque-limited region."""
    if _limited_region(p, best[1].gains(best[2]))[1] >= 1.0:  # the limit does not bind
        return best, "decay"
    out, _ = _best(p, "limited", ((best[1].ka, best[1].sku), best[2]))  # x0 is feasible
    g = out[1].gains(out[2])
    if _limited_region(p, g)[0] <= 0.0:
        raise _torque_infeasible(p, g)
    notes.append(
        "the torque limit binds: the search maximised the decay rate times the share of the "
        "domain's samples, at rest, in the torque-limited region"
    )
    return out, "decay x torque-limited region"


def _torque_infeasible(p: _Problem, g: Gains) -> GainError:
    """The GainError for a torque limit that no gains keep anywhere useful: the limit and
    the torque the best gains need at rest at the domain's sample nearest q*."""
    lo, hi = p.bank_box
    scale = np.where(hi > lo, (hi - lo) / 2.0, 1.0)
    qs = p.bank.qs
    k = int(np.argmin(np.abs((qs - p.q_star) / scale).max(axis=1)))
    tau = np.abs(p.controller(g).static_torque(qs[k], np.zeros(p.robot.n)))
    assert p.limit is not None
    return GainError(
        f"no gains keep the torque within the limit |tau| <= {_vec(p.limit)} [N]/[N m] "
        f"anywhere useful on the domain {domain_text(p.robot.coordinate_names, p.bank_box)}: "
        f"the best gains found ({_gains_repr(g)}) need |tau| = {_vec(tau)} at rest already "
        f"at the sample nearest q* (q = {_vec(qs[k])}), and no sample of the domain lies in "
        "the torque-limited region; raise the limit, or narrow the domain around q*"
    )


def _result(
    p: _Problem,
    gains: Gains,
    label: str,
    holds1: bool,
    notes: list[str],
    mix: _Mix | None,
    region_samples: int,
    evaluations: int,
    t0: float,
    search: DomainSearch | None = None,
) -> TuningResult:
    """The TuningResult for the final gains: controller, poles, GainReport, region, run."""
    box = p.bank_box
    ctrl = p.controller(gains)
    rate, poles = decay_rate(ctrl)
    region = region_of_attraction(
        ctrl, box, region_samples, p.seed, det_margin=p.det_margin, torque_limits=p.limit
    )
    nominal = nominal_run(ctrl, domain=box, region=region)
    if mix is not None:
        value = mix.value(rate, _region_fraction(p, gains), float(nominal.peak_torque.max()))
    else:
        value = rate if label == "decay" else _region_fraction(p, gains)
    signs = tuple("+" if x > 0 else "-" for x in (gains.ke, gains.ka, gains.ku))
    return TuningResult(
        gains=gains,
        controller=ctrl,
        decay_rate=rate,
        poles=poles,
        report=ctrl.check_gains(samples=p.samples, domain=box, seed=p.seed),
        region=region,
        nominal=nominal,
        objective=label,
        value=float(value),
        domain=box,
        samples=p.samples,
        seed=p.seed,
        sign_pattern="(" + ", ".join(signs) + ")",
        lemma1=holds1,
        notes=tuple(notes),
        evaluations=evaluations,
        wall_time=time.perf_counter() - t0,
        domain_search=search,
        torque_limit=p.limit,
        peak_torque=np.asarray(region.peak_torque, dtype=float),
    )


class _Mix:
    """Second stage of a mixed objective: Nelder-Mead from the decay optimum x0 on

    .. math::

        J = w_d \\frac{\\text{decay}}{\\text{decay}_0} + w_r\\, \\text{fraction}
            - w_t \\frac{\\max|\\tau|}{\\max|\\tau|_0},

    the decay rate and the nominal run's peak torque normalised by their values at x0
    (``ref``), the region fraction as in ``objective="region"``; candidates that break a
    constraint or whose nominal run fails are rejected."""

    def __init__(self, obj: _Objective, weights: Mapping[str, float], budget: int) -> None:
        self.obj, self.w, self.budget = obj, dict(weights), budget
        self.evaluations = 0
        self.ref = (1.0, 1.0)  # (decay_0, max|tau|_0)
        self.q0: np.ndarray | None = None  # the nominal run's start, from x0's region

    def value(self, rate: float, fraction: float, peak: float) -> float:
        terms = (rate / self.ref[0], fraction, -peak / self.ref[1])
        return sum(self.w.get(k, 0.0) * t for k, t in zip(_MIX_TERMS, terms, strict=True))

    def _terms(self, x: np.ndarray) -> tuple[float, float, float] | None:
        p = self.obj.p
        self.evaluations += 1
        _progress.advance()
        try:
            g = self.obj.gains(x)
            if _violation(_margins(p, g)) > 0.0:
                return None
            ctrl = p.controller(g)
            rate, _ = decay_rate(ctrl)
            run = nominal_run(ctrl, self.q0, domain=p.bank_box)
        except (PidPbcError, np.linalg.LinAlgError):
            return None
        if run.status != "success" or not rate > 0.0:
            return None
        return rate, _region_fraction(p, g), float(run.peak_torque.max())

    def run(self, x0: np.ndarray) -> Gains:
        p = self.obj.p
        try:
            ctrl0 = p.controller(self.obj.gains(x0))
            region = region_of_attraction(ctrl0, p.bank_box, samples=512, seed=p.seed)
            self.q0 = _nominal_start(region, p.q_star, NOMINAL_STEP)
        except PidPbcError:
            self.q0 = p.q_star.copy()
        start = self._terms(x0)
        if start is None:  # the decay optimum's own nominal run failed: keep it
            return self.obj.gains(x0)
        self.ref = (start[0], start[2])

        def f(x: np.ndarray) -> float:
            t = self._terms(np.asarray(x, dtype=float))
            return _INFEASIBLE if t is None else -self.value(*t)

        return self.obj.gains(_polish(p, f, x0, -self.value(*start), self.budget, 1e-6)[0])
