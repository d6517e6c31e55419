"""Bundled benchmark models: files, transmissions, visuals, closed forms of M, grad V, V_N."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import models
from pidpbc_pin.errors import PidPbcError, URDFError
from pidpbc_pin.models import MODELS, ModelParameterError, UnknownModelError

REPO = Path(__file__).resolve().parents[1]
URDF_DIR = REPO / "urdf"
NAMES = models.bundled_models()

#: Relative tolerances (to the largest entry of the closed form) of the generic quantities.
M_RTOL = 1e-12
GRADV_RTOL = 1e-12
V_RTOL = 1e-12
#: V_N by adaptive quadrature (epsrel 1e-12) against its closed form.
VN_RTOL = 1e-10
#: Central finite differences of V_N, step VN_FD_STEP [rad or m], against (m_aa^-1 m_au)^T.
VN_FD_STEP = 1e-5
VN_FD_RTOL = 1e-7
SAMPLES = 24

EXPECTED = {
    "cart_pole": (("pole", "cart"), ("cart",)),
    "cart_pendulum_incline": (("pendulum", "cart"), ("cart",)),
    "inertia_wheel_pendulum": (("pendulum", "wheel"), ("wheel",)),
    "overhead_crane": (("sway1", "sway2", "bridge", "trolley"), ("bridge", "trolley")),
    "spherical_pendulum_puck": (("tilt1", "tilt2", "puck_x", "puck_y"), ("puck_x", "puck_y")),
    "two_mass_spring": (("spring", "mass1"), ("mass1",)),
}

#: Non-default parameters, to check that on-the-fly generation honours every parameter.
CUSTOM = {
    "cart_pole": dict(cart_mass=2.3, bob_mass=0.37, length=0.8, gravity=9.7),
    "cart_pendulum_incline": dict(
        pendulum_mass=0.3,
        cart_mass=1.1,
        length=0.4,
        incline=math.radians(35.0),
        gravity=9.80665,
        pivot_height=0.0,
    ),
    "inertia_wheel_pendulum": dict(
        pendulum_mass=0.35,
        pendulum_com=0.11,
        pendulum_inertia=2.5e-3,
        pendulum_length=0.25,
        wheel_mass=0.5,
        wheel_inertia=1.7e-3,
        gravity=9.78,
    ),
    "overhead_crane": dict(
        bridge_mass=7.0,
        trolley_mass=1.5,
        payload_mass=2.5,
        rope_length=0.7,
        payload_inertia=3e-3,
        gravity=9.8,
    ),
    "spherical_pendulum_puck": dict(
        puck_mass=2.0, bob_mass=0.45, length=0.35, bob_inertia=2e-4, gravity=9.79
    ),
    "two_mass_spring": dict(mass1=2.0, mass2=0.7, stiffness=5.0, base_stiffness=3.0),
}


# ---------------------------------------------------------------------------- closed forms
# Each returns (M, grad V, V - V(0), V_N) at q = (q_u, q_a), derived by hand.
def _cart_pole(p, q):
    th = q[0]
    m, Mc, L, g = p.bob_mass, p.cart_mass, p.length, p.gravity
    M = np.array([[m * L**2, m * L * np.cos(th)], [m * L * np.cos(th), Mc + m]])
    dV = np.array([-m * g * L * np.sin(th), 0.0])
    V = m * g * L * (np.cos(th) - 1.0)
    VN = np.array([m * L / (Mc + m) * np.sin(th)])
    return M, dV, V, VN


def _cart_pendulum_incline(p, q):
    """Sec. 6.2 of Romero et al. 2018, verbatim; V_N shifted so that V_N(0) = 0."""
    qu, qa = q
    m, Mc, L, g, psi = p.pendulum_mass, p.cart_mass, p.length, p.gravity, p.incline
    c = np.cos(qu - psi)
    M = np.array([[m * L**2, m * L * c], [m * L * c, Mc + m]])
    dV = np.array([-m * g * L * np.sin(qu), -(Mc + m) * g * np.sin(psi)])
    V = m * g * L * (np.cos(qu) - 1.0) - (Mc + m) * g * np.sin(psi) * qa
    VN = np.array([m * L / (Mc + m) * (np.sin(qu - psi) - np.sin(-psi))])
    return M, dV, V, VN


def _inertia_wheel_pendulum(p, q):
    """Wheel centre of mass at e from its axis: c = a + R_y(th + phi) (e, 0, 0)."""
    th, ph = q
    m1, l1, I1 = p.pendulum_mass, p.pendulum_com, p.pendulum_inertia
    L, m2, I2, g = p.pendulum_length, p.wheel_mass, p.wheel_inertia, p.gravity
    e = p.wheel_com_offset
    Iw = I2 + m2 * e**2
    cross = m2 * L * e * np.sin(ph)
    M = np.array([[I1 + m1 * l1**2 + m2 * L**2 + Iw - 2 * cross, Iw - cross], [Iw - cross, Iw]])
    gc = g * m2 * e * np.cos(th + ph)
    dV = np.array([-g * (m1 * l1 + m2 * L) * np.sin(th) - gc, -gc])
    V = g * (m1 * l1 + m2 * L) * (np.cos(th) - 1.0) - g * m2 * e * np.sin(th + ph)
    VN = np.array([th]) if e == 0.0 else None
    return M, dV, V, VN


def _crane_r(L, q):
    """Payload position from the hoist point, R_x(th1) R_y(th2) (0, 0, -L)."""
    s1, c1, s2, c2 = np.sin(q[0]), np.cos(q[0]), np.sin(q[1]), np.cos(q[1])
    return np.array([-L * s2, L * s1 * c2, -L * c1 * c2])


def _overhead_crane(p, q):
    s1, c1, s2, c2 = np.sin(q[0]), np.cos(q[0]), np.sin(q[1]), np.cos(q[1])
    m, L, Ib, g = p.payload_mass, p.rope_length, p.payload_inertia, p.gravity
    muu = np.diag([m * L**2 * c2**2 + Ib, m * L**2 + Ib])
    mau = m * np.array([[0.0, -L * c2], [L * c1 * c2, -L * s1 * s2]])
    maa = np.diag([p.bridge_mass + p.trolley_mass + m, p.trolley_mass + m])
    M = np.block([[muu, mau.T], [mau, maa]])
    dV = np.array([m * g * L * s1 * c2, m * g * L * c1 * s2, 0.0, 0.0])
    V = -m * g * L * (c1 * c2 - 1.0)
    VN = np.linalg.solve(maa, m * (_crane_r(L, q)[:2] - _crane_r(L, np.zeros(2))[:2]))
    return M, dV, V, VN


def _puck_r(L, q):
    """Bob position from the pivot, R_x(th1) R_y(th2) (0, 0, L)."""
    s1, c1, s2, c2 = np.sin(q[0]), np.cos(q[0]), np.sin(q[1]), np.cos(q[1])
    return np.array([L * s2, -L * s1 * c2, L * c1 * c2])


def _spherical_pendulum_puck(p, q):
    s1, c1, s2, c2 = np.sin(q[0]), np.cos(q[0]), np.sin(q[1]), np.cos(q[1])
    m, L, Ib, g = p.bob_mass, p.length, p.bob_inertia, p.gravity
    muu = np.diag([m * L**2 * c2**2 + Ib, m * L**2 + Ib])
    mau = m * np.array([[0.0, L * c2], [-L * c1 * c2, L * s1 * s2]])
    maa = (p.puck_mass + m) * np.eye(2)
    M = np.block([[muu, mau.T], [mau, maa]])
    dV = np.array([-m * g * L * s1 * c2, -m * g * L * c1 * s2, 0.0, 0.0])
    V = m * g * L * (c1 * c2 - 1.0)
    VN = np.linalg.solve(maa, m * (_puck_r(L, q)[:2] - _puck_r(L, np.zeros(2))[:2]))
    return M, dV, V, VN


def _two_mass_spring(p, q):
    m1, m2, k, ka = p.mass1, p.mass2, p.stiffness, p.base_stiffness
    M = np.array([[m2, m2], [m2, m1 + m2]])
    dV = np.array([k * q[0], ka * q[1]])
    V = 0.5 * k * q[0] ** 2 + 0.5 * ka * q[1] ** 2
    VN = np.array([m2 / (m1 + m2) * q[0]])
    return M, dV, V, VN


CLOSED_FORMS = {
    "cart_pole": _cart_pole,
    "cart_pendulum_incline": _cart_pendulum_incline,
    "inertia_wheel_pendulum": _inertia_wheel_pendulum,
    "overhead_crane": _overhead_crane,
    "spherical_pendulum_puck": _spherical_pendulum_puck,
    "two_mass_spring": _two_mass_spring,
}


def _load(name, variant):
    overrides = {} if variant == "default" else CUSTOM[name]
    robot = pp.load_model(name, **overrides)
    return robot, MODELS[name].parameters(overrides)


def _samples(robot, rng, count=SAMPLES):
    lo, hi = robot.default_domain()
    return [np.zeros(robot.n)] + [rng.uniform(lo, hi) for _ in range(count - 1)]


# ---------------------------------------------------------------------------- files
def test_bundled_names():
    assert NAMES == tuple(EXPECTED)
    assert pp.bundled_models() == NAMES


@pytest.mark.parametrize("name", NAMES)
def test_regenerated_urdf_is_the_shipped_file_byte_for_byte(name):
    generated = getattr(models, name)().encode("utf-8")
    shipped = (URDF_DIR / f"{name}.urdf").read_bytes()
    stale = f"{name}: urdf/{name}.urdf is stale; run python -m pidpbc_pin.models"
    assert generated == shipped, stale
    assert models.urdf_path(name).read_bytes() == shipped


def test_write_all_and_main_reproduce_urdf_dir(tmp_path, capsys):
    written = models.write_all(tmp_path / "a")
    assert [p.name for p in written] == [f"{n}.urdf" for n in NAMES]
    assert models.main(["--out", str(tmp_path / "b")]) == 0
    assert capsys.readouterr().out.split() == [str(tmp_path / "b" / f"{n}.urdf") for n in NAMES]
    for name in NAMES:
        shipped = (URDF_DIR / f"{name}.urdf").read_bytes()
        assert (tmp_path / "a" / f"{name}.urdf").read_bytes() == shipped, name
        assert (tmp_path / "b" / f"{name}.urdf").read_bytes() == shipped, name


def test_shipped_directory_has_only_bundled_models():
    assert sorted(p.stem for p in URDF_DIR.glob("*.urdf")) == sorted(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_loads_with_actuation_from_transmissions(name):
    coords, actuated = EXPECTED[name]
    path = URDF_DIR / f"{name}.urdf"
    root = ET.parse(path).getroot()
    declared = tuple(j.get("name") for t in root.iter("transmission") for j in t.iter("joint"))
    assert declared == actuated
    for robot in (pp.Robot.from_urdf(path), pp.load_model(name)):
        assert robot.coordinate_names == coords, name
        assert robot.actuated_joints == actuated, name
        assert robot.s + robot.m == robot.n == len(coords)


@pytest.mark.parametrize("name", NAMES)
def test_visual_geometry_is_primitive_shapes(name):
    robot = pp.load_model(name)
    root = ET.fromstring(robot.urdf_xml)
    assert root.find(".//mesh") is None
    shapes = [g[0].tag for g in root.iter("geometry")]
    assert shapes and set(shapes) <= {"box", "cylinder", "sphere"}, (name, shapes)
    assert len(robot.visual_model.geometryObjects) == len(shapes), name


def test_incline_is_drawn_on_the_world_link_parallel_to_the_rail():
    root = ET.fromstring(models.cart_pendulum_incline())
    world = root.find("link[@name='world']")
    vis = world.find("visual[@name='incline']")
    assert vis.find("geometry/box") is not None
    rpy = [float(x) for x in vis.find("origin").get("rpy").split()]
    psi = models.CartPendulumInclineParams().incline
    assert rpy[1] == pytest.approx(psi, abs=1e-15)
    axis = [float(x) for x in root.find("joint[@name='cart']/axis").get("xyz").split()]
    np.testing.assert_allclose(axis, [math.cos(psi), 0.0, -math.sin(psi)], atol=1e-15)


def test_cart_moves_down_the_slope_as_q_a_grows():
    robot = pp.load_model("cart_pendulum_incline")
    import pinocchio as pin

    fid = robot.model.getFrameId("cart_link")
    heights = []
    for qa in (-0.5, 0.0, 0.5):
        qp = robot.configuration(np.array([0.0, qa]))
        pin.framesForwardKinematics(robot.model, robot.data, qp)
        heights.append(robot.data.oMf[fid].translation[2])
    assert heights[0] > heights[1] > heights[2]


@pytest.mark.parametrize("name", NAMES)
def test_load_model_reads_the_package_data_or_generates(name):
    assert pp.load_model(name).urdf_xml == models.urdf_path(name).read_text(encoding="utf-8")
    overrides = dict(list(CUSTOM[name].items())[:1])
    robot = pp.load_model(name, **overrides)
    assert robot.urdf_xml == getattr(models, name)(**overrides)
    assert robot.urdf_xml != models.urdf_path(name).read_text(encoding="utf-8")


def test_springs_and_gravity_come_from_the_registry():
    robot = pp.load_model("two_mass_spring", stiffness=7.0, base_stiffness=1.5)
    assert robot.springs["spring"].stiffness == 7.0
    assert robot.springs["mass1"].stiffness == 1.5
    assert "mass1" not in pp.load_model("two_mass_spring").springs
    robot = pp.load_model("cart_pole", gravity=3.0)
    np.testing.assert_array_equal(robot.gravity, [0.0, 0.0, -3.0])


# ---------------------------------------------------------------------------- errors
def test_unknown_model_lists_the_bundled_ones():
    with pytest.raises(UnknownModelError, match="cart_pendulum_incline") as info:
        pp.load_model("cart_pendulum")
    assert isinstance(info.value, URDFError)
    assert info.value.valid_names == NAMES
    assert "'cart_pendulum'" in str(info.value)


def test_unknown_parameter_lists_the_valid_ones():
    with pytest.raises(ModelParameterError, match="'psi'.*unknown.*incline, gravity") as info:
        pp.load_model("cart_pendulum_incline", psi=0.3)
    assert isinstance(info.value, PidPbcError)
    assert "cart_mass" in info.value.valid_parameters
    with pytest.raises(ModelParameterError, match="'mass'"):
        models.cart_pole(mass=1.0)


@pytest.mark.parametrize(
    "name, param, value, why",
    [
        ("cart_pole", "bob_mass", -0.1, "> 0"),
        ("overhead_crane", "rope_length", 0.0, "> 0"),
        ("overhead_crane", "payload_inertia", -1e-3, ">= 0"),
        ("inertia_wheel_pendulum", "wheel_mass", float("nan"), "finite"),
        ("two_mass_spring", "stiffness", "stiff", "number"),
    ],
)
def test_invalid_parameter_values(name, param, value, why):
    with pytest.raises(ModelParameterError, match=f"'{param}'.*{why}"):
        pp.load_model(name, **{param: value})


# ---------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("variant", ["default", "custom"])
@pytest.mark.parametrize("name", NAMES)
def test_mass_matrix_and_potential_match_closed_forms(name, variant, rng, record_property):
    robot, p = _load(name, variant)
    V0 = robot.potential_energy(np.zeros(robot.n))
    worst = {"M": 0.0, "gradV": 0.0, "V": 0.0}
    for q in _samples(robot, rng):
        M_ref, dV_ref, V_ref, _ = CLOSED_FORMS[name](p, q)
        M = robot.mass_matrix(q)
        dV = robot.potential_gradient(q)
        V = robot.potential_energy(q) - V0
        m_scale = np.max(np.abs(M_ref))
        v_scale = max(np.max(np.abs(dV_ref)), 1e-300)
        worst["M"] = max(worst["M"], np.max(np.abs(M - M_ref)) / m_scale)
        worst["gradV"] = max(worst["gradV"], np.max(np.abs(dV - dV_ref)) / v_scale)
        worst["V"] = max(worst["V"], abs(V - V_ref) / v_scale)
        np.testing.assert_allclose(
            M, M_ref, rtol=0, atol=M_RTOL * m_scale, err_msg=f"{name} ({variant}): M at q={q}"
        )
        np.testing.assert_allclose(
            dV,
            dV_ref,
            rtol=0,
            atol=GRADV_RTOL * v_scale,
            err_msg=f"{name} ({variant}): grad V at q={q}",
        )
        assert abs(V - V_ref) <= V_RTOL * v_scale, f"{name} ({variant}): V at q={q}"
    record_property("closed_form_residuals", worst)
    print(f"{name} ({variant}): closed-form relative residuals {worst}")


def test_incline_matches_the_papers_closed_form_at_the_papers_initial_state():
    """q(0) = (20 deg, -0.6 m) of Sec. 6.2: M and grad V exactly as printed in the paper."""
    robot = pp.load_model("cart_pendulum_incline")
    p = models.CartPendulumInclineParams()
    q = np.array([math.radians(20.0), -0.6])
    M_ref, dV_ref, _, _ = _cart_pendulum_incline(p, q)
    np.testing.assert_allclose(robot.mass_matrix(q), M_ref, rtol=M_RTOL)
    np.testing.assert_allclose(robot.potential_gradient(q), dV_ref, rtol=GRADV_RTOL)
    # At q_u = psi the coupling m l cos(q_u - psi) is maximal, m l.
    M = robot.mass_matrix(np.array([p.incline, 0.0]))
    assert M[0, 1] == pytest.approx(p.pendulum_mass * p.length, rel=M_RTOL)


@pytest.mark.parametrize("offset", [0.02, -0.035])
def test_wheel_com_offset_makes_mass_matrix_depend_on_q_a(offset, rng):
    robot = pp.load_model("inertia_wheel_pendulum", wheel_com_offset=offset)
    p = MODELS["inertia_wheel_pendulum"].parameters({"wheel_com_offset": offset})
    V0 = robot.potential_energy(np.zeros(2))
    for q in _samples(robot, rng):
        M_ref, dV_ref, V_ref, _ = _inertia_wheel_pendulum(p, q)
        np.testing.assert_allclose(
            robot.mass_matrix(q), M_ref, rtol=0, atol=M_RTOL * np.max(np.abs(M_ref)), err_msg=str(q)
        )
        scale = np.max(np.abs(dV_ref))
        np.testing.assert_allclose(
            robot.potential_gradient(q), dV_ref, rtol=0, atol=GRADV_RTOL * scale, err_msg=str(q)
        )
        assert abs(robot.potential_energy(q) - V0 - V_ref) <= V_RTOL * scale
    M_a = robot.mass_matrix(np.array([0.3, 0.0]))
    M_b = robot.mass_matrix(np.array([0.3, np.pi / 2]))
    jump = abs(M_a[0, 1] - M_b[0, 1])
    assert jump == pytest.approx(p.wheel_mass * p.pendulum_length * abs(offset), rel=1e-12)
    centred = pp.load_model("inertia_wheel_pendulum")
    np.testing.assert_array_equal(
        centred.mass_matrix(np.array([0.3, 0.0])), centred.mass_matrix(np.array([0.3, 1.2]))
    )


@pytest.mark.parametrize("variant", ["default", "custom"])
@pytest.mark.parametrize("name", NAMES)
def test_coupling_potential_matches_closed_form_and_its_gradient(
    name, variant, rng, record_property
):
    robot, p = _load(name, variant)
    s = robot.s
    worst_vn = worst_fd = 0.0
    for q in _samples(robot, rng, count=8):
        q = q.copy()
        q[s:] = 0.0
        _, _, _, VN_ref = CLOSED_FORMS[name](p, q)
        VN = robot.coupling_potential(q[:s])
        gram = robot.coupling_matrix(q)  # m_aa^-1 m_au, (m, s)
        scale = max(np.max(np.abs(gram)), 1e-300)
        worst_vn = max(worst_vn, np.max(np.abs(VN - VN_ref)) / scale)
        np.testing.assert_allclose(
            VN,
            VN_ref,
            rtol=0,
            atol=VN_RTOL * scale,
            err_msg=f"{name} ({variant}): V_N at q_u={q[:s]}",
        )
        jac = np.empty((robot.m, s))
        for i in range(s):
            dq = np.zeros(s)
            dq[i] = VN_FD_STEP
            jac[:, i] = (
                robot.coupling_potential(q[:s] + dq) - robot.coupling_potential(q[:s] - dq)
            ) / (2 * VN_FD_STEP)
        worst_fd = max(worst_fd, np.max(np.abs(jac - gram)) / scale)
        np.testing.assert_allclose(
            jac,
            gram,
            rtol=0,
            atol=VN_FD_RTOL * scale,
            err_msg=f"{name} ({variant}): grad V_N at q_u={q[:s]}",
        )
    np.testing.assert_array_equal(robot.coupling_potential(np.zeros(s)), np.zeros(robot.m))
    record_property("V_N_residuals", {"closed_form": worst_vn, "fd_gradient": worst_fd})
    print(f"{name} ({variant}): V_N residual {worst_vn:.2e}, FD gradient residual {worst_fd:.2e}")


def test_papers_unshifted_V_N_differs_by_a_constant():
    """The paper prints V_N = m l/(M_c+m) sin(q_u - psi); V_N(0) = 0 needs - sin(-psi)."""
    robot = pp.load_model("cart_pendulum_incline")
    p = models.CartPendulumInclineParams()
    k = p.pendulum_mass * p.length / (p.cart_mass + p.pendulum_mass)
    for qu in (-1.0, 0.4, 2.5):
        printed = k * np.sin(qu - p.incline)
        diff = robot.coupling_potential(np.array([qu]))[0] - printed
        assert diff == pytest.approx(k * np.sin(p.incline), rel=1e-10)
