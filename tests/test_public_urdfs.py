"""The public-style URDF corpus of tests/data/urdf/ (see its README.md): files as people
write them (Drake's course, Onshape and SolidWorks exports, hand-written OCS2-style models)
load, each with the load notes that say what was taken how, with the limits read as the
README describes, and each is in the class with its actuated joint."""

from __future__ import annotations

import math
import pickle
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

import pidpbc_pin as pp
from pidpbc_pin import _urdf, cli
from pidpbc_pin.errors import URDFError

DATA = Path(__file__).parent / "data" / "urdf"

#: pi/2 - 1.5707963: the pitch a 7-digit rpy leaves out (the SolidWorks files' rounding).
ROUNDING_7 = math.pi / 2 - 1.5707963
#: The net pitch of the Onshape pole's axis: 1.5708 on the slider, -1.570799 on the hinge.
ROUNDING_ONSHAPE = 1.5708 - 1.570799
#: Tolerance on an equilibrium angle [rad]: the offsets are 1e-8 to 1e-6, the root finder's
#: bracket is closed to 1e-15 and the COM offsets of the files (1e-9 m over 0.3 m) add 1e-8
#: at most to the Onshape pole; 1e-10 separates every offset from 0.
TOL_ANGLE = 1e-10
TOL_ANGLE_CAD = 1e-8

UNNAMED = "<material> element(s) without a name"


@dataclass(frozen=True)
class Case:
    actuated: str
    notes: tuple[str, ...]  # a substring of each load note, in order
    inertia_check: str = "error"
    effort: tuple[float, float] = (math.inf, math.inf)  # paper order (q_u, q_a)
    velocity: tuple[float, float] = (math.inf, math.inf)
    lower: tuple[float, float] = (-math.inf, -math.inf)
    upper: tuple[float, float] = (math.inf, math.inf)
    upright: float = math.pi  # the upright equilibrium of the unactuated joint [rad]
    tol: float = TOL_ANGLE


CORPUS = {
    "drake_cart_pole.urdf": Case(
        "x",
        (
            "removed the default XML namespace 'https://drake.mit.edu'",
            "the parent link 'world' of joint(s) 'ground_is_world', 'x' is not declared",
            f"4 {UNNAMED} (in link 'ground', link 'cart', link 'pole') accepted",
            "joint(s) 'x' (prismatic) declare no <limit>: taken as unbounded (no position, "
            "effort or velocity limit)",
        ),
    ),
    "onshape_cart_pole.urdf": Case(
        "slider",
        (),
        effort=(math.inf, 1e10),  # 0 is undeclared, 1e10 read as written
        velocity=(math.inf, 1e10),
        upright=math.pi + ROUNDING_ONSHAPE,
        tol=TOL_ANGLE_CAD,
    ),
    "solidworks_cart_pole.urdf": Case(
        "cart_joint",
        (),  # <material name="">: urdfdom takes it as it is (no note)
        effort=(math.inf, 1000.0),
        velocity=(math.inf, 100.0),
        lower=(-math.inf, -150.0),
        upper=(math.inf, 150.0),
        upright=math.pi + ROUNDING_7,
    ),
    "solidworks_reaction_wheel.urdf": Case(
        "wheel_joint",
        (),  # <material name="">: urdfdom takes it as it is (no note)
        effort=(math.inf, 1.0),
        velocity=(math.inf, 100.0),
        upright=math.pi + ROUNDING_7,
    ),
    "ocs2_planar_cart_pole.urdf": Case(
        "slideBarToCart",
        (
            "link 'cart' has principal moments 1e-06, 1e-06, 0.1 kg m^2 that violate the "
            "triangle inequality",
            "link 'pole' has principal moments 1e-06, 0.0083, 0.5 kg m^2 that violate the "
            "triangle inequality",
        ),
        inertia_check="warn",
        effort=(math.inf, 1000.0),
        velocity=(math.inf, 30.0),
        lower=(-math.inf, -15.0),
        upper=(math.inf, 15.0),
        upright=0.0,
    ),
    "ocs2_negative_effort_cart_pole.urdf": Case(
        "cartJoint",
        (
            "joint 'cartJoint' declares a negative effort limit '-1': taken as undeclared "
            "(no effort limit)",
        ),
        effort=(100.0, math.inf),
        velocity=(50.0, 10.0),
        lower=(-3.14159, -2.0),
        upper=(3.14159, 2.0),
        upright=0.0,
    ),
    "ocs2_negative_velocity_cart_pole.urdf": Case(
        "cartJoint",
        (
            "joint 'poleJoint' declares a negative velocity limit '-1': taken as undeclared "
            "(no velocity limit)",
        ),
        effort=(math.inf, 40.0),
        velocity=(math.inf, 10.0),
        lower=(-3.14159, -2.0),
        upper=(3.14159, 2.0),
        upright=0.0,
    ),
}


def _load(name: str) -> pp.Robot:
    case = CORPUS[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pp.InertiaWarning)  # asserted in its own test
        return pp.Robot.from_urdf(
            DATA / name, actuated=[case.actuated], inertia_check=case.inertia_check
        )


@pytest.fixture(scope="module")
def robots() -> dict[str, pp.Robot]:
    return {name: _load(name) for name in CORPUS}


def test_the_readme_lists_every_file_of_the_corpus():
    readme = (DATA / "README.md").read_text()
    for name, case in CORPUS.items():
        row = next((line for line in readme.splitlines() if line.startswith(f"| `{name}`")), "")
        assert row, f"{name} is not in the README's table"
        assert f"`{case.actuated}`" in row, name
        assert "in class" in row, name


@pytest.mark.parametrize("name", sorted(CORPUS))
def test_each_file_loads_with_its_notes(robots, name):
    robot = robots[name]
    case = CORPUS[name]
    assert robot.actuated_joints == (case.actuated,)
    assert len(robot.load_notes) == len(case.notes), (name, robot.load_notes)
    for note, expected in zip(robot.load_notes, case.notes, strict=True):
        assert expected in note, (name, note)
    # nothing urdfdom printed (an element it could not parse) went by unnoticed
    assert not any(n.startswith("Pinocchio:") for n in robot.load_notes), name


@pytest.mark.parametrize("name", sorted(CORPUS))
def test_limits_are_read_as_described(robots, name):
    robot = robots[name]
    case = CORPUS[name]
    assert robot.coordinate_names[1] == case.actuated
    np.testing.assert_array_equal(robot.effort_limits, case.effort, err_msg=name)
    np.testing.assert_array_equal(robot.velocity_limits, case.velocity, err_msg=name)
    lo, hi = robot.position_limits()
    np.testing.assert_array_equal(lo, case.lower, err_msg=name)
    np.testing.assert_array_equal(hi, case.upper, err_msg=name)


@pytest.mark.parametrize("name", sorted(CORPUS))
def test_each_file_is_in_the_class_and_the_report_carries_its_notes(robots, name):
    robot = robots[name]
    report = pp.check_assumptions(robot)
    assert report.in_class, f"{name}: {report}"
    assert report.load_notes == robot.load_notes
    assert report.to_dict()["load_notes"] == list(robot.load_notes)
    text = str(report)
    for note in robot.load_notes:
        assert f"Load note: {note}" in text, name


@pytest.mark.parametrize("name", sorted(CORPUS))
def test_the_upright_equilibrium_is_where_the_cad_rounding_puts_it(robots, name):
    """The gravity torque on the unactuated joint vanishes at the upright angle the README
    gives (closed form: the rounding of the rpy pitch), and not at the rounded-off value."""
    robot = robots[name]
    case = CORPUS[name]

    def torque(x: float) -> float:
        return float(robot.potential_gradient(np.array([x, 0.0]))[0])

    root = brentq(torque, case.upright - 0.1, case.upright + 0.1, xtol=1e-15)
    assert root == pytest.approx(case.upright, abs=case.tol), name
    if case.upright not in (0.0, math.pi):  # the rounding is seen: not at the round value
        assert abs(root - round(root / math.pi) * math.pi) > 10 * TOL_ANGLE, name
    # an upright equilibrium: V_u has a maximum there (dV/dq from + to -)
    h = 1e-4
    assert torque(root - h) > 0.0 > torque(root + h), name


def test_the_rounding_offsets_are_those_the_issue_describes():
    assert ROUNDING_7 == pytest.approx(2.68e-8, rel=1e-3)
    assert ROUNDING_ONSHAPE == pytest.approx(1e-6, rel=1e-6)


# ---------------------------------------------------------------------------- inertia check
def test_the_triangle_error_names_the_option_that_passes_it():
    path = DATA / "ocs2_planar_cart_pole.urdf"
    with pytest.raises(URDFError, match=r"violate the triangle inequality") as exc:
        pp.Robot.from_urdf(path, actuated=["slideBarToCart"])
    msg = str(exc.value)
    assert 'inertia_check="warn"' in msg and "--inertia-check warn" in msg
    assert "link 'cart'" in msg and str(path) in msg


def test_with_the_option_it_loads_with_a_warning_or_quietly():
    path = DATA / "ocs2_planar_cart_pole.urdf"
    with pytest.warns(pp.InertiaWarning) as record:
        robot = pp.Robot.from_urdf(path, actuated=["slideBarToCart"], inertia_check="warn")
    assert issubclass(pp.InertiaWarning, pp.PidPbcWarning)
    texts = [str(w.message) for w in record if issubclass(w.category, pp.InertiaWarning)]
    assert len(texts) == 2 and "link 'cart'" in texts[0] and "link 'pole'" in texts[1]
    assert all("inertia_check='warn'" in n for n in robot.load_notes)
    # the warning points at the caller, not into the library
    assert record[0].filename == __file__
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        quiet = pp.Robot.from_urdf(path, actuated=["slideBarToCart"], inertia_check="off")
    assert all("inertia_check='off'" in n for n in quiet.load_notes)
    np.testing.assert_array_equal(
        quiet.mass_matrix(np.array([0.3, 0.1])), robot.mass_matrix(np.array([0.3, 0.1]))
    )


def test_the_unused_axes_play_no_part_in_the_dynamics():
    """M(q) of the OCS2-style file equals that of the same file with its unused moments made
    physical (izz of the cart and pole set to ixx + iyy): they never enter the dynamics."""
    xml = (DATA / "ocs2_planar_cart_pole.urdf").read_text()
    fixed = xml.replace('izz="0.1"', 'izz="2e-06"').replace('izz="0.5"', 'izz="0.008301"')
    physical = pp.Robot.from_urdf(fixed, actuated=["slideBarToCart"])
    assert physical.load_notes == ()
    robot = _load("ocs2_planar_cart_pole.urdf")
    rng = np.random.default_rng(3)
    for q in rng.uniform(-2.0, 2.0, size=(5, 2)):
        np.testing.assert_allclose(robot.mass_matrix(q), physical.mass_matrix(q), rtol=1e-14)
        # closed form of the cart-pole: m11 = m_p l^2 + I_yy, m22 = m_c + m_p, m12 = m_p l cos
        m_c, m_p, ell, iyy = 2.0, 0.2, 0.5, 0.0083
        expected = np.array(
            [
                [m_p * ell**2 + iyy, m_p * ell * math.cos(q[0])],
                [m_p * ell * math.cos(q[0]), m_c + m_p],
            ]
        )
        np.testing.assert_allclose(robot.mass_matrix(q), expected, rtol=1e-12)


def test_the_cli_takes_the_inertia_check_option(capsys):
    path = str(DATA / "ocs2_planar_cart_pole.urdf")
    code = cli.main(["check", path, "--actuated", "slideBarToCart"])
    out, err = capsys.readouterr()
    assert code == cli.EXIT_BAD_INPUT
    assert "--inertia-check warn" in err
    with pytest.warns(pp.InertiaWarning):
        code = cli.main(["check", path, "--actuated", "slideBarToCart", "--inertia-check", "warn"])
    out, err = capsys.readouterr()
    assert code == cli.EXIT_OK, err
    assert "pidpbc: note: link 'cart' has principal moments" in err
    assert "Load note: link 'cart' has principal moments" in out
    assert "In class (A1-A4, A6): yes" in out


def test_the_cli_check_of_every_actuation_takes_it_too(capsys):
    path = str(DATA / "ocs2_planar_cart_pole.urdf")
    code = cli.main(["check", path, "--all-actuations", "--inertia-check", "off"])
    out, err = capsys.readouterr()
    assert code == cli.EXIT_OK, err


def test_the_cli_choices_are_the_librarys():
    import inspect

    assert cli.INERTIA_CHECKS == _urdf.INERTIA_CHECKS
    default = inspect.signature(pp.Robot.from_urdf).parameters["inertia_check"].default
    assert cli.INERTIA_CHECKS[0] == default
    erd = inspect.signature(pp.Robot.from_example_robot_data).parameters["inertia_check"]
    assert erd.default == default


def test_example_robot_data_passes_the_option_on():
    with pytest.raises(pp.ConfigurationError, match="inertia_check must be one of"):
        pp.Robot.from_example_robot_data("double_pendulum", ["joint1"], inertia_check="maybe")
    robot = pp.Robot.from_example_robot_data("double_pendulum", ["joint1"], inertia_check="off")
    assert robot.n == 2


# ---------------------------------------------------------------------------- the document
def test_the_visuals_are_built_from_the_same_mended_document(robots):
    """The unnamed materials that urdfdom refuses are named in the visuals' text too: every
    visual loads, in its colour, with no warning."""
    robot = robots["drake_cart_pole.urdf"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        visuals = robot.visual_model
    colours = sorted(tuple(map(float, o.meshColor)) for o in visuals.geometryObjects)
    expected = sorted(
        [(0.93, 0.74, 0.4, 1.0), (0.2, 0.2, 0.9, 1.0), (1.0, 0.0, 0.0, 1.0), (0.0, 0.0, 1.0, 1.0)]
    )
    # urdfdom keeps colours in single precision
    np.testing.assert_allclose(colours, expected, atol=1e-7)


def test_a_robot_keeps_its_notes_and_limits_through_pickling(robots):
    robot = robots["ocs2_negative_effort_cart_pole.urdf"]
    back = pickle.loads(pickle.dumps(robot))
    assert back.load_notes == robot.load_notes
    np.testing.assert_array_equal(back.effort_limits, robot.effort_limits)


def test_an_internal_material_name_never_takes_a_users_name():
    xml = (DATA / "drake_cart_pole.urdf").read_text()
    taken = f"{_urdf.UNNAMED_MATERIAL_PREFIX}0"
    xml = xml.replace(
        '<material>\n        <color rgba="1 0 0 1"/>',
        f'<material name="{taken}">\n        <color rgba="1 0 0 1"/>',
    )
    root, text, notes = _urdf.normalise(xml, "test")
    names = [m.get("name") for m in root.iter("material")]
    assert len(set(names)) == len(names) == 4 and taken in names
    assert f"3 {UNNAMED}" in " ".join(notes)


def test_limits_are_read_through_a_default_namespace():
    """Drake writes ``<robot xmlns="https://drake.mit.edu">``: the limits are read from the
    document Pinocchio was given (namespace removed), not missed in the namespaced one."""
    robot = pp.Robot.from_urdf(DATA / "namespace_default.urdf")
    i = robot.coordinate_names.index("cart")
    assert robot.effort_limits[i] == 20.0 and robot.velocity_limits[i] == 5.0
    lo, hi = robot.position_limits()
    assert (lo[i], hi[i]) == (-1.0, 1.0)


def test_empty_material_names_keep_their_colours(robots):
    """SolidWorks' ``<material name="">``: urdfdom takes it as it is; each visual keeps its
    own colour (no note, nothing renamed)."""
    robot = robots["solidworks_reaction_wheel.urdf"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        visuals = robot.visual_model
    colours = [tuple(map(float, o.meshColor)) for o in visuals.geometryObjects]
    expected = [
        (0.792156862745098, 0.819607843137255, 0.933333333333333, 1.0),
        (0.250980392156863, 0.250980392156863, 0.250980392156863, 1.0),
        (0.898039215686275, 0.917647058823529, 0.929411764705882, 1.0),
    ]
    np.testing.assert_allclose(colours, expected, atol=1e-7)  # urdfdom: single precision


@pytest.mark.parametrize("command", ["check", "tune", "simulate"])
def test_every_loading_command_passes_the_option_on(monkeypatch, command):
    """check, tune and simulate hand ``--inertia-check`` to the loader (the loader stops the
    command here, before any work)."""
    seen = []

    class Stop(Exception):
        pass

    def loader(urdf, actuated, inertia_check="error"):
        seen.append(inertia_check)
        raise Stop

    monkeypatch.setattr(cli, "_load_robot", loader)
    q_star = ["--q-star", "0", "0"]
    extra = {
        "check": [],
        "tune": q_star,
        "simulate": [*q_star, "--gains", "ke=1,ka=1,ku=2", "--out", "o"],
    }
    args = cli.build_parser().parse_args(
        [command, "robot.urdf", "--inertia-check", "off", *extra[command]]
    )
    with pytest.raises(Stop):
        args.func(args)
    assert seen == ["off"]


def test_the_warning_points_at_the_caller_through_any_constructor():
    """example-robot-data's Allegro hands break the triangle inequality (docs/catalog.md):
    with the option they load, and through ``from_example_robot_data`` (one frame more than
    ``from_urdf``) each InertiaWarning still names the caller's file."""
    name = "allegro_right_hand"
    with pytest.raises(URDFError, match='load it with inertia_check="warn"'):
        pp.Robot.from_example_robot_data(name, ["joint_0.0"])
    with pytest.warns(pp.InertiaWarning) as record:
        robot = pp.Robot.from_example_robot_data(name, ["joint_0.0"], inertia_check="warn")
    assert record and {w.filename for w in record} == {__file__}
    assert len(robot.load_notes) >= len(record)


def test_mujoco_builds_the_mended_document():
    """MuJoCo is given the document Pinocchio was given (namespace removed, materials named,
    the unbounded rail written out): the Drake cart-pole runs on both engines alike."""
    pytest.importorskip("mujoco")
    robot = pp.Robot.from_urdf(DATA / "drake_cart_pole.urdf", actuated=["x"])
    lqr = pp.LQR(robot, [math.pi, 0.0])
    q0 = [math.pi - 0.1, 0.0]
    runs = [
        pp.simulate(lqr, q0, t_final=1.0, feedback=pp.Feedback(control_period=1e-3), engine=engine)
        for engine in ("mujoco", "pinocchio")
    ]
    assert all(tr.status == "success" for tr in runs)
    # the same sampled law on the same steps: only the two dynamics codes' round-off differs
    np.testing.assert_allclose(runs[0].q, runs[1].q, rtol=0, atol=1e-10)
