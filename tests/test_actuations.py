"""pp.find_actuations: every admissible set of actuated joints through the checker."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import cli
from pidpbc_pin.analysis.actuations import MAX_SUBSETS, subset_count

#: A Furuta pendulum: the arm's inertia m_aa depends on the pendulum angle (A3 fails).
FURUTA = (Path(__file__).parent / "data" / "furuta.urdf").read_text()


def chain(n: int) -> str:
    """A planar chain of n revolute links (a fixed joint first, to be skipped)."""
    links = ['<link name="world"/>', '<link name="l0"/>']
    joints = ['<joint name="mount" type="fixed"><parent link="world"/><child link="l0"/></joint>']
    for i in range(1, n + 1):
        links.append(
            f'<link name="l{i}"><inertial><origin xyz="0 0 0.1"/><mass value="0.1"/>'
            '<inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial>'
            "</link>"
        )
        joints.append(
            f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}"/><child link="l{i}"/>'
            '<origin xyz="0 0 0.2"/><axis xyz="0 1 0"/>'
            '<limit lower="-3" upper="3" effort="10" velocity="10"/></joint>'
        )
    return '<robot name="chain">' + "".join(links + joints) + "</robot>"


def test_cart_pole_has_one_choice_in_class():
    table = pp.find_actuations("cart_pole", samples=32)
    assert [c.actuated for c in table] == [("cart",), ("pole",)]
    assert [c.actuated for c in table.in_class] == [("cart",)]
    pole = table.choices[1]
    assert pole.first_failure == "A2" and pole.residual > pole.tolerance
    assert pole.coordinate_names == ("cart", "pole")


def test_each_verdict_is_the_checkers_on_that_robot():
    """Every row against check_assumptions on a Robot built directly with that actuation."""
    crane = pp.load_model("overhead_crane")
    table = pp.find_actuations(crane, max_actuated=2, samples=32, seed=3)
    assert len(table) == 4 + 6 == subset_count(4, 2)
    assert {c.actuated for c in table.in_class} == {
        ("bridge",),
        ("trolley",),
        ("bridge", "trolley"),
    }
    for choice in table:
        robot = pp.Robot.from_urdf(crane.urdf_xml, list(choice.actuated), gravity=crane.gravity)
        report = pp.check_assumptions(robot, samples=32, seed=3)
        assert choice.in_class == report.in_class, choice.actuated
        assert choice.failed == tuple(r.name for r in report.failed()), choice.actuated
        if not choice.in_class:
            first = next(r for r in report.failed() if r.name in ("A1", "A2", "A3", "A4", "A6"))
            assert choice.first_failure == first.name
            assert choice.residual == first.residual
            np.testing.assert_array_equal(choice.worst_q, first.worst_q)


def test_inputs_robot_name_path_and_xml_agree(tmp_path):
    path = tmp_path / "furuta.urdf"
    path.write_text(FURUTA)
    robot = pp.Robot.from_urdf(FURUTA, ["arm"])
    tables = [pp.find_actuations(x, samples=16) for x in (robot, str(path), path, FURUTA)]
    ref = [c.to_dict() for c in tables[0]]
    for t in tables[1:]:
        assert [c.to_dict() for c in t] == ref
    assert not tables[0].in_class  # the Furuta pendulum is outside with either actuator
    assert {c.first_failure for c in tables[0]} <= {"A2", "A3"}


def test_fixed_joints_are_skipped_and_never_all_joints():
    table = pp.find_actuations(chain(3), samples=8)
    assert table.joints == ("j1", "j2", "j3")  # the fixed mount is not a candidate
    sizes = {len(c.actuated) for c in table}
    assert sizes == {1, 2} and len(table) == 6


def test_the_count_is_capped_with_a_way_to_narrow_it():
    """13 joints: 2^13 - 2 = 8190 subsets > 4096; max_actuated=6 gives 4095."""
    assert subset_count(13, 12) == 2**13 - 2
    assert subset_count(13, 6) == 4095 <= MAX_SUBSETS < subset_count(13, 7)
    with pytest.raises(pp.ConfigurationError, match=r"8190 subsets.*max_actuated=6"):
        pp.find_actuations(chain(13))
    with pytest.raises(pp.ConfigurationError, match="5811 subsets"):
        pp.find_actuations(chain(13), max_actuated=7)


def test_candidates_narrow_the_search():
    table = pp.find_actuations("overhead_crane", candidates=["bridge", "trolley"], samples=16)
    assert [c.actuated for c in table] == [("bridge",), ("trolley",), ("bridge", "trolley")]
    assert len(table.in_class) == 3


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_actuated": 0}, "max_actuated must be an integer from 1 to 1"),
        ({"max_actuated": 2}, "never all joints"),
        ({"max_actuated": 1.5}, "max_actuated"),
        ({"candidates": ["slider"]}, "movable joints of 'cart_pole'"),
        ({"domain": (np.zeros(2), np.ones(2))}, "domain must be a dict"),
        ({"samples": 0}, "samples"),
    ],
)
def test_bad_arguments_are_named(kwargs, match):
    with pytest.raises(pp.ConfigurationError, match=match):
        pp.find_actuations("cart_pole", **kwargs)


def test_bad_robots_are_named():
    with pytest.raises(pp.ConfigurationError, match="1 movable joint"):
        pp.find_actuations(chain(1))
    with pytest.raises(pp.ConfigurationError, match="takes a pidpbc_pin.Robot"):
        pp.find_actuations(42)


def test_text_html_and_dict():
    table = pp.find_actuations("cart_pole", samples=16)
    text = str(table)
    assert "cart" in text and "A2" in text and "1 in the class" in text
    assert "pidpbc-actuations" in table._repr_html_()
    d = json.loads(json.dumps(table.to_dict()))
    assert d["in_class"] == [["cart"]] and d["choices"][1]["first_failure"] == "A2"


def test_cli_check_all_actuations(tmp_path, capsys):
    assert cli.main(["check", "cart_pole", "--all-actuations", "--samples", "16"]) == 0
    assert "1 in the class" in capsys.readouterr().out
    path = tmp_path / "furuta.urdf"
    path.write_text(FURUTA)
    assert cli.main(["check", str(path), "--all-actuations", "--samples", "16", "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["in_class"] == []
    assert cli.main(["check", "cart_pole", "--max-actuated", "1"]) == 2
    assert "--all-actuations" in capsys.readouterr().err
