"""The status and message of a run its controller stops.

A controller error names the status of its own stop: ``"singular_gain"`` for a
:class:`~pidpbc_pin.errors.GainError`, its ``run_status`` where it carries one (IDA-PBC:
``"left_domain"``), else ``"nan"``. A status of the controller reports the error's message
as it is, followed by where the run stopped; ``"nan"`` says what became NaN. The rule is
one for every status, in the continuous and the sampled-data loop alike.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin.errors import GainError, PidPbcError


class _LeftDomain(PidPbcError):
    """An error that ends a run as ``"left_domain"`` (as IDA-PBC's domain error does)."""

    run_status = "left_domain"


class _Unknown(PidPbcError):
    """An error whose ``run_status`` is no status of a run: the stop is ``"nan"``."""

    run_status = "wandered_off"


class _Pushing:
    """A static law pushing the cart away from 0 (tau = 50 q_a), undefined beyond |q_a| > 0.5,
    where it raises ``error``."""

    def __init__(self, robot: pp.Robot, error: type[Exception]) -> None:
        self.robot, self.error = robot, error
        self.q_star = np.zeros(robot.n)
        self.state_size = 0

    def initial_state(self, q0, v0):
        return np.zeros(0)

    def control(self, q, v, xi):
        s = self.robot.s
        if abs(q[s]) > 0.5:
            raise self.error(f"no law beyond the rail at q_a = {q[s]:.3g}")
        return 50.0 * q[s:], np.zeros(0)


@pytest.fixture(scope="module")
def robot():
    return pp.load_model("cart_pole")


Q0 = np.array([math.pi, 0.01])
LOOPS = {"continuous": None, "sampled": pp.Feedback(control_period=1e-3)}


@pytest.mark.parametrize("loop", LOOPS)
@pytest.mark.parametrize(
    ("error", "status"),
    [(_LeftDomain, "left_domain"), (GainError, "singular_gain")],
)
def test_the_controller_s_own_status_reports_its_error_as_it_is(robot, loop, error, status):
    tr = pp.simulate(_Pushing(robot, error), Q0, t_final=5.0, feedback=LOOPS[loop])
    assert tr.status == status, (loop, tr.message)
    assert tr.message.startswith("the control law (no law beyond the rail at q_a = "), tr.message
    assert " at t = " in tr.message and "NaN" not in tr.message, tr.message
    assert tr.t_end < 5.0 and abs(tr.q[-1, 1]) > 0.45, (loop, tr.q[-1])


@pytest.mark.parametrize("loop", LOOPS)
@pytest.mark.parametrize("error", [PidPbcError, _Unknown])
def test_an_error_of_no_status_stops_the_run_as_nan(robot, loop, error):
    tr = pp.simulate(_Pushing(robot, error), Q0, t_final=5.0, feedback=LOOPS[loop])
    assert tr.status == "nan", (loop, tr.message)
    assert tr.message.startswith("the controller's torque (no law beyond the rail"), tr.message
    assert "became NaN or inf at t = " in tr.message, tr.message
