"""``check_idapbc``: whether the IDA-PBC of this room applies, and which condition fails.

The conditions (:mod:`pidpbc_pin.ida.design`, in this order): ``degree one``, ``M on one
coordinate``, ``potential on q_r``, ``equilibrium``, ``ODE solvable``, ``M_d > 0``,
``V_d minimum``. The first three are the setting (Acosta, Ortega, Astolfi, Mahindrakar 2005:
underactuation degree one, M(q_r), and the closed solution of the potential PDE used here),
the last four the design at q* with the given (or default) M_d*. A failed structural
condition ends the check: the later ones are undefined and absent from the report.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .. import validation
from ..errors import ConfigurationError, IdaPbcError, PidPbcError
from ..protocols import SeedLike
from ..reports import AssumptionResult, CheckReport
from ..robot import Robot
from .design import DESCRIPTIONS, check_inertia, design

__all__ = ["IdaReport", "check_idapbc"]


@dataclass(frozen=True, repr=False)
class IdaReport(CheckReport):
    """The results of :func:`check_idapbc` for one robot.

    Besides the fields of :class:`~pidpbc_pin.reports.CheckReport` (``results``, ``samples``,
    ``seed``, ``domain``, ``robot_name``, ``coordinate_names``):

    Attributes:
        q_star: the equilibrium the design was checked at (n,).
        q_r: the coordinate the matching ODEs run along (its joint name), or ``None`` when
            the check stopped before finding it.
        interval: the interval of q_r [rad] or [m] the ODEs were solved on (``None`` when
            not reached).
    """

    _css = "pidpbc-idapbc"
    _what = "condition"

    q_star: np.ndarray | None = None
    q_r: str | None = None
    interval: tuple[float, float] | None = None

    @property
    def holds(self) -> bool:
        """Every condition was checked and holds: ``pp.IDAPBC(robot, q_star)`` exists."""
        return len(self.results) == len(DESCRIPTIONS) and all(r.holds for r in self.results)

    def _failure(self, r: AssumptionResult) -> PidPbcError:
        return IdaPbcError(r.name, r.message)

    def _title(self) -> str:
        return (
            f"IDA-PBC conditions (Acosta et al. 2005, underactuation degree one) for robot "
            f"{self.robot_name!r}; q = ({', '.join(self.coordinate_names)})"
        )

    def _verdict(self) -> tuple[str, bool, str]:
        ok = self.holds
        bad = [r.name for r in self.results if not r.holds]
        if ok:
            line = f"IDA-PBC applies: yes (q_r = {self.q_r})."
        elif bad:
            line = f"IDA-PBC applies: no (fails {', '.join(bad)})."
        else:  # pragma: no cover - a report always holds a result
            line = "IDA-PBC applies: no."
        return "holds", ok, line

    def _extra_dict(self) -> dict[str, object]:
        return {
            "q_star": None if self.q_star is None else [float(x) for x in self.q_star],
            "q_r": self.q_r,
            "interval": None if self.interval is None else list(self.interval),
        }


def check_idapbc(
    robot: Robot,
    q_star: ArrayLike | None = None,
    inertia: ArrayLike | None = None,
    domain: tuple[float, float] | None = None,
    samples: int = 64,
    seed: SeedLike = 0,
) -> IdaReport:
    """Check the conditions of :class:`~pidpbc_pin.IDAPBC` for ``robot`` at ``q_star``.

    Args:
        robot: the :class:`~pidpbc_pin.Robot`.
        q_star: the equilibrium (n,); default the zero configuration.
        inertia: M_d(q_r*) (n, n); default the IDAPBC's.
        domain: the interval of q_r to require; default the largest valid one about q_r*
            (reported as ``interval``).
        samples, seed: the seeded samples (of the robot's default domain) of the
            structural checks.

    Returns:
        An :class:`IdaReport`: ``.holds``, ``report["M_d > 0"].residual``, ``.worst_q``,
        ``print(report)``.

    >>> import pidpbc_pin as pp
    >>> pp.check_idapbc(pp.load_model("spherical_pendulum_puck")).failed()[0].name
    'degree one'
    """
    if not isinstance(robot, Robot):
        raise ConfigurationError(
            f"check_idapbc expects a pidpbc_pin.Robot, got {type(robot).__name__}"
        )
    samples, seed = validation.samples(samples), validation.seed(seed)
    q = np.zeros(robot.n) if q_star is None else np.array(robot.check_vector(q_star), float)
    Md = None if inertia is None else check_inertia(inertia, robot.n)
    try:
        d = design(robot, q, Md, domain, samples, seed)
    except IdaPbcError as exc:  # the default M_d does not exist: report that condition
        results: tuple[AssumptionResult, ...] = (
            AssumptionResult(
                exc.condition,
                DESCRIPTIONS.get(exc.condition, exc.condition),
                False,
                np.nan,
                0.0,
                None,
                exc.reason,
            ),
        )
        return _report(robot, q, results, samples, seed, None, None)
    checked = tuple(d.conditions)
    q_r = robot.coordinate_names[d.r] if len(d.conditions) > 2 else None
    return _report(robot, q, checked, samples, seed, q_r, d.interval)


def _report(
    robot: Robot,
    q: np.ndarray,
    results: tuple[AssumptionResult, ...],
    samples: int,
    seed: int,
    q_r: str | None,
    interval: tuple[float, float] | None,
) -> IdaReport:
    if not results:  # pragma: no cover - design always checks degree one
        raise ConfigurationError("no condition checked")
    lo, hi = robot.default_domain()
    q.setflags(write=False)
    return IdaReport(
        results=results,
        samples=int(samples),
        seed=int(seed),
        domain=(np.array(lo, float), np.array(hi, float)),
        robot_name=robot.name,
        coordinate_names=tuple(robot.coordinate_names),
        q_star=q,
        q_r=q_r,
        interval=interval,
    )
