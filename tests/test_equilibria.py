"""Equilibria a user can choose: ``pp.equilibria``, ``pp.nearest_equilibrium``, the guess of
``q_star="nearest"`` and the CLI's ``--near`` / ``pidpbc equilibria``.

The roots of eq. (25) [nabvu1] are checked against closed forms (a pendulum's centre of
mass off its axis by d puts both equilibria atan(m_p d / (m_p l_p + m_w l_w)) off 0 and
pi), their types against finite differences of ``robot.potential_gradient``, and each
entry is passed back as ``q_star``.
"""

from __future__ import annotations

import doctest
import importlib
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import _equilibrium, cli
from pidpbc_pin.errors import ConfigurationError, EquilibriumError, full_precision

# The gains here only serve to build controllers at the equilibria found; whether they
# stabilise them is tested elsewhere.
pytestmark = pytest.mark.filterwarnings("ignore::pidpbc_pin.errors.GainWarning")

DATA = Path(__file__).parent / "data" / "urdf"
GAINS = pp.Gains(ke=2.0, ka=3.0, ku=-7.0, KP=1.0, KI=2.0, KD=0.3)
#: the CAD file's assumptions need this tolerance (its centres of mass are 48 um off)
CAD_TOL = 1e-3
#: masses [kg] and lengths [m] of the inertia-wheel pendulum of the CAD file
M_P, M_W, L_P, L_W = 0.2, 0.3, 0.15, 0.3
#: the variant's pendulum centre of mass off its axis [m]: equilibria 2.6e-8 rad off 0 and pi
VARIANT_OFFSET = -1.56e-8
#: step of the central differences of grad V [rad or m] and their tolerance relative to the
#: largest eigenvalue (truncation error ~ h^2 |V''''|, rounding ~ eps |grad V| / h)
FD_STEP, FD_RTOL = 1e-5, 1e-6


def _variant_xml() -> str:
    """The CAD inertia-wheel pendulum hanging down at q = 0, its pendulum's centre of mass
    1.56e-8 m off the axis and the wheel's on its axis: upright at pi - 2.6e-8 rad."""
    text = (DATA / "cad_inertia_wheel_pendulum.urdf").read_text()
    swaps = [
        ('<origin xyz="4.8e-05 0.0 0.15"', f'<origin xyz="{VARIANT_OFFSET!r} 0.0 -0.15"'),
        ('<origin xyz="4.8e-05 0.0 0.0"', '<origin xyz="0.0 0.0 0.0"'),
        (
            '<origin xyz="0.0 0.0 0.3" rpy="0.0 -0.0 0.0"/>\n    <axis',
            '<origin xyz="0.0 0.0 -0.3" rpy="0.0 -0.0 0.0"/>\n    <axis',
        ),
    ]
    for old, new in swaps:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    return text


#: the variant's angle between each equilibrium and 0 or pi [rad]
DELTA = math.atan(abs(VARIANT_OFFSET) * M_P / (M_P * L_P + M_W * L_W))


@pytest.fixture(scope="module")
def variant() -> pp.Robot:
    return pp.Robot.from_urdf(_variant_xml())


@pytest.fixture(scope="module")
def cad() -> pp.Robot:
    return pp.Robot.from_urdf(DATA / "cad_inertia_wheel_pendulum.urdf")


@pytest.fixture(scope="module")
def wheel() -> pp.Robot:
    return pp.load_model("inertia_wheel_pendulum")


@pytest.fixture(scope="module")
def cart_pole() -> pp.Robot:
    return pp.load_model("cart_pole")


def _fd_hessian(robot: pp.Robot, q: np.ndarray) -> np.ndarray:
    """Central differences of grad V_u over q_u, symmetrised."""
    s = robot.s
    H = np.empty((s, s))
    for j in range(s):
        dq = np.zeros(robot.n)
        dq[j] = FD_STEP
        H[:, j] = (robot.potential_gradient(q + dq)[:s] - robot.potential_gradient(q - dq)[:s]) / (
            2 * FD_STEP
        )
    return 0.5 * (H + H.T)


# ---------------------------------------------------------------------------- the listing
def test_variant_lists_hanging_and_upright_pi_minus_2_6e_8_apart(variant):
    assert DELTA == pytest.approx(2.6e-8, rel=1e-12)
    assert pp.check_assumptions(variant, samples=64).in_class  # at the default tolerance
    table = pp.equilibria(variant)
    assert [e.label for e in table] == ["minimum (hanging)", "maximum (upright)"], str(table)
    hanging, upright = table
    assert hanging.q_u[0] == pytest.approx(-DELTA, abs=1e-15)
    assert upright.q_u[0] == pytest.approx(math.pi - DELTA, abs=1e-15)
    assert upright.q_u[0] != math.pi  # distinct from pi, as the CAD file has it
    for e in table:
        assert e.residual <= e.tolerance == table.tolerance
        assert e.residual == pytest.approx(
            np.linalg.norm(variant.potential_gradient(e.q_star)[:1]), abs=1e-300
        )
        assert list(e.q_a) == [0.0] and e.flat == ()
    assert table.flat == () and table.method == "grid" and table.starts == 64


def test_cad_file_lists_upright_near_0_and_hanging_near_pi(cad):
    table = pp.equilibria(cad)
    assert [e.label for e in table] == ["minimum (hanging)", "maximum (upright)"], str(table)
    delta = math.atan(4.8e-5 * (M_P + M_W) / (M_P * L_P + M_W * L_W))
    assert table[1].q_u[0] == pytest.approx(-delta, rel=1e-9)
    assert table[0].q_u[0] == pytest.approx(math.pi - delta, rel=1e-12)


@pytest.mark.parametrize(
    ("name", "labels", "q_u"),
    [
        ("cart_pole", ["minimum (hanging)"] * 2 + ["maximum (upright)"], [-np.pi, np.pi, 0.0]),
        ("inertia_wheel_pendulum", ["minimum (hanging)", "maximum (upright)"], [np.pi, 0.0]),
        ("two_mass_spring", ["minimum (stable)"], [0.0]),
    ],
)
def test_bundled_models_list_their_equilibria(name, labels, q_u):
    table = pp.equilibria(pp.load_model(name))
    assert [e.label for e in table] == labels, str(table)
    np.testing.assert_allclose([e.q_u[0] for e in table], q_u, atol=1e-12)


def test_a_revolute_joint_without_limits_is_listed_over_one_period():
    robot = pp.Robot.from_example_robot_data("double_pendulum", actuated=["joint1"])
    assert robot.joint_kinds[0] == "revolute" and not np.isfinite(robot.position_limits()[0][0])
    table = pp.equilibria(robot)  # not one copy of each root per 2 pi the starts reach
    assert [e.label for e in table] == ["minimum (hanging)", "maximum (upright)"], str(table)
    assert all(-np.pi < e.q_u[0] <= np.pi for e in table)
    assert pp.nearest_equilibrium(robot, [6.2, 0.0]).q_u[0] == pytest.approx(
        2 * np.pi + table[1].q_u[0], abs=1e-12
    )


def test_cart_pole_names_the_two_bounds_as_one_pose(cart_pole):
    text = str(pp.equilibria(cart_pole))
    assert "entries 0 and 1 are the same pose (pole 2 pi apart" in text


def test_the_crane_has_its_hanging_minimum_and_saddles_at_the_sway_limits():
    table = pp.equilibria(pp.load_model("overhead_crane"))
    assert [e.kind for e in table] == ["minimum"] + ["saddle"] * 4, str(table)
    np.testing.assert_allclose(table[0].q_u, [0.0, 0.0], atol=1e-12)
    for e in table.of_kind("saddle"):  # V_u = -c cos q1 cos q2: stationary at (+-pi/2, +-pi/2)
        np.testing.assert_allclose(np.abs(e.q_u), [np.pi / 2] * 2, atol=1e-12)
        assert e.eigenvalues[0] < 0 < e.eigenvalues[1]


@pytest.mark.parametrize("name", [*pp.bundled_models(), "cad", "variant"])
def test_types_agree_with_finite_differences_of_the_gradient(name, cad, variant):
    robot = {"cad": cad, "variant": variant}.get(name) or pp.load_model(name)
    table = pp.equilibria(robot)
    assert len(table) >= 1, name
    for e in table:
        lam = np.linalg.eigvalsh(_fd_hessian(robot, np.asarray(e)))
        scale = np.abs(lam).max()
        np.testing.assert_allclose(e.eigenvalues, lam, atol=FD_RTOL * scale, err_msg=name)
        expected = {(True,): "minimum", (False,): "maximum"}.get(
            tuple(sorted(set((lam > 0).tolist()))), "saddle"
        )
        assert np.all(np.abs(lam) > 1e-3 * scale), (name, lam)  # no degenerate root here
        assert e.kind == expected, (name, e.kind, lam)


def test_few_starts_per_axis_become_seeded_latin_hypercube_samples():
    crane = pp.load_model("overhead_crane")
    a = pp.equilibria(crane, starts=8, seed=3)  # floor(8 ** (1/2)) = 2 < 3 points per axis
    b = pp.equilibria(crane, starts=8, seed=3)
    assert a.method == "latin hypercube" and a.starts == 8 and "seed 3" in str(a)
    assert [e.q_star.tolist() for e in a] == [e.q_star.tolist() for e in b]
    assert a[0].label == "minimum (hanging)"
    with pytest.raises(ConfigurationError, match="starts must be a positive integer"):
        pp.equilibria(crane, starts=0)


def test_classify_just_inside_and_outside_the_zero_threshold():
    h = 1e-6
    assert _equilibrium.classify(np.array([1.01 * h, 2.0]), h) == "minimum"
    assert _equilibrium.classify(np.array([0.99 * h, 2.0]), h) == "degenerate"
    assert _equilibrium.classify(np.array([-2.0, -1.01 * h]), h) == "maximum"
    assert _equilibrium.classify(np.array([-2.0, 3.0]), h) == "saddle"
    assert _equilibrium.classify(np.zeros(0), h) == "flat"


def test_table_is_a_sequence_prints_and_exports(variant):
    table = pp.equilibria(variant)
    assert len(table) == 2 and table[-1] is table.entries[-1] and list(table) == list(table[:])
    assert table.of_kind("maximum") == (table[1],) and table.of_kind("saddle") == ()
    with pytest.raises(ConfigurationError, match="kind must be one of minimum"):
        table.of_kind("upright")
    text = str(table)
    assert "maximum (upright)" in text and "minimum (hanging)" in text
    assert full_precision(table[1].q_star) in text  # each number's repr, to paste back
    assert "64 starts (grid)" in text and "not a proof" in text
    d = json.loads(table.to_json())
    assert d["result"] == "EquilibriumTable" and d["coordinate_names"] == ["pendulum", "wheel"]
    assert [x["kind"] for x in d["entries"]] == ["minimum", "maximum"]
    assert d["entries"][1]["q_star"] == list(table[1].q_star)
    assert "maximum (upright)" in table._repr_html_()
    assert repr(table).startswith("EquilibriumTable('cad_inertia_wheel_pendulum', 2 equilibria")
    entry = json.loads(table[1].to_json())
    assert entry["result"] == "Equilibrium" and entry["word"] == "upright"
    assert "a maximum (upright) of V_u" in str(table[1])
    with pytest.raises(ValueError, match="read-only"):
        table[1].q_star[0] = 0.0


# ---------------------------------------------------------------------------- choosing one
def test_entries_and_their_printed_q_star_pass_as_q_star(variant):
    table = pp.equilibria(variant)
    for e in table:
        ctrl = pp.PIDPBC(variant, GAINS, e)
        assert list(ctrl.q_star) == list(e.q_star)
        printed = re.search(rf"{e.kind} \({e.word}\).*\[([^\]]*)\]$", str(table), re.M)
        q_star = [float(x) for x in printed.group(1).split(",")]
        assert q_star == list(e.q_star)
        assert list(pp.PIDPBC(variant, GAINS, q_star).q_star) == q_star


def test_an_entry_goes_wherever_a_q_star_does(wheel):
    hanging, upright = pp.equilibria(wheel)
    assert len(upright) == 2 and list(upright) == upright.q_star.tolist() == [0.0, 0.0]
    assert upright[0] == 0.0 and np.asarray(upright).dtype == np.float64
    assert pp.LQR(wheel, hanging).q_star.tolist() == hanging.q_star.tolist()
    ctrl = pp.PIDPBC(wheel, GAINS, upright)
    traj = pp.simulate(ctrl, [0.01, 0.0], t_final=0.2, setpoints=[(0.1, hanging)])
    assert traj.q_star[-1].tolist() == hanging.q_star.tolist()


def test_upright_printed_with_6_digits_offers_the_upright_and_round_trips(variant):
    with pytest.raises(EquilibriumError, match=r"i\.e\. q\* = \[3\.14159262\d*, 0\.0\]") as exc:
        pp.PIDPBC(variant, GAINS, [3.141593, 0.0])
    nearest = exc.value.nearest_q_star
    assert nearest[0] == pytest.approx(math.pi - DELTA, abs=1e-15)
    printed = re.search(r"i\.e\. q\* = \[([^\]]*)\]", str(exc.value)).group(1)
    q_star = [float(x) for x in printed.split(",")]
    assert list(pp.PIDPBC(variant, GAINS, q_star).q_star) == q_star == list(nearest)


def test_nearest_to_3_14_is_the_upright_and_nearest_keeps_meaning_nearest_to_0(variant):
    e = pp.nearest_equilibrium(variant, [3.14, 0.0])
    assert e.label == "maximum (upright)" and e.q_u[0] == pytest.approx(math.pi - DELTA, abs=1e-15)
    assert pp.nearest_equilibrium(variant, [3.14]).q_star.tolist() == e.q_star.tolist()
    ctrl = pp.PIDPBC(variant, GAINS, "nearest")  # no guess: nearest to q = 0
    assert ctrl.q_star[0] == pytest.approx(-DELTA, abs=1e-15)
    assert "a minimum (hanging) of V_u" in ctrl.equilibrium_note
    up = pp.PIDPBC(variant, GAINS, "nearest", q_star_guess=[3.14, 0.5])
    assert up.q_star[0] == pytest.approx(e.q_u[0], abs=1e-15) and up.q_star[1] == 0.5
    assert "a maximum (upright) of V_u" in up.equilibrium_note
    again = ctrl.with_setpoint("nearest", q_star_guess=[3.14, 0.0])
    assert again.q_star.tolist() == e.q_star.tolist()
    assert ctrl.with_setpoint("nearest").q_star.tolist() == ctrl.q_star.tolist()


def test_nearest_is_the_nearest_root_even_where_newton_would_jump(wheel):
    # hybr from 1.6 rad (just past pi/2, where the Hessian changes sign) is not the judge:
    # 0 is 1.6 away, pi 1.54 away
    assert pp.nearest_equilibrium(wheel, [1.6, 0.0]).q_u[0] == pytest.approx(np.pi, abs=1e-12)
    assert pp.nearest_equilibrium(wheel, [1.5, 0.0]).q_u[0] == pytest.approx(0.0, abs=1e-12)
    # a continuous joint: the root two turns on, not its copy in (-pi, pi]
    far = pp.nearest_equilibrium(wheel, [4 * np.pi + 0.1, 0.0])
    assert far.q_u[0] == pytest.approx(4 * np.pi, abs=1e-12) and far.kind == "maximum"
    ctrl = pp.PIDPBC(wheel, GAINS, "nearest", q_star_guess=[1.6, 0.0])
    assert ctrl.q_star[0] == pytest.approx(np.pi, abs=1e-12)


def test_nearest_refuses_a_guess_of_the_wrong_size_and_a_robot_without_roots(wheel):
    with pytest.raises(ConfigurationError, match=r"guess has shape \(3,\); expected \(2,\)"):
        pp.nearest_equilibrium(wheel, [0.0, 0.0, 0.0])
    with pytest.raises(ConfigurationError, match="robot must be a pidpbc_pin.Robot"):
        pp.equilibria("inertia_wheel_pendulum")
    # a cart with gravity along its rail: grad V_u = (m_c + m_p) g never vanishes
    rail = pp.Robot.from_urdf(DATA / "namespace_default.urdf", ["pole"], gravity=(9.81, 0, 0))
    table = pp.equilibria(rail)
    assert len(table) == 0 and table.failed == table.starts
    assert "no root of grad V_u within the joint limits" in str(table)
    with pytest.raises(EquilibriumError, match="no assignable equilibrium at q_a"):
        pp.nearest_equilibrium(rail, [0.0, 0.0])


def test_a_flat_direction_is_reported_not_listed_as_roots(cart_pole):
    # the cart unactuated on a level rail: V_u constant along it
    cart = pp.Robot.from_urdf(cart_pole.urdf_xml, ["pole"])
    assert cart.coordinate_names[0] == "cart"
    table = pp.equilibria(cart)
    assert table.flat == ("cart",) and len(table) == 1, str(table)
    assert table[0].kind == "flat" and table[0].q_u.tolist() == [0.0]
    assert "V_u is constant along cart (flat)" in str(table)
    assert str(table[0]).startswith(
        "Equilibrium of robot 'cart_pole': a point where V_u is flat (constant)"
    )
    assert pp.nearest_equilibrium(cart, [0.4, 1.0]).q_star.tolist() == [0.4, 1.0]
    # one flat and one pendulum coordinate: the crane with a sway and the bridge unactuated
    crane = pp.Robot.from_urdf(pp.load_model("overhead_crane").urdf_xml, ["sway2", "trolley"])
    assert crane.coordinate_names[:2] == ("bridge", "sway1")
    table = pp.equilibria(crane)
    assert [e.label for e in table] == ["minimum (hanging)"] and table.flat == ("bridge",)
    assert table[0].flat == ("bridge",) and table[0].eigenvalues.shape == (1,)
    e = pp.nearest_equilibrium(crane, [0.3, 0.2, 0.0, 0.0])
    np.testing.assert_allclose(e.q_star, [0.3, 0.0, 0.0, 0.0], atol=1e-12)


def test_q_a_moves_the_entries_q_star_only(variant):
    table = pp.equilibria(variant, [0.7])
    assert [e.q_star[1] for e in table] == [0.7, 0.7] and table.q_a.tolist() == [0.7]
    base = pp.equilibria(variant)
    assert [e.q_u[0] for e in table] == pytest.approx([e.q_u[0] for e in base], abs=1e-15)


def test_tune_gains_takes_the_guess_of_nearest(variant):
    res = pp.tune_gains(
        variant,
        "nearest",
        {"pendulum": (2.9, 3.4)},
        q_star_guess=[3.14, 0.0],
        samples=16,
        maxiter=2,
        region_samples=32,
    )
    assert res.controller.q_star[0] == pytest.approx(math.pi - DELTA, abs=1e-15)


# ---------------------------------------------------------------------------- the CLI
def _main(capsys, *args: str) -> tuple[int, str, str]:
    try:
        code = cli.main(list(args))
    except SystemExit as exc:  # argparse usage errors
        code = int(exc.code)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def variant_file(tmp_path) -> Path:
    path = tmp_path / "variant.urdf"
    path.write_text(_variant_xml(), encoding="utf-8")
    return path


def test_cli_simulate_near_picks_the_upright_and_says_so(capsys, tmp_path, variant_file):
    argv = [
        "simulate",
        str(variant_file),
        "--gains",
        "ke=2,ka=3,ku=-7,KP=1,KI=2",
        "--t-final",
        "0.05",
        "--out",
        str(tmp_path / "out"),
        "--quiet",
    ]
    code, out, err = _main(capsys, *argv, "--q-star", "nearest", "--near", "3.14", "0")
    assert code == cli.EXIT_OK, err
    picked = re.search(r"q\* = \[([^\]]*)\], a maximum \(upright\) of V_u", out)
    q_star = [float(x) for x in picked.group(1).split(",")]
    assert q_star[0] == pytest.approx(math.pi - DELTA, abs=1e-15) and q_star[1] == 0.0
    code, out, err = _main(capsys, *argv, "--q-star", "nearest", "--near", "3.14")  # q_u only
    assert code == cli.EXIT_OK and "a maximum (upright)" in out, err
    code, out, err = _main(capsys, *argv, "--q-star", "nearest")
    assert code == cli.EXIT_OK, err
    picked = re.search(r"q\* = \[([^,]*), 0\.0\], a minimum \(hanging\)", out)
    assert float(picked.group(1)) == pytest.approx(-DELTA, abs=1e-15)
    code, out, err = _main(capsys, *argv, "--q-star", "0", "0", "--near", "3.14", "0")
    assert code == cli.EXIT_BAD_INPUT
    assert "--near is the guess of --q-star nearest" in err and "Traceback" not in err
    code, out, err = _main(capsys, *argv, "--q-star", "nearest", "--near", "1", "2", "3")
    assert code == cli.EXIT_BAD_INPUT
    assert "--near has 3 numbers; expected 2 (q in the order pendulum, wheel) or 1" in err


def test_cli_tune_accepts_nearest_with_a_guess(capsys, variant_file):
    argv = ["tune", str(variant_file), "--domain", "pendulum=2.9:3.4", "--samples", "16"]
    code, out, err = _main(
        capsys, *argv, "--maxiter", "2", "--q-star", "nearest", "--near", "3.14", "0"
    )
    assert code == cli.EXIT_OK, err
    assert "a maximum (upright) of V_u" in out and "--gains " in out
    code, out, err = _main(capsys, *argv, "--q-star", "0", "0", "--near", "3.14", "0")
    assert code == cli.EXIT_BAD_INPUT and "--near is the guess of --q-star nearest" in err


def test_cli_equilibria_lists_and_picks(capsys, variant_file):
    code, out, err = _main(capsys, "equilibria", str(variant_file))
    assert code == cli.EXIT_OK, err
    assert "minimum (hanging)" in out and "maximum (upright)" in out
    code, out, err = _main(capsys, "equilibria", str(variant_file), "--json")
    assert code == cli.EXIT_OK and len(json.loads(out)["entries"]) == 2
    code, out, err = _main(capsys, "equilibria", str(variant_file), "--near", "3")
    assert code == cli.EXIT_OK and "a maximum (upright) of V_u" in out
    assert re.search(r"q\* = \[3\.14159262\d*, 0\.0\]", out)
    code, out, err = _main(capsys, "equilibria", "inertia_wheel_pendulum", "--q-a", "1", "2")
    assert code == cli.EXIT_BAD_INPUT and "--q-a has 2 numbers; expected 1" in err


def test_cli_equilibria_without_roots_exits_1(capsys, tmp_path, cart_pole):
    # the cart's rail made vertical and the cart unactuated: grad V_u = (m_c + m_p) g
    xml = cart_pole.urdf_xml
    assert xml.count('<axis xyz="1.0 0.0 0.0"/>') == 1
    path = tmp_path / "lift.urdf"
    path.write_text(xml.replace('<axis xyz="1.0 0.0 0.0"/>', '<axis xyz="0.0 0.0 1.0"/>'))
    code, out, err = _main(capsys, "equilibria", str(path), "--actuated", "pole")
    assert code == cli.EXIT_NOT_IN_CLASS, err
    assert "0 assignable q_u* (cart)" in out and "no root of grad V_u" in out


def test_cli_defaults_are_the_librarys():
    assert cli.DEFAULT_STARTS == _equilibrium.STARTS


def test_docstring_examples_run():
    mod = importlib.import_module("pidpbc_pin.analysis.equilibria")  # not the function
    assert mod is not pp.equilibria
    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0, result
