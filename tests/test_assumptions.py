"""check_assumptions: verdicts on known robots, residual definitions, report, domain, seeds."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin.assumptions import (
    IN_CLASS,
    TOL_EXACT,
    TOL_RANK,
    AssumptionReport,
    length_scale,
)
from pidpbc_pin.errors import ConfigurationError, NotInClassError

#: Samples per check in these tests (the verdicts below do not depend on it).
SAMPLES = 64
#: Central finite-difference step [rad] and the agreement expected with the analytical
#: derivatives behind a residual (truncation error ~ step^2).
FD_STEP = 1e-5
FD_RTOL = 1e-6
#: A residual "at round-off level": what an exact identity leaves in float64.
ROUNDOFF = 1e-13
ORDER = ("A1", "A2", "A3", "A4", "A6", "A8", "A9")


# --------------------------------------------------------------------------- URDFs
def _inertial(mass: float, xyz: str = "0 0 0", i: float = 1e-3) -> str:
    return (
        f'<inertial><origin xyz="{xyz}"/><mass value="{mass}"/>'
        f'<inertia ixx="{i}" ixy="0" ixz="0" iyy="{i}" iyz="0" izz="{i}"/></inertial>'
    )


def cart_pole_urdf(cart_limits: tuple[float, float] | None = (-2.0, 2.0)) -> str:
    """Cart on a slider along x (limits optional), pole hinged about y, COM 0.5 m up."""
    limit = (
        f'<limit lower="{cart_limits[0]}" upper="{cart_limits[1]}" effort="100" velocity="10"/>'
        if cart_limits is not None
        else '<limit effort="100" velocity="10"/>'  # lower = upper = 0: no limits
    )
    return f"""<robot name="cart_pole_test">
  <link name="world"/>
  <link name="cart">{_inertial(1.0)}</link>
  <link name="pole">{_inertial(0.2, "0 0 0.5", 0.0167)}</link>
  <joint name="cart_slide" type="prismatic"><parent link="world"/><child link="cart"/>
    <axis xyz="1 0 0"/>{limit}</joint>
  <joint name="pole_hinge" type="continuous"><parent link="cart"/><child link="pole"/>
    <axis xyz="0 1 0"/></joint>
</robot>"""


CART_DOUBLE_POLE = f"""<robot name="cart_double_pole">
  <link name="world"/>
  <link name="cart">{_inertial(1.0)}</link>
  <link name="pole1">{_inertial(0.3, "0 0 0.4", 0.01)}</link>
  <link name="pole2">{_inertial(0.2, "0 0 0.3", 0.005)}</link>
  <joint name="cart_slide" type="prismatic"><parent link="world"/><child link="cart"/>
    <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="100" velocity="10"/></joint>
  <joint name="hinge1" type="continuous"><parent link="cart"/><child link="pole1"/>
    <axis xyz="0 1 0"/></joint>
  <joint name="hinge2" type="continuous"><parent link="pole1"/><child link="pole2"/>
    <origin xyz="0 0 0.8"/><axis xyz="0 1 0"/></joint>
</robot>"""


@pytest.fixture(scope="module")
def cart_pole() -> pp.Robot:
    return pp.Robot.from_urdf(cart_pole_urdf(), actuated=["cart_slide"])


@pytest.fixture(scope="module")
def dp_joint1() -> pp.Robot:
    return pp.Robot.from_example_robot_data("double_pendulum", actuated=["joint1"])


@pytest.fixture(scope="module")
def dp_joint2() -> pp.Robot:
    return pp.Robot.from_example_robot_data("double_pendulum", actuated=["joint2"])


def _failed_names(report: AssumptionReport) -> set[str]:
    return {r.name for r in report.failed()}


# --------------------------------------------------------------------------- verdicts
def test_double_pendulum_joint1_actuated_fails_A3_passes_A2(dp_joint1):
    rep = pp.check_assumptions(dp_joint1, samples=SAMPLES)
    # M depends on q2 only (q1 rotates the whole robot): A2 holds exactly with q_a = q1.
    assert rep["A2"].holds and rep["A2"].residual < ROUNDOFF, rep["A2"]
    # m_aa = M_11 depends on q2.
    assert not rep["A3"].holds and rep["A3"].residual > 0.1, rep["A3"]
    assert not rep.in_class
    assert "joint2" in rep["A3"].message


def test_double_pendulum_joint2_actuated_fails_A2_passes_A3(dp_joint2):
    rep = pp.check_assumptions(dp_joint2, samples=SAMPLES)
    assert not rep["A2"].holds and rep["A2"].residual > 0.1, rep["A2"]
    assert "joint2" in rep["A2"].message
    # m_aa = M_22 = I_2 + m_2 c_2^2 is constant.
    assert rep["A3"].holds and rep["A3"].residual < ROUNDOFF, rep["A3"]


@pytest.mark.parametrize("actuated", ["joint1", "joint2"])
def test_double_pendulum_has_potential_coupling_fails_A4(actuated):
    robot = pp.Robot.from_example_robot_data("double_pendulum", actuated=[actuated])
    rep = pp.check_assumptions(robot, samples=SAMPLES)
    # V contains m_2 g c_2 cos(q1 + q2): the cross Hessian is not zero.
    assert not rep["A4"].holds and rep["A4"].residual > 0.05, rep["A4"]
    assert "V_a + V_u" in rep["A4"].message


def test_handwritten_cart_pole_is_in_class(cart_pole):
    rep = pp.check_assumptions(cart_pole, samples=SAMPLES)
    assert rep.in_class, str(rep)
    for name in IN_CLASS:
        assert rep[name].residual < ROUNDOFF, rep[name]
    assert rep["A8"].holds  # V_a = 0 on a horizontal rail
    rep.raise_if_not_in_class()  # does not raise


def test_A1_and_A6_structural_for_s1(cart_pole):
    rep = pp.check_assumptions(cart_pole, samples=4)
    for name in ("A1", "A6"):
        r = rep[name]
        assert r.holds and r.residual == 0.0 and r.worst_q is None and r.structural, r
        assert "structural" in r.message


def test_cart_double_pole_in_class_A6_numerical_A9_structural():
    robot = pp.Robot.from_urdf(CART_DOUBLE_POLE, actuated=["cart_slide"])
    rep = pp.check_assumptions(robot, samples=SAMPLES)
    # m_au = d(m x_com)/dq_u is a gradient: A6 holds, numerically (s = 2), to round-off.
    assert rep.in_class, str(rep)
    assert not rep["A6"].structural and rep["A6"].residual < ROUNDOFF, rep["A6"]
    # s = 2 > m = 1: A9 fails structurally.
    a9 = rep["A9"]
    assert not a9.holds and a9.structural and a9.residual == 0.0 and a9.worst_q is None, a9
    assert "s = 2" in a9.message and "rank" in a9.message


def test_A6_fails_for_ur5_with_the_base_actuated():
    robot = pp.Robot.from_example_robot_data("ur5", actuated=["shoulder_pan_joint"])
    rep = pp.check_assumptions(robot, samples=16)
    assert rep["A2"].holds  # the first joint never changes M
    assert not rep["A6"].holds and rep["A6"].residual > 0.1, rep["A6"]
    assert not rep["A9"].holds and rep["A9"].structural  # s = 5 > m = 1


def test_spring_on_actuated_joint_fails_A8_incline_passes():
    spring = pp.Robot.from_urdf(
        cart_pole_urdf(), actuated=["cart_slide"], springs={"cart_slide": 30.0}
    )
    rep = pp.check_assumptions(spring, samples=SAMPLES)
    assert rep.in_class  # a spring on q_a keeps V separable
    assert not rep["A8"].holds and rep["A8"].residual > 0.1, rep["A8"]
    assert rep["A8"].worst_q[0] == 0.0  # evaluated at (0, q_a)

    psi = math.radians(20.0)
    g = 9.81
    incline = pp.Robot.from_urdf(
        cart_pole_urdf(),
        actuated=["cart_slide"],
        gravity=(g * math.sin(psi), 0.0, -g * math.cos(psi)),
    )
    rep = pp.check_assumptions(incline, samples=SAMPLES)
    assert rep.in_class, str(rep)
    assert rep["A8"].holds and rep["A8"].residual < ROUNDOFF, rep["A8"]


def test_free_unactuated_slider_with_gravity_fails_A4_bounded_below():
    urdf = cart_pole_urdf(cart_limits=None)
    tilted = (-9.81, 0.0, 0.0)  # gravity along the rail
    robot = pp.Robot.from_urdf(urdf, actuated=["pole_hinge"], gravity=tilted)
    rep = pp.check_assumptions(robot, samples=16)
    assert not rep["A4"].holds and "unbounded below" in rep["A4"].message, rep["A4"]
    assert "cart_slide" in rep["A4"].message
    # The same rail with finite limits, or with a spring, bounds V_u below.
    limited = pp.Robot.from_urdf(cart_pole_urdf(), actuated=["pole_hinge"], gravity=tilted)
    sprung = pp.Robot.from_urdf(
        urdf, actuated=["pole_hinge"], gravity=tilted, springs={"cart_slide": 5.0}
    )
    for other in (limited, sprung):
        r = pp.check_assumptions(other, samples=16)["A4"]
        assert "unbounded" not in r.message, r


def test_horizontal_free_slider_is_bounded_below():
    robot = pp.Robot.from_urdf(cart_pole_urdf(cart_limits=None), actuated=["pole_hinge"])
    r = pp.check_assumptions(robot, samples=16)["A4"]
    assert r.holds and "'cart_slide'" in r.message, r  # checked, and V_u flat along it


def test_A9_rank_loss_located_for_cart_pole(cart_pole):
    rep = pp.check_assumptions(cart_pole, samples=SAMPLES)
    assert not rep["A9"].holds and rep["A9"].sense == ">=", rep["A9"]
    assert "both parts fail" in rep["A9"].message
    # m_au = m l cos(theta) vanishes at theta = pi/2, strictly inside (0.5, 3); a stiff
    # spring on the pole makes V_u convex there, so only the rank part fails and the
    # bisection between samples of opposite det m_au finds the zero.
    sprung = pp.Robot.from_urdf(
        cart_pole_urdf(), actuated=["cart_slide"], springs={"pole_hinge": 10.0}
    )
    a9 = pp.check_assumptions(sprung, samples=SAMPLES, domain={"pole_hinge": (0.5, 3.0)})["A9"]
    assert not a9.holds and "rank part fails" in a9.message and "bisection" in a9.message, a9
    assert a9.worst_q[0] == pytest.approx(math.pi / 2, abs=1e-9)
    assert a9.residual < TOL_RANK
    # Upright half-plane: m_au != 0 and the Hessian of V_u = m g l cos(theta) is negative.
    ok = pp.check_assumptions(cart_pole, samples=SAMPLES, domain={"pole_hinge": (-1.0, 1.0)})
    assert ok["A9"].holds and ok["A9"].residual > TOL_RANK, ok["A9"]
    assert "negative definite" in ok["A9"].message


def test_A9_injectivity_fails_when_V_u_is_flat():
    robot = pp.Robot.from_urdf(cart_pole_urdf(), actuated=["cart_slide"], gravity=(0, 0, 0))
    rep = pp.check_assumptions(robot, samples=16, domain={"pole_hinge": (-1.0, 1.0)})
    assert not rep["A9"].holds and "not injective" in rep["A9"].message, rep["A9"]
    assert rep.in_class  # zero gravity: V = 0 splits trivially


# --------------------------------------------------------------------------- residuals
def _fd_mass_derivative(robot: pp.Robot, q: np.ndarray, k: int) -> np.ndarray:
    e = np.zeros(robot.n)
    e[k] = FD_STEP
    return (robot.mass_matrix(q + e) - robot.mass_matrix(q - e)) / (2 * FD_STEP)


def test_A2_A3_residuals_match_finite_differences(dp_joint1, dp_joint2):
    # All-revolute robot: the scaling is the identity, residuals are per radian.
    rep = pp.check_assumptions(dp_joint2, samples=SAMPLES)
    q = rep["A2"].worst_q
    M = dp_joint2.mass_matrix(q)
    fd = np.linalg.norm(_fd_mass_derivative(dp_joint2, q, 1)) / np.linalg.norm(M)
    assert rep["A2"].residual == pytest.approx(fd, rel=FD_RTOL)

    rep = pp.check_assumptions(dp_joint1, samples=SAMPLES)
    q = rep["A3"].worst_q
    maa = dp_joint1.mass_matrix(q)[1:, 1:]
    fd = max(
        np.linalg.norm(_fd_mass_derivative(dp_joint1, q, k)[1:, 1:]) / np.linalg.norm(maa)
        for k in range(2)
    )
    assert rep["A3"].residual == pytest.approx(fd, rel=FD_RTOL)


def test_A2_residual_in_scaled_coordinates_for_a_prismatic_coordinate():
    robot = pp.Robot.from_urdf(cart_pole_urdf(), actuated=["pole_hinge"])  # q = (cart, pole)
    rep = pp.check_assumptions(robot, samples=SAMPLES)
    L = rep.length_scale
    assert L == pytest.approx(length_scale(robot)) and L == pytest.approx(0.5)
    q = rep["A2"].worst_q
    ell = np.array([L, 1.0])
    Ms = robot.mass_matrix(q) * np.outer(ell, ell)
    dMs = _fd_mass_derivative(robot, q, 1) * np.outer(ell, ell)
    assert rep["A2"].residual == pytest.approx(
        np.linalg.norm(dMs) / np.linalg.norm(Ms), rel=FD_RTOL
    )


SPIN_SLIDER = f"""<robot name="spin_slider">
  <link name="world"/>
  <link name="arm">{_inertial(0.5, "0.25 0 0", 0.02)}</link>
  <link name="slider">{_inertial(0.3, "0 0 0", 0.0)}</link>
  <joint name="spin" type="continuous"><parent link="world"/><child link="arm"/>
    <axis xyz="0 0 1"/></joint>
  <joint name="radial" type="prismatic"><parent link="arm"/><child link="slider"/>
    <axis xyz="1 0 0"/><limit lower="0.1" upper="1.0" effort="10" velocity="1"/></joint>
</robot>"""
SPIN_I = 0.02 + 0.5 * 0.25**2  # arm inertia about the spin axis [kg m^2]
SPIN_M = 0.3  # slider mass [kg]


@pytest.mark.parametrize("actuated", ["radial", "spin"])
def test_prismatic_residuals_against_closed_form(actuated):
    """Spinning arm with a radial slider: M = diag(I + m r^2, m), dM_11/dr = 2 m r. In the
    scaled coordinates r~ = r / L: M~ = diag(I + m r^2, m L^2), dM~_11/dr~ = 2 m r L."""
    robot = pp.Robot.from_urdf(SPIN_SLIDER, actuated=[actuated])
    rep = pp.check_assumptions(robot, samples=SAMPLES)
    L = rep.length_scale
    assert L == pytest.approx(0.25)
    if actuated == "radial":  # q = (spin, radial): M depends on q_a = r, A2 fails
        r = rep["A2"].worst_q[1]
        expected = 2 * SPIN_M * r * L / math.hypot(SPIN_I + SPIN_M * r**2, SPIN_M * L**2)
        assert rep["A2"].residual == pytest.approx(expected, rel=1e-12)
        assert not rep["A2"].holds and rep["A3"].holds
        assert "per L = 0.25 m" in rep["A2"].message
    else:  # q = (radial, spin): m_aa = I + m r^2 varies with q_u = r, A3 fails
        r = rep["A3"].worst_q[0]
        expected = 2 * SPIN_M * r * L / (SPIN_I + SPIN_M * r**2)
        assert rep["A3"].residual == pytest.approx(expected, rel=1e-12)
        assert not rep["A3"].holds and rep["A2"].holds


def test_A6_residual_matches_finite_differences():
    robot = pp.Robot.from_example_robot_data("ur5", actuated=["shoulder_pan_joint"])
    rep = pp.check_assumptions(robot, samples=16)
    q = rep["A6"].worst_q
    s = robot.s
    J = np.empty((robot.m, s, s))
    for k in range(s):
        e = np.zeros(robot.n)
        e[k] = FD_STEP
        J[:, :, k] = (robot.coupling_matrix(q + e) - robot.coupling_matrix(q - e)) / (2 * FD_STEP)
    Gam = robot.coupling_matrix(q)
    fd = max(
        np.linalg.norm(J[i] - J[i].T) / (np.linalg.norm(J[i]) + np.linalg.norm(Gam[i]))
        for i in range(robot.m)
    )
    assert rep["A6"].residual == pytest.approx(fd, rel=1e-5)


def test_residuals_are_invariant_under_mass_and_gravity_scaling():
    """Relative residuals: scaling every mass and inertia by 7 and gravity by 2 changes none."""
    base = pp.Robot.from_urdf(CART_DOUBLE_POLE, actuated=["hinge2"])

    def scale(match: re.Match[str]) -> str:
        return f'{match.group(1)}="{7.0 * float(match.group(2))!r}"'

    heavy_xml = re.sub(r'(value|ixx|iyy|izz)="([0-9.eE+-]+)"', scale, CART_DOUBLE_POLE)
    heavy = pp.Robot.from_urdf(heavy_xml, actuated=["hinge2"], gravity=(0, 0, -2 * 9.81))
    a = pp.check_assumptions(base, samples=16)
    b = pp.check_assumptions(heavy, samples=16)
    for name in ORDER:
        assert b[name].residual == pytest.approx(a[name].residual, rel=1e-10, abs=1e-15), name
        assert b[name].holds == a[name].holds, name


# --------------------------------------------------------------------------- report
def test_report_structure_and_text(dp_joint1):
    rep = pp.check_assumptions(dp_joint1, samples=SAMPLES, seed=3)
    assert [r.name for r in rep.results] == list(ORDER)
    assert rep.samples == SAMPLES and rep.seed == 3
    assert rep.robot_name == "double_pendulum"
    assert rep.coordinate_names == ("joint2", "joint1")
    assert [r.name for r in rep.failed()] == [r.name for r in rep.results if not r.holds]
    assert {"A3", "A4"} <= _failed_names(rep)
    text = str(rep)
    for name in ORDER:
        assert f"\n{name} " in text, name
    assert f"{SAMPLES} seeded samples" in text and "not a proof" in text
    assert "joint2 in [-3.142, 3.142]" in text
    for col in ("assumption", "holds", "residual", "tolerance", "worst q", "message"):
        assert col in text
    with pytest.raises(KeyError, match="A5"):
        rep["A5"]


def test_report_html(dp_joint1):
    rep = pp.check_assumptions(dp_joint1, samples=8)
    page = rep._repr_html_()
    assert page.startswith("<div") and "<table>" in page and page.rstrip().endswith("</div>")
    assert page.count("<tr>") == 1 + len(ORDER)
    assert "not a proof" in page and "8 seeded samples" in page


def test_report_to_dict_round_trips_through_json(dp_joint1):
    rep = pp.check_assumptions(dp_joint1, samples=8)
    d = rep.to_dict()
    back = json.loads(json.dumps(d, allow_nan=False))
    assert back == d
    assert [r["name"] for r in back["results"]] == list(ORDER)
    assert back["in_class"] is False
    assert back["results"][0]["worst_q"] is None
    assert len(back["results"][1]["worst_q"]) == 2


def test_raise_if_not_in_class_names_first_failure(dp_joint1):
    rep = pp.check_assumptions(dp_joint1, samples=8)
    with pytest.raises(NotInClassError, match="A3") as info:
        rep.raise_if_not_in_class()
    assert info.value.assumption == "A3"
    assert info.value.residual == rep["A3"].residual
    assert info.value.tolerance == TOL_EXACT
    np.testing.assert_array_equal(info.value.worst_q, rep["A3"].worst_q)


def test_results_are_read_only(dp_joint1):
    rep = pp.check_assumptions(dp_joint1, samples=4)
    with pytest.raises(ValueError):
        rep["A2"].worst_q[0] = 1.0
    with pytest.raises(ValueError):
        rep.domain[0][0] = 1.0


# --------------------------------------------------------------------------- seeds, domain
def test_same_seed_same_report_other_seed_other_samples(dp_joint1):
    a = pp.check_assumptions(dp_joint1, samples=16, seed=5).to_dict()
    b = pp.check_assumptions(dp_joint1, samples=16, seed=5).to_dict()
    c = pp.check_assumptions(dp_joint1, samples=16, seed=6).to_dict()
    assert a == b
    assert a["results"][2]["worst_q"] != c["results"][2]["worst_q"]


def test_seed_none_is_recorded_and_reproducible(dp_joint1):
    a = pp.check_assumptions(dp_joint1, samples=8, seed=None)
    b = pp.check_assumptions(dp_joint1, samples=8, seed=a.seed)
    assert a.to_dict() == b.to_dict()


def test_custom_box_domain_is_honoured(cart_pole):
    lo = np.array([-0.5, 0.25])
    hi = np.array([0.5, 0.75])
    rep = pp.check_assumptions(cart_pole, samples=32, domain=(lo, hi))
    np.testing.assert_array_equal(rep.domain[0], lo)
    np.testing.assert_array_equal(rep.domain[1], hi)
    for r in rep.results:
        if r.worst_q is not None and r.name not in ("A8", "A9"):
            assert np.all(r.worst_q >= lo) and np.all(r.worst_q <= hi), r
    assert rep["A9"].holds  # |theta| <= 0.5: m_au != 0, V_u concave


def test_dict_domain_overrides_some_coordinates_and_fixes_others(cart_pole):
    rep = pp.check_assumptions(
        cart_pole, samples=16, domain={"pole_hinge": (0.3, 0.3), "cart_slide": (-0.1, 0.2)}
    )
    assert rep.domain[0].tolist() == [0.3, -0.1] and rep.domain[1].tolist() == [0.3, 0.2]
    assert rep["A2"].worst_q[0] == 0.3
    partial = pp.check_assumptions(cart_pole, samples=4, domain={"cart_slide": (0.0, 1.0)})
    default = cart_pole.default_domain()
    assert partial.domain[0][0] == default[0][0] and partial.domain[1][1] == 1.0


@pytest.mark.parametrize(
    "domain, match",
    [
        ((np.zeros(3), np.ones(3)), r"shape \(3,\); expected \(2,\)"),
        ((np.zeros(2),), "1 entries"),
        ((np.zeros(2), np.ones(2), np.ones(2)), "3 entries"),
        (np.zeros((2, 2, 2)), r"shape \(2, 2\); expected \(2,\)"),
        ({"elbow": (0, 1)}, "unknown joint 'elbow'.*'pole_hinge', 'cart_slide'"),
        ({"cart_slide": (0, 1, 2)}, r"'cart_slide' has shape \(3,\)"),
        ({"cart_slide": "wide"}, "'cart_slide' must be a pair"),
        ((np.array([0.0, 1.0]), np.array([1.0, 0.0])), r"'cart_slide' \(1 > 0\)"),
        ({"pole_hinge": (0.0, np.inf)}, "finite.*'pole_hinge'"),
        (42, "domain must be None, a box"),
    ],
)
def test_bad_domains_are_rejected_with_clear_errors(cart_pole, domain, match):
    with pytest.raises(ConfigurationError, match=match):
        pp.check_assumptions(cart_pole, samples=2, domain=domain)


@pytest.mark.parametrize("samples", [0, -3, 2.5, True, "10"])
def test_bad_samples(cart_pole, samples):
    with pytest.raises(ConfigurationError, match="samples must be a positive integer"):
        pp.check_assumptions(cart_pole, samples=samples)


@pytest.mark.parametrize("seed", [-1, 1.5, "0"])
def test_bad_seed(cart_pole, seed):
    with pytest.raises(ConfigurationError, match="seed must be"):
        pp.check_assumptions(cart_pole, samples=2, seed=seed)


def test_not_a_robot():
    with pytest.raises(ConfigurationError, match="expects a pidpbc_pin.Robot"):
        pp.check_assumptions("cart_pole")


# --------------------------------------------------------------------------- bundled models
models = pytest.importorskip("pidpbc_pin.models")


@pytest.mark.parametrize("name", models.bundled_models())
def test_every_bundled_benchmark_is_in_class(name):
    rep = pp.check_assumptions(pp.load_model(name), samples=SAMPLES)
    assert rep.in_class, f"{name}:\n{rep}"
    for a in IN_CLASS:
        assert rep[a].residual < ROUNDOFF, f"{name}: {rep[a]}"


def _wheel_A2(offset: float) -> pp.AssumptionResult:
    robot = pp.load_model("inertia_wheel_pendulum", wheel_com_offset=offset)
    return pp.check_assumptions(robot, samples=SAMPLES)["A2"]


def test_inertia_wheel_offset_boundary():
    """An offset e of the wheel's centre of mass makes M depend on the wheel angle
    (dM_11/dq_a = -2 m_2 l e cos q_a): A2 holds at e = 0 and fails for e > 0 with a residual
    growing linearly in e; just inside and outside the tolerance the verdict flips."""
    at_zero = _wheel_A2(0.0)
    assert at_zero.holds and at_zero.residual < ROUNDOFF, at_zero

    offsets = [1e-6, 1e-5, 1e-4, 1e-3, 1e-2]
    res = np.array([_wheel_A2(e).residual for e in offsets])
    assert np.all(np.diff(res) > 0), res
    slope = res / np.array(offsets)
    assert np.ptp(slope) / slope[0] < 0.01, slope  # linear to 1 % up to e = 1 cm

    e_crit = TOL_EXACT / slope[0]
    inside, outside = _wheel_A2(0.5 * e_crit), _wheel_A2(2.0 * e_crit)
    assert inside.holds and inside.residual == pytest.approx(0.5 * TOL_EXACT, rel=0.02)
    assert not outside.holds and outside.residual == pytest.approx(2 * TOL_EXACT, rel=0.02)
    assert "'wheel'" in outside.message
    assert not _wheel_A2(-2.0 * e_crit).holds


def test_report_repr_is_one_line():
    robot = pp.load_model("cart_pendulum_incline")
    text = repr(pp.check_assumptions(robot, samples=8, seed=0))
    assert "\n" not in text and "in_class=True" in text and "A9=no" in text
