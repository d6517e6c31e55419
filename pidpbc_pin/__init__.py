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

from __future__ import annotations

from ._lazy import lazy_getattr
from .errors import (
    ActuationError,
    ConfigurationError,
    EquilibriumError,
    GainError,
    NotInClassError,
    PidPbcError,
    SimulationError,
    TrajectoryFileError,
    URDFError,
)
from .robot import Robot, Spring

__version__ = "0.1.0"

# Public names defined in submodules that are imported on first use, so that
# ``import pidpbc_pin`` stays cheap (and never imports meshcat or matplotlib).
_LAZY = {
    "AssumptionReport": "assumptions",
    "AssumptionResult": "assumptions",
    "check_assumptions": "assumptions",
    "load_model": "models",
    "bundled_models": "models",
    "Gains": "controller",
    "GainReport": "controller",
    "PIDPBC": "controller",
    "DiscretePIDPBC": "discrete",
    "Controller": "simulation",
    "LimitReport": "simulation",
    "Trajectory": "simulation",
    "simulate": "simulation",
}

__all__ = [  # sorted; the lazy names are checked against _LAZY by the tests
    "ActuationError",
    "AssumptionReport",
    "AssumptionResult",
    "ConfigurationError",
    "Controller",
    "DiscretePIDPBC",
    "EquilibriumError",
    "GainError",
    "GainReport",
    "Gains",
    "LimitReport",
    "NotInClassError",
    "PIDPBC",
    "PidPbcError",
    "Robot",
    "SimulationError",
    "Spring",
    "Trajectory",
    "TrajectoryFileError",
    "URDFError",
    "__version__",
    "bundled_models",
    "check_assumptions",
    "load_model",
    "simulate",
]


__getattr__ = lazy_getattr(__name__, _LAZY, globals())


def __dir__() -> list[str]:
    return __all__
