"""``tune_gains(..., method="idapbc")``: the free parameters of an IDA-PBC, searched.

The design of :class:`~pidpbc_pin.IDAPBC` has three free parameters once the family of
:func:`~pidpbc_pin.ida.matching.default_inertia` is fixed: the scale κ of M_d*'s first
column (:math:`c_1 = \\kappa\\, m_{11}(q^\\star)`), the potential gain
:math:`P = \\rho\\,|V_p''(q_r^\\star)|\\, I_{n-1}` and the damping
:math:`K_v = \\nu\\, \\lambda_{max}(M_d^\\star) (|\\partial_r\\partial_1 V| / m_{11})^{1/2} I_m`
(the scalings of :func:`~pidpbc_pin.ida.matching.default_design`). The search:

1. **objective** ``"decay"``: a seeded ``scipy.optimize.differential_evolution`` over
   :math:`(\\log_{10}\\kappa, \\log_{10}\\rho, \\log_{10}\\nu)` in :data:`LOG_BOUNDS`
   maximising :math:`-\\max\\mathrm{Re}\\,\\lambda` of the closed-form linearisation
   (:func:`~pidpbc_pin.ida.matching.linear_closed_loop`). ``"region"``: the same search of
   (ρ, ν) at each κ of :data:`KAPPAS` (a small κ decays fast but narrows the interval where
   the design holds, and with it the region), each design scored by its decay rate x the
   share of the domain's samples, at rest, in its certified region. Each design found, and
   the untuned default (so the result never scores below it), is built as an
   :class:`~pidpbc_pin.IDAPBC` (which checks every condition of the design on its
   interval), its certified region computed (:func:`region_of_attraction`) and its decay
   rate read off :meth:`IDAPBC.poles <pidpbc_pin.IDAPBC.poles>`; the best score is kept;
2. **torque limits**: when the limit binds (the region's level is set by a sampled state
   whose torque reaches it), P and K_v are scaled down together by each factor of
   :data:`TORQUE_SCALES`, and the design maximising decay rate x the share of the domain's
   samples, at rest, in the torque-limited region is kept (the PID-PBC tuner's criterion).

Deterministic for a given seed. The region's evidence is on samples, as
:func:`region_of_attraction` says.

**Cost** (bundled cart-pole, inclined cart-pendulum, inertia-wheel pendulum; 256 region
samples, 2 shared cores): ``"decay"`` 2.5-3 s (one search, two designs built and certified),
``"region"`` 5-6 s (five searches, six designs); a binding torque limit adds up to six more
designs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .. import validation
from .._lazy import LazyModule
from ..errors import ConfigurationError, IdaPbcError
from ..ida import IDAPBC, IdaReport, check_idapbc
from ..ida.matching import default_inertia, linear_closed_loop
from ..reports import Result, domain_text, evidence
from ..robot import Robot
from ._types import DomainLike, fields_of
from .region import RegionEstimate, TorqueLimitsLike, region_of_attraction, torque_limit

#: scipy.optimize, imported by the first search (the analysis layer loads without it)
optimize = LazyModule("scipy.optimize")

__all__ = ["KAPPAS", "LOG_BOUNDS", "OBJECTIVES", "TORQUE_SCALES", "IdaTuningResult", "tune_idapbc"]

#: Bounds of (log10 κ, log10 ρ, log10 ν) of the search (module docstring).
LOG_BOUNDS = ((-2.0, 0.0), (-2.0, 1.0), (-3.0, 3.0))
#: The objectives: the decay rate alone (default), or ``"region"``: the decay rate x the share
#: of the domain's samples, at rest, in the certified region.
OBJECTIVES = ("decay", "region")
#: The scales κ of the ``"region"`` search (one search of (ρ, ν) each).
KAPPAS = tuple(float(k) for k in np.logspace(-2.0, 0.0, 5))
#: Factors on P and K_v tried when a torque limit binds.
TORQUE_SCALES = (1.0, 0.5, 0.25, 0.1, 0.05, 0.02, 0.01)


@dataclass(frozen=True, repr=False)
class IdaTuningResult(Result):
    """Result of ``tune_gains(robot, q_star, method="idapbc")``.

    Attributes:
        controller: the tuned :class:`~pidpbc_pin.IDAPBC`.
        decay_rate: :math:`-\\max\\mathrm{Re}\\,\\lambda` over ``controller.poles()`` [1/s].
        poles: those poles [1/s].
        default_decay_rate: the same for the untuned ``IDAPBC(robot, q_star)`` [1/s].
        report: :func:`~pidpbc_pin.check_idapbc` with the tuned M_d* (an IdaReport).
        region: the certified region (:func:`region_of_attraction`, the torque limit's).
        objective: what was maximised; value: its value.
        kappa, rho, nu: the scales of M_d*'s first column, P and K_v (module docstring).
        samples, seed: of the region's evidence; evaluations: closed-form evaluations.
        notes: remarks (a binding torque limit, the default kept).
        wall_time: tuning time [s].
        torque_limit: the bound (m,) honoured [N]/[N m] or ``None``; peak_torque: the
            region's peak |tau| (m,) [N]/[N m].
    """

    _css = "pidpbc-tuning"

    controller: IDAPBC
    decay_rate: float
    poles: np.ndarray
    default_decay_rate: float
    report: IdaReport
    region: RegionEstimate
    objective: str
    value: float
    kappa: float
    rho: float
    nu: float
    samples: int
    seed: int
    notes: tuple[str, ...]
    evaluations: int
    wall_time: float
    torque_limit: np.ndarray | None = None
    peak_torque: np.ndarray | None = None

    # the shared keys of to_dict (the robot's name and coordinate order), read off the
    # controller; undocumented here so that the API pages keep TuningResult's as the targets
    def _robot_name(self) -> str:
        return str(self.controller.robot.name)

    def _coordinate_names(self) -> tuple[str, ...]:
        return tuple(self.controller.robot.coordinate_names)

    @property
    def domain(self) -> tuple[np.ndarray, np.ndarray]:
        """The region's box (q_r cut to the design's interval)."""
        return self.region.domain

    def _title(self) -> str:
        return f"Tuned IDA-PBC for {self._robot_name()!r} at q* = " + np.array2string(
            self.controller.q_star, precision=4, separator=", "
        )

    def _lines(self) -> list[str]:
        c = self.controller
        return [
            f"  M_d*         kappa = {self.kappa:.4g} (first column scale), "
            f"M_d* = {np.array2string(c.inertia, precision=4, separator=', ')}",
            f"  P, K_v       {np.array2string(c.potential_gain, precision=4, separator=', ')}, "
            f"{np.array2string(c.K_v, precision=4, separator=', ')}",
            f"  decay rate   {self.decay_rate:.4g} 1/s (-max Re of the closed-loop poles; "
            f"untuned default {self.default_decay_rate:.4g} 1/s)",
            f"  conditions   {'hold' if self.report.holds else 'FAIL'} (check_idapbc), q_r = "
            f"{c.robot.coordinate_names[c.r]} in [{c.interval[0]:.4g}, {c.interval[1]:.4g}]",
            f"  region       level {self.region.level:.4g} of H_d, bound by "
            f"{self.region.binding}, {self.region.fraction:.1%} of the samples of "
            f"{domain_text(self._coordinate_names(), self.domain)}",
            f"  objective    {self.objective} = {self.value:.4g}; {self.evaluations} "
            f"evaluations, {self.wall_time:.1f} s",
            *(f"  note         {n}" for n in self.notes),
        ]

    def _repr_items(self) -> list[str]:
        return [repr(self._robot_name()), f"decay_rate={self.decay_rate:.4g}", "method='idapbc'"]

    def _content(self) -> dict[str, object]:
        c, reg = self.controller, self.region
        return {
            **evidence(self.samples, self.seed, self.domain),
            "method": "idapbc",
            "inertia": c.inertia,
            "potential_gain": c.potential_gain,
            "damping": c.K_v,
            **fields_of(self, "kappa", "rho", "nu", "decay_rate", "default_decay_rate"),
            "poles_real": self.poles.real,
            "poles_imag": self.poles.imag,
            "holds": self.report.holds,
            "interval": list(c.interval),
            **{f"region_{k}": getattr(reg, k) for k in ("level", "binding", "fraction")},
            **fields_of(self, "objective", "value"),
            "notes": list(self.notes),
            **fields_of(self, "evaluations", "wall_time", "torque_limit", "peak_torque"),
        }


class _Closed:
    """The closed-form decay rate of a design (κ, ρ, ν) at q*."""

    def __init__(self, robot: Robot, q_star: np.ndarray, r: int) -> None:
        self.robot, self.q_star, self.r = robot, q_star, r
        self.M = robot.mass_matrix(q_star)
        self.h = float(robot.potential_hessian(q_star)[0, r])
        self.rate0 = float(np.sqrt(abs(self.h) / self.M[0, 0]))
        self.evaluations = 0

    def vpp(self, Md: np.ndarray) -> float:
        """V_p''(q_r*) of the design with M_d* = Md."""
        return float(self.h / np.linalg.solve(self.M, Md[:, 0])[self.r])

    def design(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M_d*, P, K_v) of x = (log10 κ, log10 ρ, log10 ν)."""
        kappa, rho, nu = 10.0 ** np.asarray(x, dtype=float)
        n, m = self.robot.n, self.robot.m
        Md = default_inertia(self.robot, self.q_star, self.r, float(kappa))
        P = rho * abs(self.vpp(Md)) * np.eye(n - 1)
        Kv = nu * float(np.linalg.eigvalsh(Md)[-1]) * self.rate0 * np.eye(m)
        return Md, P, Kv

    def scales(self, Md: np.ndarray, P: np.ndarray, Kv: np.ndarray) -> tuple[float, float, float]:
        """(κ, ρ, ν) of a design of this family (P, K_v read off their (1, 1) entries)."""
        scale = float(np.linalg.eigvalsh(Md)[-1]) * self.rate0
        kappa = float(Md[0, 0] / self.M[0, 0])
        return kappa, float(P[0, 0] / abs(self.vpp(Md))), float(Kv[0, 0] / scale)

    def cost(self, x: np.ndarray) -> float:
        """Minus the decay rate of the linearised loop of the design of x (inf if none)."""
        try:
            Md, P, Kv = self.design(x)
            self.evaluations += 1
            A = linear_closed_loop(self.M, Md, self.r, self.vpp(Md), P, Kv)
        except (IdaPbcError, np.linalg.LinAlgError):
            return np.inf
        return float(np.linalg.eigvals(A).real.max())


def _decay(ctrl: IDAPBC) -> tuple[float, np.ndarray]:
    poles = ctrl.poles()
    return -float(poles.real.max()), poles


def _searched(
    closed: _Closed, objective: str, seed: int, maxiter: int, popsize: int
) -> list[tuple[float, np.ndarray, np.ndarray, np.ndarray]]:
    """The designs (kappa, M_d*, P, K_v) that differential evolution finds over the log10
    scales of ``LOG_BOUNDS``: one free search for ``"decay"``, one per kappa of ``KAPPAS``
    (held fixed) for ``"region"``."""
    bounds = np.array(LOG_BOUNDS)
    designs = []
    for k in [None] if objective == "decay" else np.log10(KAPPAS):
        lead = [] if k is None else [k]  # the log10 kappa held fixed, if any
        free = bounds[len(lead) :]
        res = optimize.differential_evolution(
            lambda y, lead=lead: closed.cost(np.concatenate([lead, y])),
            free,
            seed=seed,
            maxiter=int(maxiter),
            popsize=int(popsize),
            init="latinhypercube",
            polish=True,
            tol=1e-8,
        )
        y = np.clip(np.asarray(res.x, dtype=float), free[:, 0], free[:, 1])
        Md, P, Kv = closed.design(np.concatenate([lead, y]))
        designs.append((float(Md[0, 0] / closed.M[0, 0]), Md, P, Kv))
    return designs


def tune_idapbc(
    robot: Robot,
    q_star: ArrayLike,
    domain: DomainLike = None,
    samples: int = 256,
    seed: int = 0,
    *,
    maxiter: int = 30,
    popsize: int = 8,
    torque_limits: TorqueLimitsLike = "urdf",
    objective: str = "decay",
) -> IdaTuningResult:
    """The IDA-PBC's (κ, ρ, ν) for the fastest decay (or decay x region) within its
    conditions (module docstring), honouring ``torque_limits`` as
    :func:`region_of_attraction` does.

    Args:
        robot: a :class:`~pidpbc_pin.Robot` where :func:`~pidpbc_pin.check_idapbc` holds.
        q_star: the equilibrium (n,).
        domain: the configuration box of the region (default: the robot's, centred on q*).
        samples, seed: the region's seeded samples; ``seed`` also seeds the search.
        maxiter, popsize: differential evolution's budget.
        torque_limits: ``"urdf"``, ``None`` or bounds b > 0 [N] or [N m].
        objective: ``"decay"`` or ``"region"`` (module docstring).

    Raises:
        ConfigurationError: an unknown objective.
        IdaPbcError: the IDA-PBC conditions fail at q* (the failing condition named).
    """
    t0 = time.perf_counter()
    samples, seed = validation.samples(samples), validation.seed(seed)
    if objective not in OBJECTIVES:
        raise ConfigurationError(f"objective must be one of {OBJECTIVES}, got {objective!r:.60}")
    q = np.array(robot.check_vector(q_star), dtype=float)
    bad = check_idapbc(robot, q).failed()
    if bad:
        raise IdaPbcError(bad[0].name, bad[0].message)
    default = IDAPBC(robot, q)
    closed = _Closed(robot, q, default.r)
    limit = torque_limit(robot, torque_limits)
    notes: list[str] = []
    Design = tuple[float, np.ndarray, np.ndarray, np.ndarray]
    Best = tuple[float, IDAPBC, RegionEstimate, float]

    def pick(what: str, weight: bool, designs: list[Design], top: Best | None = None) -> Best:
        """The best of ``top`` and the designs (x, M_d*, P, K_v) that build, by decay rate
        (x the share of the samples in the region with ``weight``): (score, IDAPBC,
        region, x)."""
        for x, Md, P, Kv in designs:
            try:
                c = IDAPBC(robot, q, Md, P, Kv)
            except IdaPbcError as exc:
                notes.append(f"{what} {x:.3g} fails {exc.condition}: left out")
                continue
            reg = region_of_attraction(c, domain, samples, seed, torque_limits=torque_limits)
            score = _decay(c)[0] * (reg.fraction if weight else 1.0)
            if top is None or score > top[0]:
                top = (score, c, reg, x)
        assert top is not None  # the default design builds (it is built above)
        return top

    designs = _searched(closed, objective, seed, maxiter, popsize)
    untuned = (default.inertia, default.potential_gain, default.K_v)
    designs.append((closed.scales(*untuned)[0], *untuned))
    value, ctrl, region, _ = pick("a searched design of kappa", objective == "region", designs)
    if np.array_equal(ctrl.K_v, default.K_v) and np.array_equal(ctrl.inertia, default.inertia):
        notes.append(f"the untuned default scores best on {objective}: kept")
    decay, poles = _decay(ctrl)
    if limit is not None and region.binding == "torque":
        scaled = [(f, ctrl.inertia, f * ctrl.potential_gain, f * ctrl.K_v) for f in TORQUE_SCALES]
        top = (decay * region.fraction, ctrl, region, 1.0)
        value, ctrl, region, f = pick("P and K_v scaled by", True, scaled[1:], top)
        decay, poles = _decay(ctrl)
        objective = "decay x torque-limited region"
        notes.append(
            f"the torque limit binds: P and K_v scaled by {f:g} (of {TORQUE_SCALES}) for the "
            "largest decay rate x share of the samples in the torque-limited region"
        )
    kappa, rho, nu = closed.scales(ctrl.inertia, ctrl.potential_gain, ctrl.K_v)
    return IdaTuningResult(
        controller=ctrl,
        decay_rate=decay,
        poles=poles,
        default_decay_rate=_decay(default)[0],
        report=check_idapbc(robot, q, ctrl.inertia),
        region=region,
        objective=objective,
        value=float(value),
        kappa=kappa,
        rho=rho,
        nu=nu,
        samples=samples,
        seed=seed,
        notes=tuple(notes),
        evaluations=closed.evaluations,
        wall_time=time.perf_counter() - t0,
        torque_limit=region.torque_limit,
        peak_torque=region.peak_torque,
    )
