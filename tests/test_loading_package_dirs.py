"""Robot.from_urdf's package_dirs is checked before the URDF's own folder is appended."""

import pytest

import pidpbc_pin as pp
from pidpbc_pin.errors import ConfigurationError


@pytest.fixture(scope="module")
def urdf() -> tuple[str, list[str]]:
    robot = pp.load_model("cart_pendulum_incline")
    assert robot.urdf_xml is not None
    return robot.urdf_xml, list(robot.actuated_joints)


def test_package_dirs_text_is_refused(urdf: tuple[str, list[str]]) -> None:
    # a single string once came through as one directory per character
    xml, actuated = urdf
    with pytest.raises(ConfigurationError, match=r"^package_dirs must be a sequence of paths"):
        pp.Robot.from_urdf(xml, actuated, package_dirs="meshes")


def test_package_dirs_entry_of_wrong_type_is_named(urdf: tuple[str, list[str]]) -> None:
    xml, actuated = urdf
    with pytest.raises(ConfigurationError, match=r"^package_dirs\[1\] must be one of the paths"):
        pp.Robot.from_urdf(xml, actuated, package_dirs=["meshes", 3])


def test_package_dirs_paths_are_kept_in_order(urdf: tuple[str, list[str]], tmp_path) -> None:
    xml, actuated = urdf
    robot = pp.Robot.from_urdf(xml, actuated, package_dirs=[tmp_path, "b"])
    assert robot.package_dirs == (str(tmp_path), "b")
