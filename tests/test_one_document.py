"""One document for the checks and for Pinocchio: the URDF is parsed once (XML entities
expanded, or refused when external), Pinocchio is given that same text, and its body
inertias are compared with those the checks read, so that a dropped ``<inertial>`` is an
error, never a silent other robot."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import _urdf, cli
from pidpbc_pin.errors import URDFError

DATA = Path(__file__).parent / "data" / "urdf"
ENTITY = DATA / "entity_inertial.urdf"

#: The entity file with its values written as plain numbers.
ENTITY_VALUES = {
    "&cart_mass;": "1.0",
    "&pole_mass;": "0.1",
    "&pole_ixx;": "1e-4",
    "&cart_effort;": "20",
}


def _plain_text() -> str:
    text = ENTITY.read_text()
    start = text.index("<!DOCTYPE")
    text = text[:start] + text[text.index("]>", start) + 2 :]
    for ref, value in ENTITY_VALUES.items():
        text = text.replace(ref, value)
    assert "&" not in text
    return text


def test_entity_values_are_expanded_for_pinocchio_too_with_a_note():
    robot = pp.Robot.from_urdf(ENTITY)
    (note,) = robot.load_notes
    assert (
        "expanded the XML entities 'cart_mass', 'pole_mass', 'pole_ixx', 'cart_effort' "
        "declared in the DOCTYPE" in note
    )
    masses = [float(robot.model.inertias[j].mass) for j in range(robot.model.njoints)]
    assert masses == [0.0, 1.0, 0.1]
    plain = pp.Robot.from_urdf(_plain_text())
    assert plain.load_notes == ()
    rng = np.random.default_rng(5)
    for q in rng.uniform(-1.0, 1.0, size=(4, 2)):
        np.testing.assert_array_equal(robot.mass_matrix(q), plain.mass_matrix(q))
        np.testing.assert_array_equal(robot.potential_gradient(q), plain.potential_gradient(q))
    # the limits are read from the same document
    np.testing.assert_array_equal(robot.effort_limits, plain.effort_limits)
    assert robot.effort_limits[robot.coordinate_names.index("cart")] == 20.0


def test_the_checkers_verdict_carries_the_note(capsys):
    robot = pp.Robot.from_urdf(ENTITY)
    report = pp.check_assumptions(robot)
    assert report.in_class
    assert report.load_notes == robot.load_notes
    code = cli.main(["check", str(ENTITY)])
    out, err = capsys.readouterr()
    assert code == cli.EXIT_OK
    assert "pidpbc: note: expanded the XML entities" in err
    assert "Load note: expanded the XML entities" in out


def test_a_dropped_inertial_is_an_error_naming_the_body():
    """What Pinocchio made of the unexpanded document (the text it was given before): the
    inertials whose values are entities dropped. The comparison with the checked inertials
    refuses that model, naming the joint and both masses."""
    info = _urdf.parse_urdf(ENTITY.read_text(), "entity file")
    unexpanded = _urdf._DECLARATION.sub("", ENTITY.read_text(), count=1)
    unexpanded = unexpanded.replace("&cart_effort;", "20")  # urdfdom refuses the limit
    model, messages = _urdf.build_model(unexpanded, "entity file")
    assert float(model.inertias[2].mass) == 0.0  # the pole's inertial is gone
    with pytest.raises(
        URDFError,
        match=r"Pinocchio read other inertial values than the file's checks for the body of "
        r"joint 'cart' \(links 'cart_link'\): mass 0 kg, .* mass 1 kg",
    ) as exc:
        _urdf.check_model_inertias(model, info.inertials, messages, "entity file")
    assert "could not parse an <inertial>" in str(exc.value)
    # the model built from the document Pinocchio is given now passes the same comparison
    good, msgs = _urdf.build_model(info.xml, "entity file")
    _urdf.check_model_inertias(good, info.inertials, msgs, "entity file")


def test_the_comparison_sees_a_centre_of_mass_moved_through_fixed_joints():
    """A sensor cover fixed to the pole (merged into its body by Pinocchio) counts in the
    expected inertia: the comparison passes, and fails when one value differs."""
    text = _plain_text().replace(
        "</robot>",
        '<link name="cover"><inertial><origin xyz="0.01 0 0.2" rpy="0 0.3 0"/>'
        '<mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="2e-5" iyz="0" '
        'izz="2e-5"/></inertial></link>'
        '<joint name="cover_mount" type="fixed"><parent link="pole_link"/>'
        '<child link="cover"/><origin xyz="0 0 0.3" rpy="0.2 0 0"/></joint></robot>',
    )
    info = _urdf.parse_urdf(text, "cover")
    model, msgs = _urdf.build_model(info.xml, "cover")
    _urdf.check_model_inertias(model, info.inertials, msgs, "cover")
    pp.Robot.from_urdf(text)  # loads
    changed = dict(info.inertials)
    cover = changed["cover"]
    assert cover is not None
    changed["cover"] = _urdf.Inertial(
        cover.mass, cover.com + [0.0, 0.0, 1e-3], cover.rotation, cover.inertia
    )
    with pytest.raises(URDFError, match=r"body of joint 'pole' \(links 'pole_link', 'cover'\)"):
        _urdf.check_model_inertias(model, changed, msgs, "cover")


def test_external_entities_are_refused():
    text = (
        '<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY secret SYSTEM "file:///etc/hostname">]>'
        '<robot name="r"><link name="a"><inertial><mass value="&secret;"/></inertial></link>'
        "</robot>"
    )
    with pytest.raises(URDFError, match=r"external XML entity 'secret' \(SYSTEM\)"):
        pp.Robot.from_urdf(text, ["j"])


def test_an_entity_bomb_is_refused_by_name():
    levels = ['<!ENTITY e0 "0123456789">'] + [
        f'<!ENTITY e{i} "{f"&e{i - 1};" * 10}">' for i in range(1, 9)
    ]
    text = (
        '<?xml version="1.0"?><!DOCTYPE robot [' + "".join(levels) + "]>"
        '<robot name="&e8;"><link name="a"/></robot>'
    )
    with pytest.raises(URDFError, match="an entity bomb"):
        pp.Robot.from_urdf(text, ["j"])


@pytest.mark.parametrize(
    "name", ["entity_inertial.urdf", "drake_cart_pole.urdf", "namespace_default.urdf"]
)
def test_the_robot_exposes_the_one_document(name):
    """``Robot.model_xml`` is the text Pinocchio was built from (the one the checks read):
    entities expanded, no namespace, every change of the load notes made; ``urdf_xml``
    stays the file as read."""
    robot = pp.Robot.from_urdf(DATA / name, None if name != "drake_cart_pole.urdf" else ["x"])
    info = _urdf.parse_urdf(robot.urdf_xml, str(DATA / name))
    assert robot.model_xml == info.xml
    assert robot.urdf_xml == (DATA / name).read_text()
    text = robot.model_xml
    assert "<!DOCTYPE" not in text and "&" not in text and "xmlns=" not in text
    model, _ = _urdf.build_model(text, name)
    for j in range(model.njoints):
        np.testing.assert_array_equal(model.inertias[j].matrix(), robot.model.inertias[j].matrix())


def test_a_joint_pinocchio_placed_elsewhere_is_an_error():
    """The joints are compared too: a model built from a text whose pole joint sits 0.1 m
    higher than the checked document says is refused, naming the joint and both places;
    through a fixed cover link the composed placement matches."""
    text = _plain_text().replace(
        '<joint name="pole" type="continuous">',
        '<joint name="pole" type="continuous"><origin xyz="0 0 0.2" rpy="0 0.1 0"/>',
    )
    info = _urdf.parse_urdf(text, "placed")
    model, msgs = _urdf.build_model(info.xml, "placed")
    _urdf.check_model_joints(model, info, msgs, "placed")
    moved = info.xml.replace('xyz="0 0 0.2"', 'xyz="0 0 0.3"')
    other, msgs = _urdf.build_model(moved, "placed")
    with pytest.raises(
        URDFError,
        match=r"Pinocchio placed joint 'pole' elsewhere .* \[0.  0.  0.3\].*\[0.  0.  0.2\]",
    ):
        _urdf.check_model_joints(other, info, msgs, "placed")


def test_joints_behind_fixed_links_are_placed_through_them():
    text = _plain_text()
    text = text.replace('<parent link="cart_link"/>', '<parent link="bracket"/>').replace(
        "</robot>",
        '<link name="bracket"/><joint name="bracket_mount" type="fixed">'
        '<parent link="cart_link"/><child link="bracket"/><origin xyz="0.1 0 0.05" '
        'rpy="0.3 0 0.2"/></joint></robot>',
    )
    info = _urdf.parse_urdf(text, "bracket")
    model, msgs = _urdf.build_model(info.xml, "bracket")
    _urdf.check_model_joints(model, info, msgs, "bracket")
    assert np.allclose(model.jointPlacements[model.getJointId("pole")].translation, [0.1, 0, 0.05])
    pp.Robot.from_urdf(text)
