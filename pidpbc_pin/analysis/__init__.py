"""The analysis layer: linearisation, the LQR baseline, gain synthesis, regions of attraction,
the assignable equilibria and side-by-side comparison. Sits above the robot, the checker, the
controller and the engine.

Its public names are re-exported by :mod:`pidpbc_pin` (``pp.linearize``, ``pp.LQR``...).
"""

from __future__ import annotations

from .actuations import ActuationChoice, ActuationTable, find_actuations
from .basin import BasinMap, basin_map
from .compare import Comparison, Scenarios, compare
from .equilibria import Equilibrium, EquilibriumTable, equilibria, nearest_equilibrium

# Imported eagerly: the submodule ``linearize`` shares its name with the function it exports,
# and this binding must win over the one the import system makes for the submodule.
from .linearize import ControlUnavailable, Linearization, linearize
from .lqr import LQR, UnstabilisableError, bryson_weights
from .region import RegionEstimate, region_of_attraction
from .tuning import NominalRun, TuningResult, nominal_run, tune_gains

__all__ = [
    "ActuationChoice",
    "ActuationTable",
    "BasinMap",
    "Comparison",
    "ControlUnavailable",
    "Equilibrium",
    "EquilibriumTable",
    "LQR",
    "Linearization",
    "NominalRun",
    "RegionEstimate",
    "Scenarios",
    "TuningResult",
    "UnstabilisableError",
    "basin_map",
    "bryson_weights",
    "compare",
    "equilibria",
    "find_actuations",
    "linearize",
    "nearest_equilibrium",
    "nominal_run",
    "region_of_attraction",
    "tune_gains",
]
