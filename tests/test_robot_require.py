"""robot.require_robot: the one check of the modules that take a Robot."""

import pytest

import pidpbc_pin as pp
from pidpbc_pin.errors import ConfigurationError
from pidpbc_pin.robot import require_robot


def test_a_robot_is_returned_as_it_is():
    robot = pp.load_model("cart_pendulum_incline")
    assert require_robot(robot) is robot


@pytest.mark.parametrize(
    ("who", "value", "match"),
    [
        (
            "robot must be",
            None,
            r"^robot must be a pidpbc_pin.Robot \(from .*\), got NoneType None$",
        ),
        (
            "check_assumptions expects",
            "arm.urdf",
            r"^check_assumptions expects .* got str 'arm.urdf'$",
        ),
    ],
)
def test_anything_else_is_named(who, value, match):
    with pytest.raises(ConfigurationError, match=match):
        require_robot(value, who)
