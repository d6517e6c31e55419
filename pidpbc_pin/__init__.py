"""pidpbc_pin: PID passivity-based control of underactuated robots from any URDF.

Implements Romero, Donaire, Ortega (and Borja), *Global stabilisation of underactuated
mechanical systems via PID passivity-based control*, Automatica 2018, on Pinocchio:

>>> import pidpbc_pin as pp
>>> robot = pp.load_model("cart_pendulum_incline")
>>> robot.coordinate_names
('pendulum', 'cart')
>>> pp.check_assumptions(robot, samples=32, seed=0).in_class
True
"""

# ruff: noqa: F405
from __future__ import annotations

import logging
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _distribution_version
from typing import TYPE_CHECKING

from ._lazy import lazy_getattr

# every exception and warning class (errors.__all__); ruff cannot see through the star
# import that the names of __all__ below are defined (F405)
from .errors import *  # noqa: F403
from .robot import Robot, Spring

try:
    #: The installed distribution's version (``pyproject.toml``'s ``[project] version``), read
    #: from its metadata so that the two cannot disagree.
    __version__: str = _distribution_version("pidpbc_pin")
except PackageNotFoundError:  # pragma: no cover - a source tree imported without installing
    __version__ = "0+unknown"

# The library logs through the "pidpbc_pin" logger and its children (one per module) and
# never prints; it adds no handler beyond this one, which keeps records from reaching
# Python's last-resort handler when the application configures none (the logging HOWTO's
# advice for libraries). ``pidpbc -v``/``-q`` set the level.
logging.getLogger(__name__).addHandler(logging.NullHandler())

# Public names defined in submodules that are imported on first use, so that
# ``import pidpbc_pin`` stays cheap: it imports Pinocchio and NumPy, and never scipy's
# integrators, yourdfpy, Numba, meshcat or matplotlib (tests/test_package.py checks).
_LAZY = {
    name: module
    for module, names in {
        "assumptions": "AssumptionReport AssumptionResult check_assumptions",
        "reports": "Result",
        "models": "load_model bundled_models",
        "controller": "Gains GainReport PIDPBC",
        "discrete": "DiscretePIDPBC",
        "simulation": "Controller LimitReport Trajectory simulate Feedback Physics Solver",
        "analysis": (
            "LQR Linearization linearize ActuationTable RegionEstimate TuningResult "
            "find_actuations nominal_run region_of_attraction tune_gains BasinMap Comparison "
            "Scenarios basin_map compare Equilibrium EquilibriumTable equilibria "
            "nearest_equilibrium"
        ),
        "scenarios": "SEC_6_2 Scenario",
        "batch": "BatchResult RunSummary simulate_many",
        "ida": "IDAPBC IdaReport check_idapbc",
    }.items()
    for name in names.split()
}

# The lazy names as type checkers see them (run time: ``__getattr__`` below).
if TYPE_CHECKING:
    from .analysis import (
        LQR,
        ActuationTable,
        BasinMap,
        Comparison,
        Equilibrium,
        EquilibriumTable,
        Linearization,
        RegionEstimate,
        Scenarios,
        TuningResult,
        basin_map,
        find_actuations,
        nearest_equilibrium,
        nominal_run,
        region_of_attraction,
        tune_gains,
    )
    from .analysis.compare import compare
    from .analysis.equilibria import equilibria
    from .analysis.linearize import linearize
    from .assumptions import AssumptionReport, AssumptionResult, check_assumptions
    from .batch import BatchResult, RunSummary, simulate_many
    from .controller import PIDPBC, GainReport, Gains
    from .discrete import DiscretePIDPBC
    from .ida import IDAPBC, IdaReport, check_idapbc
    from .models import bundled_models, load_model
    from .reports import Result
    from .scenarios import SEC_6_2, Scenario
    from .simulation import (
        Controller,
        Feedback,
        LimitReport,
        Physics,
        Solver,
        Trajectory,
        simulate,
    )


__all__ = [  # sorted; the lazy names are checked against _LAZY by the tests
    "ActuationError",
    "ActuationTable",
    "AssumptionReport",
    "AssumptionResult",
    "BasinMap",
    "BatchError",
    "BatchInterrupted",
    "BatchResult",
    "Comparison",
    "ConfigurationError",
    "ControlUnavailable",
    "Controller",
    "DiscretePIDPBC",
    "Equilibrium",
    "EquilibriumError",
    "EquilibriumTable",
    "ExtraUnavailable",
    "Feedback",
    "FrameBudgetWarning",
    "GainError",
    "GainReport",
    "GainWarning",
    "Gains",
    "IDAPBC",
    "IdaPbcError",
    "IdaReport",
    "InertiaWarning",
    "JointLimitWarning",
    "LQR",
    "LimitReport",
    "Linearization",
    "MeshNotFoundWarning",
    "MeshRefusedWarning",
    "MeshWarning",
    "MeshcatUnavailable",
    "ModelParameterError",
    "NotInClassError",
    "NotSelfContained",
    "PIDPBC",
    "Physics",
    "PidPbcError",
    "PidPbcWarning",
    "RegionEstimate",
    "Result",
    "Robot",
    "RunSummary",
    "SEC_6_2",
    "Scenario",
    "Scenarios",
    "SimulationError",
    "Solver",
    "Spring",
    "Trajectory",
    "TrajectoryFileError",
    "TuningResult",
    "URDFError",
    "URDFFileNotFound",
    "UnknownModelError",
    "UnstabilisableError",
    "UsageError",
    "__version__",
    "basin_map",
    "bundled_models",
    "check_assumptions",
    "check_idapbc",
    "compare",
    "equilibria",
    "find_actuations",
    "linearize",
    "load_model",
    "nearest_equilibrium",
    "nominal_run",
    "region_of_attraction",
    "simulate",
    "simulate_many",
    "tune_gains",
]


__getattr__ = lazy_getattr(__name__, _LAZY, globals())


def __dir__() -> list[str]:
    return __all__
