"""Robot: bad inputs, derivatives against finite differences, coordinates, Prop. 1 identities.

Prop. 1 of Romero et al. 2018 (eq. dotha, dothu): along any motion of a system that meets
A1-A4, with u = tau - grad V_a(q_a) (eq. utau),

    dH_u/dt = u^T y_u,    dH_a/dt = u^T y_a,

with y_u, y_a of eq. outlag and H_u, H_a of eq. newstofun1/2. Checked here by simulating
open-loop motions with ``solve_ivp`` and integrating u^T y along with the state.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import pidpbc_pin as pp
from pidpbc_pin import models
from pidpbc_pin.errors import ActuationError, ConfigurationError, URDFError, URDFFileNotFound

#: Central finite differences, step FD_STEP [rad or m]; error O(h^2) plus rounding / h.
FD_STEP = 1e-6
DM_FD_RTOL = 1e-7
GRADV_FD_RTOL = 1e-7
HESS_FD_RTOL = 1e-7
#: Mdot - 2C skew-symmetric and Mdot = C + C^T, relative to |M| |v|^2 (rounding only).
SKEW_RTOL = 1e-12
#: Prop. 1: |H(t) - H(0) - int u^T y dt| over the energy exchanged, with rtol 1e-10.
PROP1_RTOL = 1e-6
#: A violated identity must miss by far more than PROP1_RTOL.
PROP1_VIOLATION = 1e-3

BUNDLED = pp.bundled_models()


# ---------------------------------------------------------------------------- URDF snippets
def _link(name, mass=None, com="0 0 0", inertia=(0.0, 0.0, 0.0)):
    if mass is None:
        return f'<link name="{name}"/>'
    ixx, iyy, izz = inertia
    return (
        f'<link name="{name}"><inertial><origin xyz="{com}"/><mass value="{mass}"/>'
        f'<inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/>'
        "</inertial></link>"
    )


def _joint(name, kind, parent, child, axis="1 0 0", extra=""):
    limit = '<limit lower="-1" upper="1" effort="10" velocity="10"/>'
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<axis xyz="{axis}"/>{limit}{extra}</joint>'
    )


def _robot(*parts):
    return '<?xml version="1.0"?><robot name="test">' + "".join(parts) + "</robot>"


def _cart_pole_xml(bob_mass=0.1, extra_links=(), extra_joints=(), pole_kind="revolute"):
    return _robot(
        _link("world"),
        _link("cart_link", 1.0),
        _link("pole_link", bob_mass, com="0 0 0.5"),
        *extra_links,
        _joint("cart", "prismatic", "world", "cart_link"),
        _joint("pole", pole_kind, "cart_link", "pole_link", axis="0 1 0"),
        *extra_joints,
    )


# ---------------------------------------------------------------------------- (a) bad inputs
def test_missing_file(tmp_path):
    path = tmp_path / "nowhere.urdf"
    with pytest.raises(URDFFileNotFound, match="URDF file not found.*nowhere.urdf") as info:
        pp.Robot.from_urdf(path, actuated=["cart"])
    assert isinstance(info.value, FileNotFoundError)


def test_malformed_xml():
    xml = _cart_pole_xml().replace("</robot>", "<link name='x'></robot>")
    with pytest.raises(URDFError, match="malformed XML"):
        pp.Robot.from_urdf(xml, actuated=["cart"])


def test_root_element_is_not_robot():
    with pytest.raises(URDFError, match=r"root element is <sdf>, expected <robot>"):
        pp.Robot.from_urdf("<sdf><model/></sdf>", actuated=["cart"])


def test_joint_with_missing_parent_link():
    xml = _cart_pole_xml(
        extra_links=[_link("tip", 0.1)],
        extra_joints=[_joint("tip_joint", "revolute", "ghost_link", "tip")],
    )
    with pytest.raises(URDFError, match="joint 'tip_joint'.*parent link 'ghost_link'.*not exist"):
        pp.Robot.from_urdf(xml, actuated=["cart"])


def test_unknown_actuated_joint_lists_the_valid_ones():
    with pytest.raises(
        ActuationError, match=r"unknown actuated joint 'slider'.*valid joints are: 'cart', 'pole'"
    ) as info:
        pp.Robot.from_urdf(_cart_pole_xml(), actuated=["slider"])
    assert info.value.valid_joints == ("cart", "pole")


def test_empty_actuated_set():
    with pytest.raises(ActuationError, match="actuated joints is empty.*'cart', 'pole'"):
        pp.Robot.from_urdf(_cart_pole_xml(), actuated=[])


def test_no_actuated_joints_and_no_transmissions():
    with pytest.raises(ActuationError, match="no <transmission>.*pass actuated"):
        pp.Robot.from_urdf(_cart_pole_xml())


def test_every_joint_actuated():
    with pytest.raises(ActuationError, match=r"every joint is actuated \(2 of 2\).*fully actuated"):
        pp.Robot.from_urdf(_cart_pole_xml(), actuated=["cart", "pole"])


def test_actuated_joint_listed_twice():
    with pytest.raises(ActuationError, match="'cart' is listed twice"):
        pp.Robot.from_urdf(_cart_pole_xml(), actuated=["cart", "cart"])


def test_fixed_joint_cannot_be_actuated():
    xml = _cart_pole_xml(
        extra_links=[_link("sensor", 0.01)],
        extra_joints=[_joint("mount", "fixed", "cart_link", "sensor")],
    )
    with pytest.raises(ActuationError, match="'mount' is fixed"):
        pp.Robot.from_urdf(xml, actuated=["mount"])


@pytest.mark.parametrize(
    "kind, why", [("floating", "6 DOF"), ("planar", "3 DOF"), ("spherical", "3 DOF")]
)
def test_multi_dof_joint_is_outside_the_class(kind, why):
    xml = _cart_pole_xml(
        extra_links=[_link("free_body", 0.5)],
        extra_joints=[_joint("free_joint", kind, "pole_link", "free_body")],
    )
    with pytest.raises(URDFError, match=f"joint 'free_joint' is of type '{kind}'.*{why}") as info:
        pp.Robot.from_urdf(xml, actuated=["cart"])
    assert info.value.joint == "free_joint"


def test_unknown_joint_type():
    with pytest.raises(URDFError, match="joint 'pole' has unknown type 'hinge'"):
        pp.Robot.from_urdf(_cart_pole_xml(pole_kind="hinge"), actuated=["cart"])


def test_free_flyer_example_robot_data_model():
    with pytest.raises(URDFError, match="'solo12' has a floating base.*free-flyer") as info:
        pp.Robot.from_example_robot_data("solo12")
    assert info.value.joint == "root_joint"


def test_unknown_example_robot_data_model_lists_them():
    with pytest.raises(
        URDFError, match="unknown example-robot-data model 'no_such'.*double_pendulum"
    ):
        pp.Robot.from_example_robot_data("no_such")


def test_mimic_joint():
    xml = _cart_pole_xml(
        extra_links=[_link("finger", 0.05, com="0 0 0.1")],
        extra_joints=[
            _joint(
                "finger_joint",
                "revolute",
                "pole_link",
                "finger",
                axis="0 1 0",
                extra='<mimic joint="pole" multiplier="1" offset="0"/>',
            )
        ],
    )
    with pytest.raises(URDFError, match="'finger_joint' is a mimic joint.*outside the class"):
        pp.Robot.from_urdf(xml, actuated=["cart"])


def test_massless_end_link_makes_M_singular_and_is_named():
    xml = _cart_pole_xml(bob_mass=0.0)
    with pytest.raises(
        URDFError, match=r"singular.*joint 'pole' \(child link 'pole_link'\)"
    ) as info:
        pp.Robot.from_urdf(xml, actuated=["cart"])
    assert info.value.joint == "pole" and info.value.link == "pole_link"


def test_point_mass_on_its_own_axis_makes_M_singular():
    """A point mass on the rotation axis: a mass, but no inertia about the axis."""
    xml = _robot(
        _link("world"),
        _link("cart_link", 1.0),
        _link("rotor", 0.5, com="0 0 0"),
        _joint("cart", "prismatic", "world", "cart_link"),
        _joint("spin", "continuous", "cart_link", "rotor", axis="0 0 1"),
    )
    with pytest.raises(URDFError, match="singular.*joint 'spin'.*'rotor'"):
        pp.Robot.from_urdf(xml, actuated=["cart"])


@pytest.mark.parametrize(
    "mass, why", [("-1.0", "mass -1.0.*>= 0"), ("heavy", "non-numeric mass"), ("nan", "finite")]
)
def test_bad_link_mass(mass, why):
    xml = _cart_pole_xml().replace('<mass value="0.1"/>', f'<mass value="{mass}"/>')
    with pytest.raises(URDFError, match=f"link 'pole_link'.*{why}"):
        pp.Robot.from_urdf(xml, actuated=["cart"])


def test_negative_inertia():
    xml = _robot(
        _link("world"),
        _link("cart_link", 1.0),
        _link("pole_link", 0.1, com="0 0 0.5", inertia=(1e-3, -1e-3, 1e-3)),
        _joint("cart", "prismatic", "world", "cart_link"),
        _joint("pole", "revolute", "cart_link", "pole_link", axis="0 1 0"),
    )
    with pytest.raises(URDFError, match="link 'pole_link' has a negative principal moment"):
        pp.Robot.from_urdf(xml, actuated=["cart"])


def test_spring_on_unknown_joint():
    with pytest.raises(ActuationError, match="spring on unknown joint 'hinge'"):
        pp.Robot.from_urdf(_cart_pole_xml(), actuated=["cart"], springs={"hinge": 1.0})


def test_bad_gravity():
    with pytest.raises(ConfigurationError, match="gravity must be 3 finite numbers"):
        pp.Robot.from_urdf(_cart_pole_xml(), actuated=["cart"], gravity=(0.0, -9.81))


@pytest.fixture(scope="module")
def cart_pole():
    return pp.load_model("cart_pole")


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_q(cart_pole, bad):
    with pytest.raises(ConfigurationError, match="q has non-finite entries.*at pole"):
        cart_pole.mass_matrix(np.array([bad, 0.0]))
    with pytest.raises(ConfigurationError, match="v has non-finite entries.*at cart"):
        cart_pole.coriolis_matrix(np.zeros(2), np.array([0.0, bad]))


def test_wrong_length_q(cart_pole):
    with pytest.raises(
        ConfigurationError, match=r"q has shape \(3,\); expected \(2,\).*'pole', 'cart'"
    ):
        cart_pole.mass_matrix(np.zeros(3))
    with pytest.raises(ConfigurationError, match=r"tau has shape \(2,\); expected \(1,\)"):
        cart_pole.forward_dynamics(np.zeros(2), np.zeros(2), np.zeros(2))
    with pytest.raises(ConfigurationError, match=r"q has shape \(2, 1\)"):
        cart_pole.potential_energy(np.zeros((2, 1)))


def test_wrong_length_pinocchio_configuration():
    robot = pp.load_model("inertia_wheel_pendulum")
    with pytest.raises(ConfigurationError, match=r"shape \(2,\); expected \(4,\)"):
        robot.minimal_coordinates(np.zeros(2))


# ---------------------------------------------------------------------------- (b) derivatives
def _derivative_robots():
    robots = {name: pp.load_model(name) for name in BUNDLED}
    robots["inertia_wheel_pendulum(offset)"] = pp.load_model(
        "inertia_wheel_pendulum", wheel_com_offset=0.03
    )
    robots["two_mass_spring(base spring)"] = pp.load_model("two_mass_spring", base_stiffness=3.0)
    robots["erd:double_pendulum"] = pp.Robot.from_example_robot_data(
        "double_pendulum", actuated=["joint1"]
    )
    robots["erd:double_pendulum_continuous"] = pp.Robot.from_example_robot_data(
        "double_pendulum_continuous", actuated=["joint2"]
    )
    return robots


ROBOTS = _derivative_robots()
DERIV_CASES = sorted(ROBOTS)


def _states(robot, rng, count=6, vscale=1.0):
    lo, hi = robot.default_domain()
    return [(rng.uniform(lo, hi), vscale * rng.standard_normal(robot.n)) for _ in range(count)]


def _fd(f, q, h=FD_STEP):
    """Central differences of f at q: array with the derivative index last."""
    cols = []
    for k in range(q.size):
        dq = np.zeros(q.size)
        dq[k] = h
        cols.append((np.asarray(f(q + dq)) - np.asarray(f(q - dq))) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("case", DERIV_CASES)
def test_mass_matrix_derivatives_against_finite_differences(case, rng):
    robot = ROBOTS[case]
    worst = 0.0
    for q, _ in _states(robot, rng):
        D = robot.mass_matrix_derivatives(q)
        D_fd = _fd(robot.mass_matrix, q)
        scale = np.max(np.abs(robot.mass_matrix(q)))
        worst = max(worst, np.max(np.abs(D - D_fd)) / scale)
        np.testing.assert_allclose(
            D, D_fd, rtol=0, atol=DM_FD_RTOL * scale, err_msg=f"{case}: dM/dq at q={q}"
        )
    print(f"{case}: dM/dq vs FD {worst:.2e}")


@pytest.mark.parametrize("case", DERIV_CASES)
def test_potential_gradient_and_hessian_against_finite_differences(case, rng):
    robot = ROBOTS[case]
    for q, _ in _states(robot, rng):
        g = robot.potential_gradient(q)
        H = robot.potential_hessian(q)
        g_fd = _fd(robot.potential_energy, q)
        H_fd = _fd(robot.potential_gradient, q)
        scale_g = max(np.max(np.abs(g)), np.max(np.abs(H)), 1.0)
        np.testing.assert_allclose(
            g, g_fd, rtol=0, atol=GRADV_FD_RTOL * scale_g, err_msg=f"{case}: grad V at q={q}"
        )
        np.testing.assert_allclose(
            H, H_fd, rtol=0, atol=HESS_FD_RTOL * scale_g, err_msg=f"{case}: Hessian of V at q={q}"
        )
        np.testing.assert_allclose(H, H.T, rtol=0, atol=1e-12 * scale_g, err_msg=case)


@pytest.mark.parametrize("case", DERIV_CASES)
def test_Mdot_minus_2C_is_skew_symmetric(case, rng, record_property):
    robot = ROBOTS[case]
    worst_quad = worst_sym = 0.0
    for q, v in _states(robot, rng, count=10, vscale=2.0):
        Mdot = robot.mass_matrix_derivatives(q) @ v
        C = robot.coriolis_matrix(q, v)
        scale = np.max(np.abs(robot.mass_matrix(q))) * float(v @ v)
        quad = abs(float(v @ (Mdot - 2 * C) @ v)) / scale
        sym = np.max(np.abs(Mdot - C - C.T)) * float(np.linalg.norm(v)) / scale
        worst_quad, worst_sym = max(worst_quad, quad), max(worst_sym, sym)
        assert quad <= SKEW_RTOL, f"{case}: v^T (Mdot - 2C) v = {quad:.3g} at q={q}"
        assert sym <= SKEW_RTOL, f"{case}: |Mdot - C - C^T| = {sym:.3g} at q={q}"
    record_property("skew_residuals", {"quadratic": worst_quad, "Mdot=C+C^T": worst_sym})
    print(f"{case}: v^T(Mdot-2C)v {worst_quad:.2e}, Mdot-C-C^T {worst_sym:.2e}")


def test_coriolis_matrix_is_not_trivially_zero():
    robot = ROBOTS["cart_pole"]
    q, v = np.array([0.4, 0.1]), np.array([1.3, -0.2])
    C = robot.coriolis_matrix(q, v)
    p = models.CartPoleParams()
    # Christoffel form for M = [[m l^2, m l cos], [m l cos, M_c + m]]: C[1, 0] = -m l sin(q_u) qd_u.
    assert C[1, 0] == pytest.approx(-p.bob_mass * p.length * np.sin(0.4) * 1.3, rel=1e-12)


# ---------------------------------------------------------------------------- coordinates
def _tangent(robot, q):
    """Pinocchio tangent vector of our minimal coordinates, built from the joint names."""
    dq = np.zeros(robot.model.nv)
    for value, name in zip(q, robot.coordinate_names, strict=True):
        dq[robot.model.joints[robot.model.getJointId(name)].idx_v] = value
    return dq


@pytest.mark.parametrize(
    "case", ["inertia_wheel_pendulum", "erd:double_pendulum_continuous", "cart_pole"]
)
def test_configuration_is_pin_integrate_from_neutral(case, rng):
    robot = ROBOTS[case]
    for q, _ in _states(robot, rng):
        qp = robot.configuration(q)
        expected = pin.integrate(robot.model, pin.neutral(robot.model), _tangent(robot, q))
        np.testing.assert_allclose(qp, expected, rtol=0, atol=1e-15, err_msg=case)
        np.testing.assert_allclose(robot.minimal_coordinates(qp), q, rtol=0, atol=1e-14)


def test_continuous_joints_use_cos_sin_and_wrap_angles():
    robot = ROBOTS["inertia_wheel_pendulum"]
    assert robot.model.nq == 4 and robot.model.nv == 2
    assert robot.joint_kinds == ("continuous", "continuous")
    q = np.array([0.7, -2.9])
    qp = robot.configuration(q)
    np.testing.assert_allclose(
        qp, [np.cos(0.7), np.sin(0.7), np.cos(-2.9), np.sin(-2.9)], atol=1e-15
    )
    q_far = q + np.array([2 * np.pi, -4 * np.pi])
    np.testing.assert_allclose(robot.minimal_coordinates(robot.configuration(q_far)), q, atol=1e-13)
    np.testing.assert_allclose(robot.mass_matrix(q_far), robot.mass_matrix(q), atol=1e-15)


@pytest.mark.parametrize(
    "case, coords",
    [
        ("cart_pole", ("pole", "cart")),
        ("cart_pendulum_incline", ("pendulum", "cart")),
        ("overhead_crane", ("sway1", "sway2", "bridge", "trolley")),
        ("erd:double_pendulum", ("joint2", "joint1")),
        ("erd:double_pendulum_continuous", ("joint1", "joint2")),
    ],
)
def test_coordinate_order_puts_q_u_first(case, coords):
    robot = ROBOTS[case]
    assert robot.coordinate_names == coords
    assert robot.coordinate_names[: robot.s] == robot.unactuated_joints
    assert robot.coordinate_names[robot.s :] == robot.actuated_joints


@pytest.mark.parametrize("case", DERIV_CASES)
def test_quantities_are_pinocchios_permuted(case, rng):
    """M, C, gravity and aba from Robot equal Pinocchio's in its own order, permuted."""
    robot = ROBOTS[case]
    model, data = robot.model, robot.model.createData()
    idx = np.array([model.joints[model.getJointId(c)].idx_v for c in robot.coordinate_names])
    P = np.zeros((robot.n, robot.n))
    P[np.arange(robot.n), idx] = 1.0  # ours = P @ pinocchio's
    for q, v in _states(robot, rng, count=4):
        qp = robot.configuration(q)
        vp = P.T @ v
        M_pin = pin.crba(model, data, qp)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        np.testing.assert_allclose(robot.mass_matrix(q), P @ M_pin @ P.T, rtol=0, atol=1e-14)
        C_pin = pin.computeCoriolisMatrix(model, data, qp, vp)
        np.testing.assert_allclose(robot.coriolis_matrix(q, v), P @ C_pin @ P.T, atol=1e-13)
        g_pin = pin.computeGeneralizedGravity(model, data, qp)
        spring = np.array(
            [
                robot.springs[c].stiffness * q[i] if c in robot.springs else 0.0
                for i, c in enumerate(robot.coordinate_names)
            ]
        )
        np.testing.assert_allclose(robot.potential_gradient(q), P @ g_pin + spring, atol=1e-13)
        tau = rng.standard_normal(robot.m)
        full = np.concatenate([np.zeros(robot.s), tau]) - spring
        a_pin = pin.aba(model, data, qp, vp, P.T @ full)
        np.testing.assert_allclose(robot.forward_dynamics(q, v, tau), P @ a_pin, atol=1e-12)


def test_permutation_is_not_the_identity_where_it_matters():
    assert ROBOTS["cart_pole"].joint_names == ("cart", "pole")
    assert ROBOTS["cart_pole"].coordinate_names == ("pole", "cart")
    M = ROBOTS["cart_pole"].mass_matrix(np.zeros(2))
    p = models.CartPoleParams()
    assert M[0, 0] == pytest.approx(p.bob_mass * p.length**2)
    assert M[1, 1] == pytest.approx(p.cart_mass + p.bob_mass)


# ---------------------------------------------------------------------------- (c) Prop. 1
#: (t_final [s], q0, v0 scale, input amplitude per actuated coordinate [N or N m]).
PROP1_CASES = {
    "cart_pole": (2.0, [0.3, 0.1], 0.5, [2.0]),
    "cart_pendulum_incline": (2.0, [np.deg2rad(20.0), -0.6], 0.5, [0.5]),
    "inertia_wheel_pendulum": (2.0, [0.2, 0.0], 0.5, [0.05]),
    "overhead_crane": (3.0, [0.2, -0.3, 0.1, -0.2], 0.3, [8.0, 3.0]),
    "spherical_pendulum_puck": (0.8, [0.05, -0.08, 0.0, 0.0], 0.2, [1.0, 1.0]),
    "two_mass_spring": (4.0, [0.1, -0.2], 0.3, [1.0]),
}


def _grad_Va(robot, q):
    """grad V_a(q_a) = grad_{q_a} V(0, q_a) (A4)."""
    return robot.potential_gradient(np.concatenate([np.zeros(robot.s), q[robot.s :]]))[robot.s :]


def _prop1_run(robot, case_args, rng, open_loop, smooth_input, subtract_grad_va=True):
    t_final, q0, vscale, amp = case_args
    s = robot.s
    q0 = np.asarray(q0, dtype=float)
    v0 = vscale * rng.standard_normal(robot.n)
    bias = _grad_Va(robot, q0)  # holds the incline's cart against gravity on average
    wiggle = smooth_input(rng, robot.m, amp)

    def tau(t):
        return bias + wiggle(t)

    def flows(t, q, v, tau_now):
        u = tau_now - _grad_Va(robot, q) if subtract_grad_va else tau_now
        y_u, y_a = robot.passive_outputs(q, v)
        return np.array([u @ y_u, u @ y_a])

    sim = open_loop(robot, q0, v0, tau, t_final, quadratures=flows, n_quad=2)
    H = np.array([robot.storage_functions(q, v) for q, v in zip(sim.q, sim.v, strict=True)])
    dH = H - H[0]
    exchanged = float(np.max(np.abs(dH[:, 0]) + np.abs(dH[:, 1])))
    err_u = float(np.max(np.abs(dH[:, 0] - sim.w[:, 0]))) / exchanged
    err_a = float(np.max(np.abs(dH[:, 1] - sim.w[:, 1]))) / exchanged
    assert np.all(np.abs(sim.q[:, :s]) < 3 * np.pi), "motion left the sampled region"
    return err_u, err_a, exchanged, sim


@pytest.mark.parametrize("name", BUNDLED)
def test_prop1_storage_identities_along_open_loop_motion(
    name, rng, open_loop, smooth_input, record_property
):
    robot = pp.load_model(name)
    err_u, err_a, exchanged, sim = _prop1_run(
        robot, PROP1_CASES[name], rng, open_loop, smooth_input
    )
    flow_u = float(np.max(np.abs(sim.w[:, 0])))
    record_property("prop1", {"dHu": err_u, "dHa": err_a, "energy_exchanged": exchanged})
    print(
        f"{name}: Prop. 1 |dH_u - int u^T y_u| / E = {err_u:.2e}, "
        f"|dH_a - int u^T y_a| / E = {err_a:.2e}, E = {exchanged:.3g} J, nfev = {sim.nfev}"
    )
    assert flow_u > 1e-2 * exchanged, f"{name}: u^T y_u hardly moves; the test would be vacuous"
    assert err_u <= PROP1_RTOL, f"{name}: dH_u/dt = u^T y_u violated, {err_u:.3g}"
    assert err_a <= PROP1_RTOL, f"{name}: dH_a/dt = u^T y_a violated, {err_a:.3g}"


def test_prop1_fails_without_the_preliminary_feedback(rng, open_loop, smooth_input):
    """With u = tau instead of tau - grad V_a (eq. utau), the incline's identities break."""
    robot = pp.load_model("cart_pendulum_incline")
    err_u, err_a, _, _ = _prop1_run(
        robot,
        PROP1_CASES["cart_pendulum_incline"],
        rng,
        open_loop,
        smooth_input,
        subtract_grad_va=False,
    )
    print(f"incline with u = tau: errors {err_u:.2e}, {err_a:.2e}")
    assert max(err_u, err_a) > PROP1_VIOLATION


@pytest.mark.parametrize("offset, holds", [(0.0, True), (0.03, False)])
def test_prop1_fails_when_A2_fails(offset, holds, rng, open_loop, smooth_input):
    """An off-axis wheel mass makes M depend on q_a (A2 fails): the identities break.

    Without gravity V = 0, so A4 holds either way and only A2 decides.
    """
    robot = pp.load_model("inertia_wheel_pendulum", wheel_com_offset=offset, gravity=0.0)
    err_u, err_a, _, _ = _prop1_run(
        robot, PROP1_CASES["inertia_wheel_pendulum"], rng, open_loop, smooth_input
    )
    print(f"inertia wheel, g = 0, wheel_com_offset = {offset} m: errors {err_u:.2e}, {err_a:.2e}")
    if holds:
        assert max(err_u, err_a) <= PROP1_RTOL
    else:
        assert max(err_u, err_a) > PROP1_VIOLATION


@pytest.mark.parametrize("kind", ["plain", "springs", "continuous"])
def test_last_pinocchio_terms_reads_back_the_last_pass(kind):
    """What ``pinocchio_terms`` returned, read back from ``robot.data`` (no computation)
    after crba, Coriolis and gravity at (q, v); the spring force at q."""
    base = pp.load_model("cart_pole")
    act = list(base.actuated_joints)
    xml = base.urdf_xml
    if kind == "continuous":
        xml = xml.replace('type="revolute"', 'type="continuous"')
    springs = {act[0]: 3.0} if kind == "springs" else None
    robot = pp.Robot.from_urdf(xml, actuated=act, springs=springs)
    q, v = np.array([0.4, -0.3]), np.array([0.7, 1.1])
    fresh = [np.array(a) for a in robot.pinocchio_terms(q, v)]
    back = robot.last_pinocchio_terms(q)
    for name, a, b in zip(("M upper", "C", "g", "spring"), fresh, back, strict=True):
        np.testing.assert_array_equal(b, a, err_msg=f"{kind}: {name}")
    robot.pinocchio_terms(q + 0.2, v)  # another pass: the buffers follow it
    assert not np.array_equal(robot.last_pinocchio_terms(q)[0], fresh[0])
