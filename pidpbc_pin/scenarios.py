"""The paper's simulation scenarios, defined once.

:data:`SEC_6_2` is the inclined cart-pendulum of Sec. 6.2 of Romero, Donaire, Ortega
(Automatica 2018): its gains, initial state, set-point schedule, horizon, the gain sweeps of its
Figs. 3-11, and the operating range of the pendulum angle on which the checks find A5 and A7
true. The CLI's ``demo``, the notebooks, the README and the tests take it from here.

>>> from pidpbc_pin.scenarios import SEC_6_2
>>> SEC_6_2.gains
Gains(ke=5.0, ka=50.0, ku=-500.0, KP=1.0, KI=2.0, KD=0.1)
>>> SEC_6_2.cli_gains()
'ke=5,ka=50,ku=-500,KP=1,KI=2,KD=0.1'
>>> SEC_6_2.setpoints
((5.0, (0.0, -0.3)),)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from .controller import PIDPBC, Gains
from .models import load_model
from .robot import Robot
from .simulation import Controller, Trajectory, simulate

__all__ = ["SEC_6_2", "Scenario"]


@dataclass(frozen=True)
class Scenario:
    """A closed-loop simulation of the paper: robot, gains, equilibria, initial state, horizon.

    Vectors are tuples in the paper's order q = (q_u, q_a) [rad, m]; the methods hand NumPy
    float64 arrays to the library.

    Attributes:
        name: short label.
        reference: where the paper describes it.
        model: name of the bundled model (:func:`pidpbc_pin.load_model`).
        gains: the PID-PBC gains (eqs. (11) [pidcon1], (12) [yd]).
        q_star: the first equilibrium q* (n,).
        q0: initial configuration q(0) (n,).
        v0: initial velocity qdot(0) (n,).
        setpoints: the later set points, ``(t_switch [s], q*)`` in time order.
        t_final: horizon [s].
        operating_range: box of the unactuated coordinates, per joint [rad or m], on which
            ``check_gains`` finds A5 and A7 true (the rest of the configuration space is
            sampled on its default domain).
        sweeps: the one-at-a-time gain variations of the paper's figures, gain name -> values.
    """

    name: str
    reference: str
    model: str
    gains: Gains
    q_star: tuple[float, ...]
    q0: tuple[float, ...]
    v0: tuple[float, ...]
    setpoints: tuple[tuple[float, tuple[float, ...]], ...]
    t_final: float
    operating_range: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    sweeps: Mapping[str, tuple[float, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("operating_range", "sweeps"):  # read-only copies
            object.__setattr__(self, name, MappingProxyType(dict(getattr(self, name))))

    def robot(self) -> Robot:
        """A fresh copy of the bundled robot (:func:`pidpbc_pin.load_model`)."""
        return load_model(self.model)

    def controller(
        self, robot: Robot | None = None, gains: Gains | None = None, **options: Any
    ) -> PIDPBC:
        """The PID-PBC of the scenario on ``robot`` (default: :meth:`robot`), regulating to
        :attr:`q_star`; ``gains`` replaces :attr:`gains` (for the sweeps), ``options`` go to
        :class:`~pidpbc_pin.controller.PIDPBC` (``cancel_potential``, ``derivative``...)."""
        robot = self.robot() if robot is None else robot
        return PIDPBC(robot, self.gains if gains is None else gains, self.q_star, **options)

    def simulate(self, controller: Controller, **options: Any) -> Trajectory:
        """``simulate(controller, q0, v0, t_final, setpoints)`` with the scenario's values;
        ``options`` go to :func:`pidpbc_pin.simulate` (``solver=Solver(n_out=...)``,
        ``engine``, ...).

        ``controller`` is anything the engine accepts (:class:`pidpbc_pin.Controller`)."""
        return simulate(
            controller,
            np.array(self.q0, dtype=float),
            np.array(self.v0, dtype=float),
            t_final=self.t_final,
            setpoints=[(t, np.array(q, dtype=float)) for t, q in self.setpoints],
            **options,
        )

    def cli_gains(self) -> str:
        """The gains as the ``--gains`` argument of ``pidpbc simulate``."""
        g = self.gains
        return ",".join(f"{k}={getattr(g, k):g}" for k in ("ke", "ka", "ku", "KP", "KI", "KD"))

    def cli_args(self) -> list[str]:
        """``--gains``, ``--q-star``, ``--q0``, ``--t-final`` and ``--setpoint`` arguments of
        ``pidpbc simulate`` for this scenario (numbers printed with ``repr``: exact)."""
        args = ["--gains", self.cli_gains(), "--q-star", *map(repr, self.q_star)]
        args += ["--q0", *map(repr, self.q0), "--t-final", repr(self.t_final)]
        for t, q in self.setpoints:
            args += ["--setpoint", repr(t), *map(repr, q)]
        return args


#: The inclined cart-pendulum of Sec. 6.2 (Figs. 3-11): q = (pendulum angle [rad], cart
#: position [m]), psi = 20 deg, q(0) = (20 deg, -0.6 m), qdot(0) = 0; q_a* = 0 m on (0, 5) s
#: and -0.3 m on (5, 10) s, q_u* = 0 always. The operating range q_u in [-0.3, 0.9] rad
#: (-17.2 deg to 51.6 deg) lies inside the angles where det K(q_u) and M_d change sign
#: (-21.25 deg and 61.25 deg) and holds the trajectories (-15.1 deg to 21.0 deg); see
#: docs/paper-notes.md.
SEC_6_2 = Scenario(
    name="sec_6_2",
    reference="Romero, Donaire, Ortega 2018, Sec. 6.2, Figs. 3-11",
    model="cart_pendulum_incline",
    gains=Gains(ke=5.0, ka=50.0, ku=-500.0, KP=1.0, KI=2.0, KD=0.1),
    q_star=(0.0, 0.0),
    q0=(math.radians(20.0), -0.6),
    v0=(0.0, 0.0),
    setpoints=((5.0, (0.0, -0.3)),),
    t_final=10.0,
    operating_range={"pendulum": (-0.3, 0.9)},
    sweeps={
        "ka": (30.0, 40.0, 50.0, 60.0),  # Figs. 3-5: k_u = -500, k_e = 5
        "ku": (-450.0, -500.0, -700.0),  # Figs. 6-8: k_a = 50, k_e = 5
        "ke": (3.0, 4.0, 5.0),  # Figs. 9-11: k_a = 50, k_u = -500
    },
)
