"""Gain synthesis for the PID-PBC of Romero, Donaire, Ortega (2018).

:func:`tune_gains` searches the signs and magnitudes of (k_e, k_a, k_u) and K_P, K_I, K_D so
that A5 (det K(q_u) != 0, eq. (15) [bark0]), A7 (M_d(q_u) > 0, eq. (32) [mdph], and V_d with an
isolated
minimum at q*, eq. (34) [vdph]) and, where it can hold together with A7, the sign condition of
Lemma 1 (eq. (18) [sigcon]) hold on seeded samples of a domain, and maximises the decay rate of the
closed loop linearised at q* (or the certified region of attraction).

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

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike

from .. import _progress, validation
from ..errors import ConfigurationError, GainError, PidPbcError
from ..reports import Result, domain_text, evidence
from ._types import DomainLike
from .region import DET_MARGIN, RegionEstimate, _Bank, _boundary_samples

if TYPE_CHECKING:
    from ..assumptions import AssumptionReport
    from ..controller import PIDPBC, GainReport, Gains
    from ..protocols import SeedLike
    from ..robot import Robot
    from ..simulation import Controller

#: A gain as :class:`~pidpbc_pin.Gains` holds it: a number or an (m, m) matrix.
GainValue = float | np.ndarray

__all__ = ["NominalRun", "TuningResult", "nominal_run", "tune_gains"]

#: Floor of min eig(M_d)/max eig(M_d) on the samples that the tuner asks for (A7).
TUNE_MD_FLOOR = 1e-6
#: Floor of min eig/max eig of the Hessian of V_d at q* that the tuner asks for (A7).
TUNE_HESSIAN_FLOOR = 1e-6
#: Bounds of the log10-magnitudes searched: |k_u|, K_P, K_I, K_D (k_e = |k_a| = 1).
LOG_BOUNDS = {"ku": (-2.0, 3.0), "KP": (-2.0, 3.0), "KI": (-2.0, 3.0), "KD": (-4.0, 2.0)}

_OBJECTIVES = ("decay", "region")
_MIX_TERMS = ("decay", "region", "torque")
#: Objective evaluations of the second stage of a mixed objective (one nominal run each).
MIX_EVALUATIONS = 40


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
            "  from rest at q0 = "
            + np.array2string(self.q0, precision=4, separator=", ")
            + f" for {self.t_final:g} s: {self.status}",
            "  peak |tau| = " + np.array2string(self.peak_torque, precision=4, separator=", "),
            f"  final error max |q - q*| = {self.final_error:.3g} [rad]/[m]",
        ]

    def _repr_items(self) -> list[str]:
        return [
            repr(self.robot_name),
            f"status={self.status!r}",
            "peak_torque=" + np.array2string(self.peak_torque, precision=4, separator=", "),
            f"final_error={self.final_error:.3g}",
        ]

    def _content(self) -> dict[str, object]:
        return {
            "q0": self.q0,
            "t_final": self.t_final,
            "status": self.status,
            "peak_torque": self.peak_torque,
            "final_error": self.final_error,
        }


def nominal_run(
    ctrl: Controller,
    q0: ArrayLike | None = None,
    t_final: float = 10.0,
    domain: DomainLike = None,
    step: float = 0.1,
) -> NominalRun:
    """Peak |tau| of a nominal run of a PID-PBC: from rest at ``q0``, ``t_final`` seconds.

    The default run starts at :math:`q_0 = q^\\star + \\text{step}\\,(q_{hi} - q_{lo})/2`,
    clipped to the domain: every coordinate displaced by ``step`` (10 %) of the domain's
    half-width towards its upper bound, a small step from rest such as a first test on a
    bench would make. The run is ``pp.simulate`` with its default tolerances and stops.
    """
    from ..robot import Robot
    from ..simulation import simulate

    robot = getattr(ctrl, "robot", None)
    if not isinstance(robot, Robot) or not hasattr(ctrl, "q_star"):
        raise ConfigurationError(
            f"nominal_run needs a controller with .robot and .q_star (PIDPBC, LQR...), got "
            f"{type(ctrl).__name__} {ctrl!r:.40}"
        )
    step = _nominal_step(step)
    t_final = validation.positive("t_final", t_final, unit="[s]")
    lo, hi = validation.domain(robot, domain)
    if q0 is None:
        q0 = np.clip(ctrl.q_star + step * (hi - lo) / 2.0, lo, hi)
    q0 = robot.check_vector(q0, "q0")
    traj = simulate(ctrl, q0, t_final=t_final, n_out=401, rtol=1e-8, atol=1e-10)
    peak = np.abs(traj.tau).max(axis=0) if len(traj) else np.full(robot.m, np.nan)
    err = float(np.abs(traj.q[-1] - ctrl.q_star).max()) if len(traj) else float("nan")
    return NominalRun(
        q0.copy(), float(t_final), traj.status, peak, err, robot.name, robot.coordinate_names
    )


def _nominal_step(step: object) -> float:
    """``step`` of :func:`nominal_run`: a number in (0, 1]."""
    if isinstance(step, (bool, np.bool_)) or not isinstance(step, (int, float, np.number)):
        raise ConfigurationError(f"step must be a number in (0, 1], got {step!r:.40}")
    try:
        val = float(step)
    except OverflowError as exc:
        raise ConfigurationError("step must be a number in (0, 1], got a huge int") from exc
    if not 0.0 < val <= 1.0:
        raise ConfigurationError(f"step must be a number in (0, 1], got {step!r}")
    return val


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
        return f"Tuned PID-PBC gains for {self.robot_name!r} at q* = " + np.array2string(
            self.controller.q_star, precision=4, separator=", "
        )

    def _lines(self) -> list[str]:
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
            "  nominal run  from rest at q0 = "
            + np.array2string(self.nominal.q0, precision=3, separator=", ")
            + f": {self.nominal.status}, peak |tau| = "
            + np.array2string(self.nominal.peak_torque, precision=4, separator=", "),
            f"  search       objective {self.objective!r} = {self.value:.4g}; "
            f"{self.evaluations} evaluations in {self.wall_time:.2f} s",
        ]
        return lines + [f"  note         {x}" for x in self.notes]

    def _repr_items(self) -> list[str]:
        return [
            repr(self.robot_name),
            _gains_repr(self.gains),
            f"decay_rate={self.decay_rate:.4g}",
        ]

    def _content(self) -> dict[str, object]:
        g = self.gains
        return {
            **evidence(self.samples, self.seed, self.domain),
            "q_star": self.controller.q_star,
            "gains": {k: getattr(g, k) for k in ("ke", "ka", "ku", "KP", "KI", "KD")},
            "decay_rate": self.decay_rate,
            "poles": {"real": self.poles.real, "imag": self.poles.imag},
            "objective": self.objective,
            "value": self.value,
            "sign_pattern": self.sign_pattern,
            "lemma1": self.lemma1,
            "notes": self.notes,
            "gain_report": self.report,
            "region": self.region,
            "nominal_run": self.nominal,
            "evaluations": self.evaluations,
            "wall_time": self.wall_time,
        }


def _gains_repr(g: Gains) -> str:
    def fmt(x: ArrayLike) -> str:
        a = np.asarray(x, dtype=float)
        if a.ndim == 0:
            return f"{float(a):.4g}"
        if np.allclose(a, np.diag(np.diag(a))):
            return "diag(" + ", ".join(f"{v:.4g}" for v in np.diag(a)) + ")"
        return np.array2string(a, precision=4)

    return (
        f"ke={fmt(g.ke)}, ka={fmt(g.ka)}, ku={fmt(g.ku)}, KP={fmt(g.KP)}, "
        f"KI={fmt(g.KI)}, KD={fmt(g.KD)}"
    )


def gains_text(gains: Gains) -> str:
    """``ke=..,ka=..,ku=..,KP=..,KI=..,KD=..``, the ``--gains`` syntax of ``pidpbc
    simulate``, with every digit kept (the line reproduces the gains exactly).

    Raises:
        ConfigurationError: a matrix gain (the CLI syntax takes scalars only).
    """
    parts = []
    for name in ("ke", "ka", "ku", "KP", "KI", "KD"):
        a = np.asarray(getattr(gains, name), dtype=float)
        if a.ndim != 0:
            d = np.diag(a)
            if not (np.allclose(a, np.diag(d), rtol=0, atol=0) and np.all(d == d[0])):
                raise ConfigurationError(
                    f"gain {name} is a matrix; the --gains syntax takes scalars only"
                )
            a = d[0]
        parts.append(f"{name}={float(a)!r}")
    return ",".join(parts)


# ---------------------------------------------------------------------------- the search
#: Objective value of an infeasible candidate (plus its violation): above any feasible one.
_INFEASIBLE = 1e6


@dataclass(frozen=True)
class _Problem:
    """Everything the objective needs, fixed before the search."""

    robot: Robot
    q_star: np.ndarray
    cancel: bool
    report: AssumptionReport
    bank: _Bank
    boundary: _Bank
    VN_star: np.ndarray
    Hu_star: np.ndarray  # Hessian of V_u at q_u*, (s, s)
    X_star: np.ndarray  # m_aa^-1 m_au(q_u*), (m, s)
    P1_star: np.ndarray  # m_aa^-1, (m, m)
    P2_star: np.ndarray  # X mus^-1 X^T at q*, (m, m)
    det_margin: float
    diagonal: bool
    objective: str
    bank_box: tuple[np.ndarray, np.ndarray]  # the domain of the samples
    samples: int
    seed: int


def _problem(
    robot: Robot,
    q_star: np.ndarray,
    cancel: bool,
    report: AssumptionReport,
    box: tuple[np.ndarray, np.ndarray],
    samples: int,
    seed: int,
    det_margin: float,
    diagonal: bool,
    objective: str,
) -> _Problem:
    lo, hi = box
    n, s = robot.n, robot.s
    # the same samples as PIDPBC.check_gains(samples, box, seed)
    qs = np.random.default_rng(seed).uniform(lo, hi, size=(samples, n))
    qb, _ = _boundary_samples(np.random.default_rng([seed, 1]), lo, hi, max(4 * n, samples // 4))
    star = _Bank(robot, q_star[None, :])
    return _Problem(
        robot,
        q_star,
        cancel,
        report,
        _Bank(robot, qs),
        _Bank(robot, qb),
        robot.coupling_potential(q_star[:s]),
        robot.potential_hessian(q_star)[:s, :s],
        star.X[0],
        star.P1[0],
        star.P2[0],
        det_margin,
        diagonal,
        objective,
        box,
        samples,
        seed,
    )


def _unpack(x: np.ndarray, ka: float, sku: float, m: int, diagonal: bool) -> Gains:
    """Gains (k_e = 1, k_a = +-1) from the log10-magnitudes x = (|k_u|, K_P, K_I, K_D)."""
    from ..controller import Gains

    k = m if diagonal else 1

    def mat(v: np.ndarray) -> GainValue:
        return np.diag(10.0**v) if diagonal else float(10.0 ** v[0])

    return Gains(
        ke=1.0,
        ka=ka,
        ku=float(sku * 10.0 ** x[0]),
        KP=mat(x[1 : 1 + k]),
        KI=mat(x[1 + k : 1 + 2 * k]),
        KD=mat(x[1 + 2 * k : 1 + 3 * k]),
    )


#: The tuner's constraints: name -> (margin, worst sample or None); each margin must be >= 0.
_Margins = dict[str, tuple[float, np.ndarray | None]]


def _margins(p: _Problem, g: Gains) -> dict[str, tuple[float, np.ndarray | None]]:
    """The tuner's constraints for gains g as (margin, worst sample): each margin must be
    >= 0. A5: min det K(q_u)/det K(q_u*) - det_margin; A7: min eig(M_d)/max eig(M_d) -
    TUNE_MD_FLOOR on the samples, and the same for the Hessian of V_d at q*."""
    m, s = p.robot.m, p.robot.s
    _, KI, KD = g.matrices(m)
    d_star = float(np.linalg.det(g.ke * np.eye(m) + KD @ (g.ka * p.P1_star + g.ku * p.P2_star)))
    J = np.hstack([(g.ka - g.ku) * p.X_star, g.ka * np.eye(m)])
    H = J.T @ KI @ J
    H[:s, :s] += g.ke * g.ku * p.Hu_star
    w = np.linalg.eigvalsh(H)
    out: dict[str, tuple[float, np.ndarray | None]] = {
        "hessian": (float(w[0] / max(abs(w[-1]), 1e-300) - TUNE_HESSIAN_FLOOR), p.q_star),
    }
    if not abs(d_star) > 1e-9 * abs(g.ke) ** m:
        out["A5"] = (-1.0, p.q_star)
        return out
    dets = p.bank.gain_det(g.ke, g.ka, g.ku, KD) / d_star
    md = p.bank.inertia_ratio(g.ke, g.ka, g.ku, KD)
    i, j = int(np.argmin(dets)), int(np.argmin(md))
    out["A5"] = (float(dets[i] - p.det_margin), p.bank.qs[i])
    out["A7"] = (float(md[j] - TUNE_MD_FLOOR), p.bank.qs[j])
    return out


def _violation(margins: Mapping[str, tuple[float, np.ndarray | None]]) -> float:
    return float(sum(max(0.0, -v) for v, _ in margins.values()))


def decay_rate(ctrl: PIDPBC) -> tuple[float, np.ndarray]:
    """(-max Re lambda, poles) of the PID-PBC linearised at (q*, 0, z1*): ``ctrl.poles()``."""
    poles = np.asarray(ctrl.poles())
    return float(-poles.real.max()), poles


def _region_fraction(p: _Problem, g: Gains) -> float:
    """Fraction of the samples at rest below the smallest V_d on the domain's boundary (the
    region's level once A5 and A7 hold on the samples; connectivity is not checked here)."""
    m, s = p.robot.m, p.robot.s
    _, KI, _ = g.matrices(m)
    Vd = p.bank.potential(g.ke, g.ka, g.ku, KI, p.q_star[s:], p.VN_star)
    Vb = p.boundary.potential(g.ke, g.ka, g.ku, KI, p.q_star[s:], p.VN_star)
    return float(np.mean(Vd < Vb.min()))


class _Objective:
    """The function the optimiser minimises: -objective for feasible candidates, a value
    above :data:`_INFEASIBLE` growing with the violation of the constraints for the rest."""

    def __init__(self, p: _Problem, ka: float, sku: float) -> None:
        self.p, self.ka, self.sku = p, ka, sku
        self.evaluations = 0
        self.least: tuple[float, Gains, _Margins] | None = None  # least-violating
        self._cache: dict[bytes, float] = {}

    def gains(self, x: np.ndarray) -> Gains:
        return _unpack(
            np.asarray(x, dtype=float), self.ka, self.sku, self.p.robot.m, self.p.diagonal
        )

    def __call__(self, x: np.ndarray) -> float:
        key = np.asarray(x, dtype=float).tobytes()
        if key in self._cache:
            return self._cache[key]
        self.evaluations += 1
        _progress.advance()
        val = self._evaluate(np.asarray(x, dtype=float))
        self._cache[key] = val
        return val

    def _evaluate(self, x: np.ndarray) -> float:
        from ..controller import PIDPBC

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
        try:
            ctrl = PIDPBC(p.robot, g, p.q_star, p.cancel, _report=p.report)
            rate, _ = decay_rate(ctrl)
        except (PidPbcError, np.linalg.LinAlgError):
            return 2.0 * _INFEASIBLE
        if p.objective == "region":
            return -(_region_fraction(p, g) + 1e-3 * rate / (1.0 + abs(rate)))
        return -rate


def _search(
    obj: _Objective, dims: int, seed: int, maxiter: int, popsize: int
) -> tuple[np.ndarray, float]:
    """Seeded differential evolution on the log-magnitudes, then Nelder-Mead from its best."""
    from scipy.optimize import differential_evolution, minimize

    k = (dims - 1) // 3
    names = ["ku"] + ["KP"] * k + ["KI"] * k + ["KD"] * k
    bounds = [LOG_BOUNDS[k] for k in names]
    res = differential_evolution(
        obj,
        bounds,
        seed=seed,
        maxiter=maxiter,
        popsize=popsize,
        tol=1e-8,
        polish=False,
        init="latinhypercube",
        updating="immediate",
    )
    x, f = np.asarray(res.x), float(res.fun)
    if f < _INFEASIBLE:
        nm = minimize(
            obj,
            x,
            method="Nelder-Mead",
            bounds=bounds,
            options={"maxfev": 30 * len(x), "xatol": 1e-4, "fatol": 1e-7},
        )
        if float(nm.fun) < f:
            x, f = np.asarray(nm.x), float(nm.fun)
    return x, f


# ---------------------------------------------------------------------------- structure
def _sign_of_keku(robot: Robot, q_star: np.ndarray) -> float:
    """sign(k_e k_u) that A7 asks for, from the Hessian of V_u at q_u* (module docstring).

    Raises:
        GainError: V_u flat along a direction at q_u*, or a saddle: no gains satisfy A7.
    """
    from ..assumptions import energy_scale

    s = robot.s
    Hu = robot.potential_hessian(q_star)[:s, :s]
    lam, vec = np.linalg.eigh(0.5 * (Hu + Hu.T))
    scale = max(float(np.abs(lam).max()), energy_scale(robot), 1e-300)
    names = robot.coordinate_names[:s]

    def direction(k: int) -> str:
        return (
            "(" + ", ".join(f"{c}: {v:+.3g}" for c, v in zip(names, vec[:, k], strict=True)) + ")"
        )

    flat = np.abs(lam) <= 1e-8 * scale
    if np.any(flat):
        k = int(np.flatnonzero(flat)[0])
        raise GainError(
            f"A7 cannot hold at q* for any gains: V_u is flat at q_u* along the direction "
            f"{direction(k)} (eigenvalue {lam[k]:.3g} of its Hessian), so along the null space "
            "of J = [(ka - ku) m_aa^-1 m_au, ka I] the Hessian of V_d at q*, ke ku "
            "Hess V_u(q_u*), is singular whatever the gains: V_d has no strict minimum there "
            "(add a spring on that joint, or pick another q*)"
        )
    if lam[0] < 0 < lam[-1]:
        raise GainError(
            "A7 cannot hold at q* for any gains: V_u has a saddle at q_u* (Hessian eigenvalues "
            f"{lam[0]:.3g} along {direction(0)} and {lam[-1]:.3g} along {direction(s - 1)}), "
            "so ke ku Hess V_u(q_u*) is indefinite for either sign of ke ku and V_d cannot have "
            "a minimum at q*"
        )
    return 1.0 if lam[0] > 0 else -1.0


def _patterns(
    sigma: float, lemma1: bool | Literal["auto"]
) -> tuple[list[tuple[float, float]], bool, list[str]]:
    """Sign patterns (k_a, sign k_u) to search with k_e = 1, whether Lemma 1 holds on them,
    and notes."""
    notes: list[str] = []
    if sigma > 0:
        if lemma1 is False:
            return [(1.0, 1.0), (-1.0, 1.0)], False, notes
        return [(1.0, 1.0)], True, notes
    why = (
        "V_u has a maximum at q_u* (e.g. an upright pendulum): A7 needs ke ku < 0, so "
        "sign(ke) = sign(ka) = sign(ku) (Lemma 1, eq. (18) [sigcon]) cannot hold with it (remark "
        "R2 of the paper); the passivity argument of Sec. 3 is given up, Prop. 3's "
        "Lyapunov argument is kept"
    )
    if lemma1 is True:
        raise GainError(f"Lemma 1's sign condition and A7 cannot both hold: {why}")
    notes.append(why)
    return [(1.0, -1.0), (-1.0, -1.0)], False, notes


def _infeasible(
    objs: list[_Objective], box: tuple[np.ndarray, np.ndarray], robot: Robot, det_margin: float
) -> GainError:
    """The GainError for a search that found no gains meeting the conditions."""
    least = min((o.least for o in objs if o.least is not None), key=lambda t: t[0], default=None)
    where = domain_text(robot.coordinate_names, box)
    if least is None:
        return GainError(f"no gains could be evaluated on the domain {where}")
    _, g, marg = least
    name, (val, q) = min(marg.items(), key=lambda kv: kv[1][0])
    at = (
        ""
        if q is None
        else " at q = " + np.array2string(np.asarray(q), precision=4, separator=", ")
    )
    what = {
        "A5": f"det K(q_u)/det K(q_u*) >= {det_margin:g} (well-posedness with a margin): the "
        f"best gains found still reach {val + det_margin:.3g}{at}, so K(q_u) becomes "
        "singular inside the domain",
        "A7": f"M_d(q_u) > 0: the best gains found still reach min eig/max eig "
        f"{val + TUNE_MD_FLOOR:.3g}{at}",
        "hessian": "an isolated minimum of V_d at q* (its Hessian stays indefinite)",
        "distinct": "ka != ku",
    }[name]
    return GainError(
        f"no gains meet A5 and A7 on the domain {where}: the condition that fails is "
        f"{'A7' if name == 'hessian' else name}, {what} (least violating gains: "
        f"{_gains_repr(g)}); narrow the domain around q*, e.g. where the coupling m_au(q_u) "
        "keeps its rank"
    )


def _rounded(p: _Problem, g: Gains) -> Gains:
    """g with every gain rounded to 4 significant digits if that still meets the
    constraints, else to 6, else g itself."""
    for digits in (4, 6):

        def r(x: GainValue, d: int = digits) -> GainValue:
            a = np.asarray(x, dtype=float)
            out = np.vectorize(lambda v: float(f"{v:.{d}g}"))(a)
            return float(out) if a.ndim == 0 else out

        try:
            h = g.replace(**{k: r(getattr(g, k)) for k in ("ke", "ka", "ku", "KP", "KI", "KD")})
        except GainError:
            continue
        if _violation(_margins(p, h)) == 0.0:
            return h
    return g


# ---------------------------------------------------------------------------- entry point
def _weights(objective: object) -> dict[str, float] | None:
    """The weights of a mixed objective (a mapping), or None for "decay" / "region"."""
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
        try:
            out[key] = float(w)
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(f"objective weight {key!r} = {w!r} is not a number") from exc
        if not (np.isfinite(out[key]) and out[key] >= 0.0):
            raise ConfigurationError(f"objective weight {key!r} must be >= 0, got {w!r}")
    if not any(out.values()):
        raise ConfigurationError(f"objective weights must not all be 0, got {objective!r}")
    return out


def _check_options(
    objective: object, lemma1: object, det_margin: object, maxiter: object, popsize: object
) -> None:
    _weights(objective)
    if (
        lemma1 not in ("auto", True, False)
        or isinstance(lemma1, (int, float))
        and not isinstance(lemma1, bool)
    ):
        raise ConfigurationError(f"lemma1 must be 'auto', True or False, got {lemma1!r}")
    if isinstance(det_margin, bool) or not (
        isinstance(det_margin, (int, float)) and 0.0 < det_margin < 1.0
    ):
        raise ConfigurationError(f"det_margin must be a number in (0, 1), got {det_margin!r}")
    for name, val, lo in (("maxiter", maxiter, 1), ("popsize", popsize, 4)):
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < lo:
            raise ConfigurationError(f"{name} must be an integer >= {lo}, got {val!r}")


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
) -> TuningResult:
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
    domain's boundary (the certified region's share of the domain; ties broken by the decay
    rate); a mapping of weights such as ``{"decay": 1, "torque": 0.5}`` over ``"decay"``,
    ``"region"`` and ``"torque"``: after the decay search, ``mix_evaluations`` Nelder-Mead
    evaluations from its optimum maximise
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

    Args:
        robot: a :class:`~pidpbc_pin.Robot` in the class.
        q_star: the equilibrium (n,), assignable (eq. (25) [nabvu1]), or ``"nearest"``
            (the assignable equilibrium nearest to ``q_star_guess``, as in
            :class:`~pidpbc_pin.PIDPBC`).
        domain: configuration box where the conditions must hold (as for
            :func:`~pidpbc_pin.check_assumptions`; ``None``: the robot's default domain).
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

    Returns:
        A :class:`TuningResult`: gains, controller, decay rate, GainReport, certified region,
        nominal-run peak torque, summary.

    Raises:
        NotInClassError: the robot is outside the class (or A8 fails without cancellation).
        EquilibriumError: q* is not assignable.
        GainError: no gains can meet the conditions; the message names the condition and
            why (V_u flat or a saddle at q_u*; K(q_u) singular or M_d indefinite somewhere in
            the domain for every gain tried: narrow the domain).
        ConfigurationError: bad arguments.
    """
    from ..assumptions import check_assumptions
    from ..controller import PIDPBC, Gains
    from ..robot import Robot

    t0 = time.perf_counter()
    if not isinstance(robot, Robot):
        raise ConfigurationError(f"robot must be a pidpbc_pin.Robot, got {type(robot).__name__}")
    samples, seed = validation.samples(samples), validation.seed(seed)
    _check_options(objective, lemma1, det_margin, maxiter, popsize)
    if (
        isinstance(mix_evaluations, bool)
        or not isinstance(mix_evaluations, (int, np.integer))
        or mix_evaluations < 1
    ):
        raise ConfigurationError(
            f"mix_evaluations must be a positive integer, got {mix_evaluations!r}"
        )
    weights = _weights(objective)
    report = check_assumptions(robot, samples=64, seed=0)
    report.raise_if_not_in_class()
    probe = PIDPBC(
        robot,
        Gains(ke=1.0, ka=1.0, ku=2.0),
        q_star,
        cancel_potential,
        q_star_guess=q_star_guess,
        _report=report,
    )
    q_eq = probe.q_star
    box = validation.domain(robot, domain)
    if np.any(q_eq < box[0]) or np.any(q_eq > box[1]):
        raise ConfigurationError(
            "the domain must contain q* = "
            + np.array2string(q_eq, precision=4, separator=", ")
            + "; it is "
            + domain_text(robot.coordinate_names, box)
        )
    patterns, holds1, notes = _patterns(_sign_of_keku(robot, q_eq), lemma1)
    p = _problem(
        robot,
        q_eq,
        bool(cancel_potential),
        report,
        box,
        samples,
        seed,
        float(det_margin),
        bool(diagonal) and robot.m > 1,
        "decay" if weights else str(objective),
    )
    dims = 1 + 3 * (robot.m if p.diagonal else 1)
    best: tuple[float, _Objective, np.ndarray] | None = None
    objs = []
    for ka, sku in patterns:
        obj = _Objective(p, ka, sku)
        objs.append(obj)
        x, f = _search(obj, dims, seed, int(maxiter), int(popsize))
        if f < _INFEASIBLE and (best is None or f < best[0]):
            best = (f, obj, x)
    if best is None:
        raise _infeasible(objs, box, robot, float(det_margin))
    gains, mixed = best[1].gains(best[2]), None
    if weights:
        mix = _Mix(best[1], weights, int(mix_evaluations))
        gains = mix.run(best[2])
        mixed = (_mix_label(weights), mix)
    evaluations = sum(o.evaluations for o in objs) + (mixed[1].evaluations if mixed else 0)
    return _result(p, _rounded(p, gains), holds1, notes, mixed, region_samples, evaluations, t0)


def _result(
    p: _Problem,
    gains: Gains,
    holds1: bool,
    notes: list[str],
    mixed: tuple[str, _Mix] | None,
    region_samples: int,
    evaluations: int,
    t0: float,
) -> TuningResult:
    """The TuningResult for the final gains: controller, poles, GainReport, region, run."""
    from ..controller import PIDPBC
    from .region import region_of_attraction

    robot, box = p.robot, p.bank_box
    ctrl = PIDPBC(robot, gains, p.q_star, p.cancel, _report=p.report)
    rate, poles = decay_rate(ctrl)
    region = region_of_attraction(
        ctrl, box, samples=region_samples, seed=p.seed, det_margin=p.det_margin
    )
    nominal = nominal_run(ctrl, domain=box)
    if mixed is not None:
        label, mix = mixed
        value = mix.value(rate, _region_fraction(p, gains), float(nominal.peak_torque.max()))
    else:
        label = p.objective
        value = rate if p.objective == "decay" else _region_fraction(p, gains)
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
    )


def _mix_label(weights: Mapping[str, float]) -> str:
    return "mix(" + ", ".join(f"{k}={w:g}" for k, w in weights.items()) + ")"


class _Mix:
    """Second stage of a mixed objective: Nelder-Mead from the decay optimum x0 on

    .. math::

        J = w_d \frac{\text{decay}}{\text{decay}_0} + w_r\\, \text{fraction}
            - w_t \frac{\\max|\tau|}{\\max|\tau|_0},

    the decay rate and the nominal run's peak torque normalised by their values at x0, the
    region fraction as in ``objective="region"``; candidates that break a constraint or
    whose nominal run fails are rejected."""

    def __init__(self, obj: _Objective, weights: Mapping[str, float], budget: int) -> None:
        self.obj, self.w, self.budget = obj, dict(weights), budget
        self.evaluations = 0
        self.ref: tuple[float, float] | None = None

    def value(self, rate: float, fraction: float, peak: float) -> float:
        assert self.ref is not None
        rate0, peak0 = self.ref
        return (
            self.w.get("decay", 0.0) * rate / rate0
            + self.w.get("region", 0.0) * fraction
            - self.w.get("torque", 0.0) * peak / peak0
        )

    def _terms(self, x: np.ndarray) -> tuple[float, float, float] | None:
        from ..controller import PIDPBC

        p = self.obj.p
        self.evaluations += 1
        _progress.advance()
        try:
            g = self.obj.gains(x)
            if _violation(_margins(p, g)) > 0.0:
                return None
            ctrl = PIDPBC(p.robot, g, p.q_star, p.cancel, _report=p.report)
            rate, _ = decay_rate(ctrl)
            run = nominal_run(ctrl, domain=p.bank_box)
        except (PidPbcError, np.linalg.LinAlgError):
            return None
        if run.status != "success" or not rate > 0.0:
            return None
        return rate, _region_fraction(p, g), float(run.peak_torque.max())

    def run(self, x0: np.ndarray) -> Gains:
        from scipy.optimize import minimize

        start = self._terms(x0)
        if start is None:  # the decay optimum's own nominal run failed: keep it
            self.ref = (1.0, 1.0)
            return self.obj.gains(x0)
        self.ref = (start[0], start[2])

        def f(x: np.ndarray) -> float:
            t = self._terms(np.asarray(x, dtype=float))
            return _INFEASIBLE if t is None else -self.value(*t)

        k = (len(x0) - 1) // 3
        names = ["ku"] + ["KP"] * k + ["KI"] * k + ["KD"] * k
        res = minimize(
            f,
            x0,
            method="Nelder-Mead",
            bounds=[LOG_BOUNDS[n] for n in names],
            options={"maxfev": self.budget, "xatol": 1e-4, "fatol": 1e-6},
        )
        best = np.asarray(res.x) if float(res.fun) < -self.value(*start) else x0
        return self.obj.gains(best)
