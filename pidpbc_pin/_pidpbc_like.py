"""What the modules below the controller read of a PID-PBC: the diagnostics
(:mod:`pidpbc_pin._diagnostics`) take the controller as a parameter typed by
:class:`PidPbcLike` and never import :mod:`pidpbc_pin.controller`, which imports them (its
:meth:`~pidpbc_pin.PIDPBC.diagnostics` and :meth:`~pidpbc_pin.PIDPBC.signal_batch` are
one-line shortcuts). A :class:`~pidpbc_pin.PIDPBC` is one."""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .protocols import FloatArray
    from .robot import Robot

__all__ = ["GainsLike", "PidPbcLike"]


class GainsLike(Protocol):
    """The scalar gains of eq. (11)-(12) [pidcon1, pidcon2] (:class:`~pidpbc_pin.Gains`)."""

    @property
    def ke(self) -> float: ...

    @property
    def ka(self) -> float: ...

    @property
    def ku(self) -> float: ...


class PidPbcLike(Protocol):
    """The parameters and the law of a PID-PBC (:class:`~pidpbc_pin.PIDPBC`): gains, set
    point, the law's packed parameters and the protocol's ``control``."""

    robot: Robot

    @property
    def gains(self) -> GainsLike: ...

    @property
    def KI(self) -> FloatArray: ...

    @property
    def KD(self) -> FloatArray: ...

    @property
    def q_star(self) -> FloatArray: ...

    @property
    def derivative(self) -> str: ...

    @property
    def form(self) -> str: ...

    @property
    def cancel_potential(self) -> bool: ...

    @property
    def coupling_potential_star(self) -> FloatArray: ...

    @property
    def potential_slope(self) -> FloatArray: ...

    @property
    def z1_equilibrium(self) -> FloatArray: ...

    @property
    def law_parameters(self) -> FloatArray: ...

    @property
    def plain_evaluate(self) -> bool: ...

    def control(
        self, q: ArrayLike, v: ArrayLike, xi: ArrayLike
    ) -> tuple[FloatArray, FloatArray]: ...
