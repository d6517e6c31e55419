"""The simulation engine: the controller protocol, the closed loop and its plants.

- :mod:`.protocol`: what the engine needs of a controller (:class:`Controller` and the
  optional members);
- :mod:`.options`: every option of :func:`simulate`: the groups :class:`Solver`,
  :class:`Feedback` and :class:`Physics`, validated once into a frozen dataclass;
- :mod:`.plant`: the robot that moves (damping, disturbance, saturation);
- :mod:`.closed_loop`: state layout, vector field, records;
- :mod:`.continuous` and :mod:`.sampled`: the two ways of running it;
- :mod:`.trajectory`: the result, :class:`Trajectory`.

Nothing here imports ``scipy.integrate`` until a run starts.
"""

from . import mujoco as mujoco  # registers engine="mujoco" in engine.ENGINES (MuJoCo loads on use)
from .engine import simulate
from .options import Feedback, Physics, Solver
from .protocol import (
    Controller,
    SupportsAuxiliary,
    SupportsDiagnostics,
    SupportsForms,
    SupportsModelField,
    SupportsSampledData,
    SupportsSetpoints,
    SupportsSignalBatch,
    SupportsStop,
    SupportsUncheckedControl,
    check_controller,
)
from .trajectory import (
    CONVERGENCE_Q_TOL,
    CONVERGENCE_V_TOL,
    DIAGNOSTICS,
    SETTLE_FRACTION,
    STATUSES,
    Convergence,
    LimitReport,
    Trajectory,
)

__all__ = [
    "CONVERGENCE_Q_TOL",
    "CONVERGENCE_V_TOL",
    "DIAGNOSTICS",
    "SETTLE_FRACTION",
    "STATUSES",
    "Controller",
    "Convergence",
    "Feedback",
    "LimitReport",
    "Physics",
    "Solver",
    "SupportsAuxiliary",
    "SupportsDiagnostics",
    "SupportsForms",
    "SupportsModelField",
    "SupportsSampledData",
    "SupportsSetpoints",
    "SupportsSignalBatch",
    "SupportsStop",
    "SupportsUncheckedControl",
    "Trajectory",
    "check_controller",
    "simulate",
]
