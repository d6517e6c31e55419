"""One line on whether the IDA-PBC applies, for the tables and the CLI of the class check.

``pidpbc check`` and :func:`~pidpbc_pin.find_actuations` give it next to the PID-PBC
verdict, so that a robot outside the class of Romero et al. (an acrobot, a pendubot, a
Furuta pendulum) is told whether the total energy shaping of :class:`~pidpbc_pin.IDAPBC`
is open to it.
"""

from __future__ import annotations

from numpy.typing import ArrayLike

from ..errors import PidPbcError
from ..robot import Robot
from .check import IdaReport, check_idapbc

__all__ = ["ida_verdict"]


def ida_verdict(
    robot: Robot, q_star: ArrayLike | None = None, samples: int = 64, seed: int = 0
) -> tuple[IdaReport | None, str]:
    """(the :func:`~pidpbc_pin.check_idapbc` report at ``q_star`` (default q = 0), its line):
    ``"holds (q_r = J)"`` or ``"fails <condition>: <message>"``; (None, ``"fails: <why>"``)
    when the check itself cannot run (a bad q_star)."""
    try:
        rep = check_idapbc(robot, q_star, samples=samples, seed=seed)
    except PidPbcError as exc:
        return None, f"fails: {exc}"
    if rep.holds:
        return rep, f"holds (q_r = {rep.q_r})"
    bad = rep.failed()
    if not bad:  # pragma: no cover - a check that stops has a failed condition
        return rep, "fails: not every condition was checked"
    return rep, f"fails {bad[0].name}: {bad[0].message}"
