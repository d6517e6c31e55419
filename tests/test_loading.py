"""Loading what real users have, validating it, and saying what is wrong.

The files under ``tests/data/urdf/`` are small URDFs of our own with the features met in
public robot descriptions (a default XML namespace, an undeclared ``world`` link, missing
meshes, CAD offsets of the centre of mass, spaces in joint names, UTF-16 and Latin-1 text)
and the bad inputs of the fuzz corpus that concern loading (binary files, non-physical
inertials, unexpanded xacro, inverted limits). Each file has one test matching the message
or checking that the robot is the one the file describes.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest

import pidpbc_pin as pp
from pidpbc_pin import cli
from pidpbc_pin.assumptions import TOL_EXACT
from pidpbc_pin.errors import (
    ActuationError,
    ConfigurationError,
    EquilibriumError,
    MeshNotFoundWarning,
    URDFError,
)
from pidpbc_pin.robot import INERTIA_RTOL
from pidpbc_pin.validation import MAX_SAMPLES

# The gains here only exercise loading, they are not chosen to stabilise q*: many fail A7 or
# leave a pole in the right half plane, which PIDPBC(...) reports as a GainWarning (that
# warning is tested in test_outcomes.py).
pytestmark = pytest.mark.filterwarnings("ignore::pidpbc_pin.errors.GainWarning")

DATA = Path(__file__).parent / "data" / "urdf"

#: Dynamics of two loads of the same robot agree to rounding (the same Pinocchio model).
TOL_SAME_MODEL = 1e-14
#: A CAD offset of 48 um puts A2, A4 and A8 between 1e-5 and 1e-3: this tolerance accepts it.
CAD_TOL = 1e-3
CAD_OFFSET = 4.8e-5  # [m]
GAINS = pp.Gains(ke=2.0, ka=3.0, ku=-7.0, KP=1.0, KI=2.0, KD=0.3)


def _same_dynamics(a: pp.Robot, b: pp.Robot, seed: int = 3) -> None:
    assert a.coordinate_names == b.coordinate_names
    rng = np.random.default_rng(seed)
    lo, hi = a.default_domain()
    for _ in range(4):
        q = rng.uniform(lo, hi)
        np.testing.assert_allclose(a.mass_matrix(q), b.mass_matrix(q), rtol=TOL_SAME_MODEL)
        np.testing.assert_allclose(
            a.potential_gradient(q), b.potential_gradient(q), rtol=TOL_SAME_MODEL, atol=1e-15
        )


def _text(name: str) -> str:
    return (DATA / name).read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def plain() -> pp.Robot:
    """The corpus cart-pole as plain UTF-8 without any of the features."""
    xml = _text("namespace_default.urdf").replace(
        ' xmlns="https://drake.mit.edu" xmlns:drake="http://drake.mit.edu"', ""
    )
    return pp.Robot.from_urdf(xml)


# ---------------------------------------------------------------------------- real-world files
def test_default_namespace_is_removed_and_noted(plain):
    robot = pp.Robot.from_urdf(DATA / "namespace_default.urdf")
    assert any("namespace 'https://drake.mit.edu'" in n for n in robot.load_notes)
    assert robot.actuated_joints == ("cart",)  # the <transmission> was read through the namespace
    _same_dynamics(robot, plain)
    assert plain.load_notes == ()


def test_undeclared_world_link_is_the_world_frame(plain):
    robot = pp.Robot.from_urdf(DATA / "world_undeclared.urdf")
    (note,) = robot.load_notes
    assert "parent link 'world' of joint(s) 'cart' is not declared" in note
    assert 'added <link name="world"/>' in note
    _same_dynamics(robot, plain)


def test_pinocchio_messages_go_into_the_exception():
    xml = _text("spaces_in_names.urdf").replace(
        '<limit lower="-1" upper="1" effort="20" velocity="5"/>',
        '<limit lower="-1" upper="1" velocity="5"/>',
    )
    with pytest.raises(
        URDFError,
        match=r"Pinocchio could not build the model: joint \[cart slide\]: limit has no effort",
    ):
        pp.Robot.from_urdf(xml)


def test_a_prismatic_joint_without_limit_is_unbounded_with_a_note():
    # urdfdom refuses it ("PRISMATIC without limits"); the text handed over gets an open limit
    xml = _text("spaces_in_names.urdf").replace(
        '<limit lower="-1" upper="1" effort="20" velocity="5"/>', ""
    )
    robot = pp.Robot.from_urdf(xml)
    (note,) = robot.load_notes
    assert "joint(s) 'cart slide' (prismatic) declare no <limit>: taken as unbounded" in note
    i = robot.coordinate_names.index("cart slide")
    assert robot.position_limits()[0][i] == -np.inf and robot.position_limits()[1][i] == np.inf
    assert robot.effort_limits[i] == np.inf and robot.velocity_limits[i] == np.inf


def test_pinocchio_messages_of_a_file_it_loads_anyway_are_noted():
    xml = _text("spaces_in_names.urdf").replace(
        '<link name="world"/>',
        '<link name="world"><visual><geometry><cone radius="1"/></geometry></visual></link>',
    )
    robot = pp.Robot.from_urdf(xml)
    assert "Pinocchio: Unknown geometry type 'cone'" in robot.load_notes


def test_an_unnamed_material_is_named_with_a_note():
    # urdfdom refuses a visual <material> without a name ("Visual material must contain a
    # name attribute"); the text handed over names it and keeps its colour
    xml = _text("spaces_in_names.urdf").replace(
        '<link name="world"/>',
        '<link name="world"><visual><geometry><box size="1 1 1"/></geometry>'
        '<material><color rgba="1 0 0 1"/></material></visual></link>',
    )
    robot = pp.Robot.from_urdf(xml)
    (note,) = robot.load_notes
    assert "1 <material> element(s) without a name (in link 'world') accepted" in note
    assert not any("Visual material must contain a name" in n for n in robot.load_notes)
    (visual,) = robot.visual_model.geometryObjects
    assert np.allclose(visual.meshColor, [1.0, 0.0, 0.0, 1.0])


@pytest.mark.parametrize(
    "name, robot_name",
    [("latin1_declared.urdf", "latin1_caf\u00e9"), ("utf16_bom.urdf", "utf16_\u00fcber")],
)
def test_text_is_decoded_as_the_file_declares(plain, name, robot_name):
    robot = pp.Robot.from_urdf(DATA / name)
    assert robot.name == robot_name
    _same_dynamics(robot, plain)
    # bytes given directly are decoded the same way; so is the text with its declaration
    data = (DATA / name).read_bytes()
    assert pp.Robot.from_urdf(data).name == robot_name
    text = data.decode("utf-16" if name.startswith("utf16") else "latin-1")
    assert pp.Robot.from_urdf(text).name == robot_name


@pytest.mark.parametrize(
    "name, message",
    [
        ("binary.urdf", r"the file is binary \(it contains NUL bytes"),
        (
            "latin1_undeclared.urdf",
            r"not valid utf-8 text \(the default \(no declaration\) encoding\): byte 0xe9",
        ),
    ],
)
def test_text_that_is_not_what_it_says_is_a_urdf_error(name, message):
    with pytest.raises(URDFError, match=message):
        pp.Robot.from_urdf(DATA / name)


@pytest.mark.parametrize("name", ["binary.urdf", "latin1_undeclared.urdf"])
def test_cli_check_of_a_non_utf8_file_exits_2_with_one_line(capsys, name):
    code = cli.main(["check", str(DATA / name)])
    out, err = capsys.readouterr()
    assert code == cli.EXIT_BAD_INPUT
    assert err.startswith("pidpbc: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err and out == ""


def test_spaces_in_joint_names_load_and_work():
    robot = pp.Robot.from_urdf(DATA / "spaces_in_names.urdf")
    assert robot.coordinate_names == ("pole hinge", "cart slide")
    report = pp.check_assumptions(robot, samples=32)
    assert report.in_class, str(report)
    ctrl = pp.PIDPBC(robot, GAINS, [0.0, 0.0], _report=report)
    tau = ctrl.torque(np.array([0.05, 0.1]), np.array([0.0, 0.0]), np.zeros(1))
    assert tau.shape == (1,) and np.isfinite(tau).all()
    traj = pp.simulate(ctrl, [0.05, 0.0], t_final=0.2)
    assert traj.success and traj.coordinate_names == ("pole hinge", "cart slide")
    again = pp.Robot.from_urdf(DATA / "spaces_in_names.urdf", actuated=["cart slide"])
    assert again.actuated_joints == ("cart slide",)


def test_cli_check_with_spaces_in_names(capsys):
    code = cli.main(
        ["check", str(DATA / "spaces_in_names.urdf"), "--actuated", "cart slide", "--samples", "16"]
    )
    out, err = capsys.readouterr()
    assert code == cli.EXIT_OK, err
    assert "(pole hinge, cart slide)" in out


# ---------------------------------------------------------------------------- missing meshes
def _box_moments(mass: float, sides: np.ndarray) -> np.ndarray:
    a, b, c = sides
    return mass / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])


def test_missing_meshes_become_primitives_with_a_warning_naming_the_files():
    robot = pp.Robot.from_urdf(DATA / "missing_mesh.urdf")
    with pytest.warns(
        MeshNotFoundWarning,
        match=r"2 visual mesh\(es\) not found: "
        r"'package://corpus_description/meshes/pole.stl' \(link 'pole_link'\), "
        r"'./meshes/sensor.dae' \(link 'sensor_link'\)",
    ):
        gmodel = robot.visual_model
    shapes = {g.name.split("_")[0]: g.geometry for g in gmodel.geometryObjects}
    assert gmodel.ngeoms == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert robot.visual_model is gmodel  # loaded once, no second warning
    boxes = [g for g in gmodel.geometryObjects if isinstance(g.geometry, coal.Box)]
    spheres = [g for g in gmodel.geometryObjects if isinstance(g.geometry, coal.Sphere)]
    assert len(boxes) == 1 and len(spheres) == 1, shapes
    # the pole's box has the pole's principal moments (1e-4, 1e-4, 1e-6) kg m^2 and mass 0.1 kg
    sides = 2.0 * np.asarray(boxes[0].geometry.halfSide)
    moments = np.sort(_box_moments(0.1, sides))
    np.testing.assert_allclose(moments, [1e-6, 1e-4, 1e-4], rtol=1e-9)
    # ... centred on the pole's centre of mass
    data = robot.model.createData()
    gdata = pin.GeometryData(gmodel)
    pin.forwardKinematics(robot.model, data, robot.configuration(np.zeros(2)))
    pin.updateGeometryPlacements(robot.model, data, gmodel, gdata)
    k = gmodel.getGeometryId(boxes[0].name)
    np.testing.assert_allclose(gdata.oMg[k].translation, [0.0, 0.0, 0.5], atol=1e-12)


def test_simulate_writes_every_file_for_a_robot_with_missing_meshes(tmp_path, capsys):
    argv = [
        "simulate",
        str(DATA / "missing_mesh.urdf"),
        "--gains",
        "ke=2,ka=3,ku=-7,KP=1,KI=2",
        "--q-star",
        "0",
        "0",
        "--q0",
        "0.02",
        "0",
        "--t-final",
        "0.1",
        "--out",
        str(tmp_path),
        "--quiet",
    ]
    with pytest.warns(MeshNotFoundWarning, match="pole.stl"):
        code = cli.main(argv)
    out, err = capsys.readouterr()
    # 0.1 s from q(0) = (0.02, 0) does not reach q*: every file is written, and exit 1 says so
    assert code == cli.EXIT_NOT_CONVERGED and "did not converge" in out, err
    for suffix in (".html", ".npz", ".csv", "_trajectory.png", "_lyapunov.png"):
        assert (tmp_path / f"missing_mesh{suffix}").stat().st_size > 0, suffix


def test_an_unreadable_mesh_is_replaced_too(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "pole.stl").write_bytes(b"this is not an STL file")
    xml = _text("missing_mesh.urdf").replace(
        "package://corpus_description/meshes/pole.stl", "meshes/pole.stl"
    )
    path = tmp_path / "robot.urdf"
    path.write_text(xml, encoding="utf-8")
    robot = pp.Robot.from_urdf(path)
    with pytest.warns(MeshNotFoundWarning):
        gmodel = robot.visual_model
    assert gmodel.ngeoms == 2


def test_primitive_sizes_for_point_masses_and_rods():
    from pidpbc_pin._urdf import PRIMITIVE_DENSITY, primitive_shape

    kind, sizes, _ = primitive_shape(0.5, np.zeros((3, 3)))
    assert kind == "sphere"
    assert 4.0 / 3.0 * np.pi * sizes[0] ** 3 * PRIMITIVE_DENSITY == pytest.approx(0.5)
    # a rod: two zero sides are floored at 2 % of the length, so it is drawn
    m, L = 0.2, 0.3
    kind, sizes, R = primitive_shape(m, np.diag([m * L**2 / 12, m * L**2 / 12, 0.0]))
    assert kind == "box"
    assert np.sort(sizes)[-1] == pytest.approx(L) and np.sort(sizes)[0] == pytest.approx(0.02 * L)
    assert abs(R[:, np.argmax(sizes)] @ [0.0, 0.0, 1.0]) == pytest.approx(1.0)


# ---------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "name, message",
    [
        (
            "inertia_indefinite.urdf",
            r"link 'pole_link' has an inertia tensor that is not positive semi-definite: "
            r"principal moments -0.001, 0.001, 0.003",
        ),
        (
            "inertia_triangle.urdf",
            r"link 'pole_link' has principal moments 0.001, 0.001, 0.003 kg m\^2 that violate the "
            r"triangle inequality I1 \+ I2 >= I3",
        ),
        ("inertia_nan.urdf", r"link 'pole_link' has a non-finite inertia ixx='nan'"),
        (
            "inertial_origin_inf.urdf",
            r"link 'pole_link' inertial origin xyz '0 0 inf' is not finite",
        ),
        (
            "massless_with_inertia.urdf",
            r"link 'pole_link' has mass 0 but a nonzero inertia tensor .* needs a positive mass",
        ),
        ("limits_inverted.urdf", r"joint 'cart' has limits lower=1 > upper=-1"),
        (
            "xacro_substitution.urdf",
            r"attribute lower='\$\{-cart_range\}' of <limit> is an unexpanded xacro expression; "
            r"run xacro first",
        ),
        ("xacro_include.urdf", r"xacro element <xacro:include>.*run xacro first"),
        ("xacro_undeclared_prefix.urdf", r"<xacro:...> elements.*run xacro first"),
    ],
)
def test_corpus_file_is_refused_with_the_reason(name, message):
    with pytest.raises(URDFError, match=message) as exc:
        pp.Robot.from_urdf(DATA / name)
    assert str(DATA / name) in str(exc.value)


@pytest.mark.parametrize(
    "name", ["inertia_indefinite.urdf", "inertia_triangle.urdf", "massless_with_inertia.urdf"]
)
def test_a_non_physical_inertia_names_the_option_that_passes_it(name):
    with pytest.raises(URDFError, match=r'load it with inertia_check="warn"') as exc:
        pp.Robot.from_urdf(DATA / name)
    reason = str(exc.value).split(". If the file")[0]
    with pytest.warns(pp.InertiaWarning, match="loaded anyway because inertia_check='warn'"):
        robot = pp.Robot.from_urdf(DATA / name, inertia_check="warn")
    assert any(
        n.startswith(reason.split(" (")[0]) and "inertia_check='warn'" in n
        for n in robot.load_notes
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        quiet = pp.Robot.from_urdf(DATA / name, inertia_check="off")
    assert any("inertia_check='off'" in n for n in quiet.load_notes)


@pytest.mark.parametrize("value", ["warning", "", None, True])
def test_inertia_check_takes_three_values(value):
    with pytest.raises(
        pp.ConfigurationError, match="inertia_check must be one of 'error', 'warn', 'off'"
    ):
        pp.Robot.from_urdf(DATA / "inertia_triangle.urdf", inertia_check=value)


def _with_pole_inertial(inertial: str) -> str:
    xml = _text("spaces_in_names.urdf")
    start = xml.index("<inertial>", xml.index('<link name="pole_link">'))
    end = xml.index("</inertial>", start) + len("</inertial>")
    return xml[:start] + f"<inertial>{inertial}</inertial>" + xml[end:]


def test_triangle_inequality_has_a_stated_tolerance_for_cad_rounding():
    # a thin rod whose moments were rounded to 4 digits: I1 + I2 = I3 (1 - 5e-4)
    rod = (
        '<origin xyz="0 0 0.15"/><mass value="0.2"/><inertia ixx="{}" ixy="0" ixz="0" '
        'iyy="1.5e-3" iyz="0" izz="{}"/>'
    )
    pp.Robot.from_urdf(_with_pole_inertial(rod.format("1.49925e-3", "0")))
    short = (1.0 - 2 * INERTIA_RTOL) * 1.5e-3
    with pytest.raises(URDFError, match="triangle inequality"):
        pp.Robot.from_urdf(_with_pole_inertial(rod.format(repr(short), "0")))


@pytest.mark.parametrize(
    "old, new, message",
    [
        (
            '<origin xyz="0 0 0" rpy="0 0 0"/>\n    <axis',
            '<origin xyz="0 nan 0"/>\n    <axis',
            r"joint 'pole hinge' origin xyz '0 nan 0' is not finite",
        ),
        ('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>', r"joint 'pole hinge' has the zero axis"),
        ('<axis xyz="0 1 0"/>', '<axis xyz="0 inf 0"/>', r"joint 'pole hinge' axis xyz"),
        ('lower="-1"', 'lower="minus one"', r"non-numeric limit lower='minus one'"),
    ],
)
def test_joint_numbers_are_checked(old, new, message):
    xml = _text("spaces_in_names.urdf")
    assert old in xml
    with pytest.raises(URDFError, match=message):
        pp.Robot.from_urdf(xml.replace(old, new, 1))


@pytest.mark.parametrize(
    "key, attribute", [("effort", "effort_limits"), ("velocity", "velocity_limits")]
)
def test_a_negative_effort_or_velocity_is_undeclared_with_a_note(key, attribute):
    # once refused ("negative effort limit '-1'"); some files write -1 for "no limit"
    xml = _text("spaces_in_names.urdf")
    old = {"effort": 'effort="20"', "velocity": 'velocity="5"'}[key]
    robot = pp.Robot.from_urdf(xml.replace(old, f'{key}="-1"', 1))
    (note,) = robot.load_notes
    assert f"joint 'cart slide' declares a negative {key} limit '-1': taken as undeclared" in note
    i = robot.coordinate_names.index("cart slide")
    assert getattr(robot, attribute)[i] == np.inf
    # the document Pinocchio read says "no limit" too (its own default, the largest float)
    model_limit = robot.model.effortLimit if key == "effort" else robot.model.velocityLimit
    assert float(model_limit[robot.velocity_index[i]]) > 1e300


def test_massless_sensor_frames_on_fixed_joints_stay_accepted():
    # a rounded, slightly indefinite tensor on a massless link: it carries no dynamics
    robot = pp.Robot.from_urdf(
        _text("missing_mesh.urdf").replace(
            '<inertia ixx="1e-9" ixy="0" ixz="0" iyy="1e-9" iyz="0" izz="1e-9"/>',
            '<inertia ixx="1e-9" ixy="5e-9" ixz="0" iyy="1e-9" iyz="0" izz="1e-9"/>',
        )
    )
    assert robot.n == 2


def test_a_non_physical_tensor_on_a_fixed_link_is_a_note():
    # as on TIAGo's antenna links (example-robot-data): 1 mg with an indefinite tensor
    robot = pp.Robot.from_urdf(
        _text("missing_mesh.urdf").replace(
            '<mass value="0"/><inertia ixx="1e-9" ixy="0" ixz="0" iyy="1e-9" iyz="0" izz="1e-9"/>',
            '<mass value="1e-6"/><inertia ixx="2e-8" ixy="6e-8" ixz="0" iyy="3e-8" iyz="0" '
            'izz="4e-8"/>',
        )
    )
    (note,) = robot.load_notes
    assert (
        note.startswith(
            "link 'sensor_link' has an inertia tensor that is not positive semi-definite"
        )
        and "fixed to its parent body" in note
    )


# ---------------------------------------------------------------------------- arguments
@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        (
            dict(actuated=123),
            ActuationError,
            r"actuated must be a joint name or a sequence of joint names, got int: 123",
        ),
        (
            dict(actuated=[["cart"]]),
            ActuationError,
            r"actuated\[0\] must be a joint name \(str\), got list: \['cart'\]",
        ),
        (
            dict(actuated=["cart"], springs={"pole": "stiff"}),
            ConfigurationError,
            r"springs\['pole'\] must be a finite stiffness k .* got 'stiff'",
        ),
        (
            dict(actuated=["cart"], springs={"pole": (1.0, 0.0, 2.0)}),
            ConfigurationError,
            r"springs\['pole'\] must be .* a pair \(k, rest\), got \(1.0, 0.0, 2.0\)",
        ),
        (
            dict(actuated=["cart"], springs={"pole": float("nan")}),
            ConfigurationError,
            r"springs\['pole'\] must be a finite stiffness",
        ),
        (
            dict(actuated=["cart"], springs=[("pole", 1.0)]),
            ConfigurationError,
            r"springs must be a mapping",
        ),
        (
            dict(actuated=["cart"], gravity="down"),
            ConfigurationError,
            r"gravity must be 3 finite numbers \[m/s\^2\] .* got 'down'",
        ),
    ],
)
def test_bad_arguments_name_themselves(kwargs, error, message):
    with pytest.raises(error, match=message):
        pp.Robot.from_urdf(_text("namespace_default.urdf"), **kwargs)


def test_spring_forms_accepted(plain):
    robot = pp.Robot.from_urdf(plain.urdf_xml, springs={"pole": 2.0, "cart": (3.0, 0.5)})
    assert robot.springs == {"pole": pp.Spring(2.0, 0.0), "cart": pp.Spring(3.0, 0.5)}


def test_samples_are_capped_before_allocating(plain):
    with pytest.raises(
        ConfigurationError,
        match=rf"samples = {10**9} exceeds the limit "
        rf"MAX_SAMPLES = {MAX_SAMPLES}",
    ):
        pp.check_assumptions(plain, samples=10**9)


@pytest.mark.parametrize("bad", [0.0, 1.0, -1e-3, float("nan"), "1e-3", True])
def test_tolerance_is_validated(plain, bad):
    with pytest.raises(
        ConfigurationError,
        match=r"tolerance must be a relative tolerance, a "
        r"number in \(0, 1\)",
    ):
        pp.check_assumptions(plain, samples=4, tolerance=bad)
    with pytest.raises(ConfigurationError, match=r"equilibrium_tol must be"):
        pp.PIDPBC(plain, GAINS, [0.0, 0.0], equilibrium_tol=bad, check_class=False)


def test_non_robot_file_arguments():
    with pytest.raises(URDFError, match=r"expected a URDF path, XML string or bytes, got int"):
        pp.Robot.from_urdf(42)
    with pytest.raises(URDFError, match=r"is a directory"):
        pp.Robot.from_urdf(DATA)


# ---------------------------------------------------------------------------- from Pinocchio
def test_from_model_matches_from_urdf_and_leaves_the_model_alone(plain, tmp_path):
    model = pin.buildModelFromXML(plain.urdf_xml)
    robot = pp.Robot.from_model(model, ["cart"], gravity=(0.0, 0.0, -1.62))
    assert model.gravity.linear[2] == pytest.approx(-9.81)  # the caller's model is untouched
    ref = pp.Robot.from_urdf(plain.urdf_xml, gravity=(0.0, 0.0, -1.62))
    _same_dynamics(robot, ref)
    assert robot.urdf_xml is None
    gmodel = robot.visual_model  # one primitive per body, from the inertias
    assert gmodel.ngeoms == 2
    from pidpbc_pin.viz import meshcat as viz_meshcat

    traj = pp.simulate(pp.PIDPBC(robot, GAINS, [0.0, 0.0]), [0.02, 0.0], t_final=0.05)
    viz_meshcat.save_html(traj, tmp_path / "from_model.html")
    assert (tmp_path / "from_model.html").stat().st_size > 10_000
    with pytest.raises(ConfigurationError, match="model must be a pinocchio.Model, got str"):
        pp.Robot.from_model("robot.urdf", ["cart"])
    with pytest.raises(ActuationError, match="unknown actuated joint 'slider'"):
        pp.Robot.from_model(model, ["slider"])


def test_from_robot_wrapper_uses_its_visual_model():
    path = str(pp.models.urdf_path("cart_pole"))
    wrapper = pin.RobotWrapper.BuildFromURDF(path, [])
    robot = pp.Robot.from_robot_wrapper(wrapper, ["cart"])
    assert robot.visual_model is wrapper.visual_model
    _same_dynamics(robot, pp.load_model("cart_pole"))
    with pytest.raises(ConfigurationError, match="wrapper must be a pinocchio.RobotWrapper"):
        pp.Robot.from_robot_wrapper(object(), ["cart"])


# ---------------------------------------------------------------------------- coordinates order
def test_q_a_follows_the_order_of_actuated():
    crane = pp.load_model("overhead_crane")
    assert crane.actuated_joints == ("bridge", "trolley")  # tree order from <transmission>
    swapped = pp.Robot.from_urdf(crane.urdf_xml, ["trolley", "bridge"], gravity=crane.gravity)
    assert swapped.coordinate_names == ("sway1", "sway2", "trolley", "bridge")
    P = np.array([0, 1, 3, 2])  # swapped[i] = crane[P[i]]
    rng = np.random.default_rng(5)
    lo, hi = crane.default_domain()
    c1 = pp.PIDPBC(crane, GAINS, np.zeros(4), check_class=False)
    c2 = pp.PIDPBC(swapped, GAINS, np.zeros(4), check_class=False)
    for _ in range(5):
        q, v, z1 = rng.uniform(lo, hi), rng.normal(size=4), rng.normal(size=2)
        M = crane.mass_matrix(q)
        np.testing.assert_allclose(swapped.mass_matrix(q[P]), M[np.ix_(P, P)], rtol=1e-15)
        np.testing.assert_allclose(
            swapped.potential_gradient(q[P]), crane.potential_gradient(q)[P], rtol=1e-15, atol=1e-15
        )
        qdd = crane.forward_dynamics(q, v, z1)
        np.testing.assert_allclose(
            swapped.forward_dynamics(q[P], v[P], z1[::-1]), qdd[P], rtol=1e-12, atol=1e-12
        )
        tau = c1.torque(q, v, z1)
        np.testing.assert_allclose(
            c2.torque(q[P], v[P], z1[::-1]), tau[::-1], rtol=1e-10, atol=1e-12
        )
        np.testing.assert_allclose(c2.y_d(q[P], v[P]), c1.y_d(q, v)[::-1], rtol=1e-12, atol=1e-12)
    r1 = pp.check_assumptions(crane, samples=16)
    r2 = pp.check_assumptions(swapped, samples=16)
    assert [r.holds for r in r1] == [r.holds for r in r2]


# ---------------------------------------------------------------------------- CAD equilibria
@pytest.fixture(scope="module")
def cad() -> pp.Robot:
    return pp.Robot.from_urdf(DATA / "cad_inertia_wheel_pendulum.urdf")


def test_cad_offset_fails_a8_at_the_default_and_passes_a_looser_tolerance(cad):
    strict = pp.check_assumptions(cad, samples=64)
    assert strict["A8"].tolerance == TOL_EXACT
    assert not strict["A8"].holds and 1e-5 < strict["A8"].residual < 1e-4, str(strict)
    assert not strict.in_class
    loose = pp.check_assumptions(cad, samples=64, tolerance=CAD_TOL)
    assert loose["A8"].holds and loose["A8"].tolerance == CAD_TOL
    assert loose.in_class, str(loose)
    # just inside and just outside the residual: the verdict flips there
    r8 = strict["A8"].residual
    assert pp.check_assumptions(cad, samples=64, tolerance=1.01 * r8)["A8"].holds
    assert not pp.check_assumptions(cad, samples=64, tolerance=0.99 * r8)["A8"].holds


def test_cad_q_star_zero_offers_a_nearest_equilibrium_that_round_trips(cad):
    with pytest.raises(
        EquilibriumError,
        match=r"nearest assignable q_u\* = \[(.*)\], i\.e\. "
        r"q\* = \[(.*)\]",
    ) as exc:
        pp.PIDPBC(cad, GAINS, [0.0, 0.0], assumption_tol=CAD_TOL)
    err = exc.value
    # the centre of mass of pendulum + wheel is 24 um / 0.12 m off: q_u* = -atan(2e-4)
    m_p, m_w, l_p, l_w = 0.2, 0.3, 0.15, 0.3
    expected = -np.arctan(CAD_OFFSET * (m_p + m_w) / (m_p * l_p + m_w * l_w))
    assert err.nearest[0] == pytest.approx(expected, rel=1e-9)
    printed = re.search(r"i\.e\. q\* = \[([^\]]*)\]", str(err)).group(1)
    q_star = [float(x) for x in printed.split(",")]
    assert q_star == list(err.nearest_q_star)  # repr round trip: float(repr(x)) == x
    ctrl = pp.PIDPBC(cad, GAINS, q_star, assumption_tol=CAD_TOL)
    assert list(ctrl.q_star) == q_star


def test_hanging_equilibrium_printed_with_6_digits_is_refused_and_its_repr_accepted(plain):
    with pytest.raises(EquilibriumError, match=r"q_u\* = \[3.141593\] is not an assignable") as e:
        pp.PIDPBC(plain, GAINS, [3.141593, 0.0], check_class=False)
    nearest = e.value.nearest_q_star
    assert nearest[0] == pytest.approx(np.pi, abs=1e-12)
    printed = re.search(r"i\.e\. q\* = \[([^\]]*)\]", str(e.value)).group(1)
    assert [float(x) for x in printed.split(",")] == list(nearest)
    ctrl = pp.PIDPBC(plain, GAINS, [float(x) for x in printed.split(",")], check_class=False)
    assert ctrl.q_star[0] == nearest[0]


def test_q_star_nearest_is_found_stored_and_reported(cad):
    ctrl = pp.PIDPBC(cad, GAINS, "nearest", assumption_tol=CAD_TOL)
    residual = np.linalg.norm(cad.potential_gradient(ctrl.q_star)[:1])
    assert residual < 1e-15 and ctrl.q_star[1] == 0.0
    assert ctrl.q_star[0] == pytest.approx(-2.0e-4, rel=1e-5)
    assert ctrl.equilibrium_note.startswith(
        "q* = nearest assignable equilibrium from the guess [0.0, 0.0]: q* = ["
    )
    moved = pp.PIDPBC(cad, GAINS, "nearest", q_star_guess=[0.1, 1.5], assumption_tol=CAD_TOL)
    assert moved.q_star[1] == 1.5
    assert np.linalg.norm(cad.potential_gradient(moved.q_star)[:1]) < 1e-12
    with pytest.raises(
        ConfigurationError,
        match="q_star must be 2 finite numbers .* got str "
        "'closest'; the only string accepted is 'nearest'",
    ):
        pp.PIDPBC(cad, GAINS, "closest", assumption_tol=CAD_TOL)
    with pytest.raises(ConfigurationError, match="q_star_guess is only used"):
        pp.PIDPBC(cad, GAINS, [0.0, 0.0], q_star_guess=[0, 0], assumption_tol=CAD_TOL)


def test_q_star_nearest_without_a_root_says_so():
    # an unactuated cart with gravity along its rail: grad V_u = (m_c + m_p) g never vanishes
    robot = pp.Robot.from_urdf(_text("namespace_default.urdf"), ["pole"], gravity=(9.81, 0, 0))
    with pytest.raises(
        EquilibriumError,
        match=r"q_star='nearest': the root find of grad "
        r"V_u\(q_u\) = 0 from q_u = \[0.0\] did not converge",
    ):
        pp.PIDPBC(robot, GAINS, "nearest", check_class=False)


def _main(*argv: str) -> int:
    try:
        return cli.main(list(argv))
    except SystemExit as exc:  # argparse usage errors
        return int(exc.code)


def test_cli_q_star_nearest_and_tol(tmp_path, capsys):
    path = str(DATA / "cad_inertia_wheel_pendulum.urdf")
    code = cli.main(["check", path, "--samples", "32"])
    capsys.readouterr()
    assert code == cli.EXIT_NOT_IN_CLASS
    code = cli.main(["check", path, "--samples", "32", "--tol", "1e-3"])
    out, _ = capsys.readouterr()
    assert code == cli.EXIT_OK and "<= 1e-03" in out
    argv = [
        "simulate",
        path,
        "--gains",
        "ke=2,ka=3,ku=-7,KP=1,KI=2",
        "--t-final",
        "0.05",
        "--out",
        str(tmp_path),
        "--quiet",
        "--tol",
        "1e-3",
    ]
    code = cli.main([*argv, "--q-star", "0", "0"])
    out, err = capsys.readouterr()
    assert code == cli.EXIT_BAD_INPUT and "nearest assignable q_u* = [-0.000199999" in err
    code = cli.main([*argv, "--q-star", "nearest"])
    out, err = capsys.readouterr()
    assert code == cli.EXIT_OK, err
    assert "q* = nearest assignable equilibrium from the guess [0.0, 0.0]" in out
    code = _main(*argv, "--q-star", "nearest", "--equilibrium-tol", "2")
    out, err = capsys.readouterr()
    assert code == cli.EXIT_BAD_INPUT and "--equilibrium-tol: expected a number in (0, 1)" in err
    code = cli.main([*argv, "--q-star", "zero", "0"])
    out, err = capsys.readouterr()
    assert code == cli.EXIT_BAD_INPUT and "--q-star expects 2 numbers or the word 'nearest'" in err
