"""MuJoCo as a second physics engine (pidpbc_pin.simulation.mujoco).

MuJoCo is started for real on the bundled URDFs: its mass matrix, bias forces and
accelerations are compared with Pinocchio's, its free and forced motion with the energy
balance computed by Pinocchio, and its sampled-data closed loop with the Pinocchio engine's
at the same control period (inclined cart-pendulum of Sec. 6.2, overhead crane).
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
import textwrap
import warnings

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin.errors import ConfigurationError, GainError, URDFError
from pidpbc_pin.models import bundled_models

mujoco = pytest.importorskip("mujoco", reason="MuJoCo engine tests need pip install .[mujoco]")

from pidpbc_pin.simulation.mujoco import (  # noqa: E402
    MeshWarning,
    MujocoPlant,
    simulate_mujoco,
)

PAPER_GAINS = pp.SEC_6_2.gains  # Sec. 6.2
CRANE_GAINS = pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07)
Q0_CART = np.array([math.radians(20.0), -0.6])
Q0_CRANE = np.array([0.3, -0.2, -0.5, 0.4])

#: relative residual of MuJoCo's M(q) per unit of added inertia: M changes by the floors
#: (min_inertia [kg m^2], min_mass [kg]) times squared lever arms of order 1 m.
TOL_M_PER_FLOOR = 1e3
#: relative residual of the bias forces C(q, v) v + grad V (round-off of two RNE codes).
TOL_BIAS = 1e-12
#: relative residual of the accelerations: the M residual times cond(M) on the samples.
TOL_QDD = 1e-8
#: MuJoCo vs Pinocchio closed loop over 5 s at h = T = 1 ms (RK4 error of MuJoCo).
TOL_LOOP = 1e-9
#: MuJoCo's RK4 and the Pinocchio engine's fixed-step RK4 at the same h: the same scheme,
#: apart only in round-off (and in MuJoCo's inertia floors, relative 1e-12).
TOL_SAME_RK4 = 1e-10


class PD:
    """A user's static PD law on the actuated coordinates (state_size 0)."""

    def __init__(self, robot, kp, kd, q_star=None, singular_beyond=None):
        self.robot = robot
        self.q_star = np.zeros(robot.n) if q_star is None else np.asarray(q_star, float)
        self.state_size = 0
        self.kp, self.kd, self.singular_beyond = kp, kd, singular_beyond

    def initial_state(self, q0, v0):
        return np.zeros(0)

    def control(self, q, v, xi):
        s = self.robot.s
        if self.singular_beyond is not None and abs(q[s]) > self.singular_beyond:
            raise GainError(f"PD undefined at q_a = {q[s]:.3g}")
        return -self.kp * (q[s:] - self.q_star[s:]) - self.kd * v[s:], np.zeros(0)


@pytest.fixture(scope="module")
def cart():
    return pp.load_model("cart_pendulum_incline")


@pytest.fixture(scope="module")
def cart_plant(cart):
    return MujocoPlant(cart, timestep=1e-3)


# ---------------------------------------------------------------------------- the model
def _residuals(robot, plant, samples=48, seed=3):
    lo, hi = robot.default_domain()
    rng = np.random.default_rng(seed)
    worst = {"M": 0.0, "bias": 0.0, "qdd": 0.0}
    for _ in range(samples):
        q = rng.uniform(lo, hi)
        v = rng.uniform(-2.0, 2.0, robot.n)
        tau = rng.uniform(-1.0, 1.0, robot.m)
        M = robot.mass_matrix(q)
        worst["M"] = max(worst["M"], np.abs(plant.mass_matrix(q) - M).max() / np.abs(M).max())
        b = robot.coriolis_matrix(q, v) @ v + robot.potential_gradient(q)
        worst["bias"] = max(
            worst["bias"], np.abs(plant.bias_forces(q, v) - b).max() / np.abs(b).max()
        )
        a = robot.forward_dynamics(q, v, tau)
        worst["qdd"] = max(
            worst["qdd"], np.abs(plant.forward_dynamics(q, v, tau) - a).max() / np.abs(a).max()
        )
    return worst


@pytest.mark.parametrize("name", bundled_models())
def test_mass_matrix_bias_and_accelerations_match_pinocchio(name):
    """M(q) (mj_fullM), C(q, v) v + grad V (qfrc_bias - qfrc_passive, springs included) and
    qdd (qacc) of MuJoCo against Pinocchio's on 48 sampled states. The only model change is
    the floor put on massless links and zero principal moments (MuJoCo refuses them): the M
    residual is proportional to it (100x smaller floors, about 100x smaller residual)."""
    robot = pp.load_model(name)
    big = _residuals(robot, MujocoPlant(robot, min_mass=1e-10, min_inertia=1e-12))
    small = _residuals(robot, MujocoPlant(robot))  # defaults 1e-12 kg, 1e-14 kg m^2
    assert small["M"] <= TOL_M_PER_FLOOR * 1e-12, (name, small)
    assert small["bias"] <= TOL_BIAS, (name, small)
    assert small["qdd"] <= TOL_QDD, (name, small)
    if big["M"] > 1e-13:  # a floor that changes M at all (not for point masses on rails)
        assert 30.0 <= big["M"] / small["M"] <= 300.0, (name, big, small)


def test_floors_are_reported_per_link():
    crane = pp.load_model("overhead_crane")
    plant = MujocoPlant(crane)
    adjusted = {link: (dm, di) for link, dm, di in plant.adjusted_links}
    # the universal joint's intermediate frame has no inertial at all: mass and moments
    assert adjusted["sway1_link"] == (1e-12, 1e-14)
    # the trolley has its 2 kg but zero moments; the payload's moments are kept
    assert adjusted["trolley_link"] == (0.0, 1e-14)
    assert "payload_link" not in adjusted


def test_joint_order_is_mapped_by_name(cart, cart_plant):
    """The paper's q = (pendulum, cart) is the reverse of the URDF's (and MuJoCo's) order."""
    assert cart.coordinate_names == ("pendulum", "cart")
    m = cart_plant.model
    assert [m.joint(j).name for j in range(m.njnt)] == ["cart", "pendulum"]
    cart_plant.reset([0.25, -0.4], [1.5, -2.0])
    np.testing.assert_array_equal(cart_plant.data.qpos, [-0.4, 0.25])
    np.testing.assert_array_equal(cart_plant.data.qvel, [-2.0, 1.5])
    q, v = cart_plant.state()
    np.testing.assert_array_equal(q, [0.25, -0.4])
    np.testing.assert_array_equal(v, [1.5, -2.0])
    cart_plant.set_torque([3.0])
    np.testing.assert_array_equal(cart_plant.data.qfrc_applied, [3.0, 0.0])


def test_continuous_joints_take_any_angle():
    """The inertia-wheel pendulum's joints are continuous (cos, sin in Pinocchio, an angle
    in MuJoCo): angles beyond pi give the same M and bias as Pinocchio's."""
    iwp = pp.load_model("inertia_wheel_pendulum")
    assert set(iwp.joint_kinds) == {"continuous"}
    plant = MujocoPlant(iwp)
    q, v = np.array([7.5, -11.0]), np.array([0.7, 30.0])
    np.testing.assert_allclose(plant.mass_matrix(q), iwp.mass_matrix(q), rtol=1e-11, atol=0)
    b = iwp.coriolis_matrix(q, v) @ v + iwp.potential_gradient(q)
    np.testing.assert_allclose(plant.bias_forces(q, v), b, rtol=1e-12, atol=1e-14)


def test_gravity_comes_from_the_robot():
    moon = pp.Robot.from_urdf(pp.load_model("cart_pole").urdf_xml, gravity=(0.0, 0.0, -1.62))
    plant = MujocoPlant(moon)
    np.testing.assert_array_equal(plant.model.opt.gravity, [0.0, 0.0, -1.62])
    q = np.array([0.4, 0.1])
    np.testing.assert_allclose(
        plant.bias_forces(q, np.zeros(2)), moon.potential_gradient(q), rtol=1e-13, atol=1e-15
    )


def test_springs_come_from_the_robot():
    robot = pp.load_model("two_mass_spring")
    plant = MujocoPlant(robot)
    ((name, spring),) = robot.springs.items()
    jid = plant.model.joint(name).id
    assert plant.model.jnt_stiffness[jid] == spring.stiffness
    q = np.array([0.3, -0.2])
    np.testing.assert_allclose(
        plant.bias_forces(q, np.zeros(2)), robot.potential_gradient(q), rtol=1e-14, atol=1e-15
    )


def test_what_is_turned_off(cart_plant):
    m = cart_plant.model
    off = mujoco.mjtDisableBit
    for flag in (off.mjDSBL_CONTACT, off.mjDSBL_LIMIT, off.mjDSBL_AUTORESET):
        assert m.opt.disableflags & int(flag), flag
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert m.nu == 0  # no actuators: the torque is a generalised force
    np.testing.assert_array_equal(m.dof_damping, 0.0)
    np.testing.assert_array_equal(m.dof_armature, 0.0)
    np.testing.assert_array_equal(m.dof_frictionloss, 0.0)


def test_joint_limits_only_when_asked():
    """The cart's rail ends at 1 m in the URDF: Pinocchio, and MuJoCo by default, ignore it."""
    robot = pp.load_model("cart_pole")
    final = {}
    for limits in (False, True):
        plant = MujocoPlant(robot, joint_limits=limits)
        plant.reset([0.0, 0.9], [0.0, 2.0])
        plant.step([0.0], 0.2)
        final[limits] = plant.q[1]
    assert final[False] > 1.2, final
    assert final[True] <= 1.0 + 1e-2, final


def test_an_example_robot_data_urdf_with_meshes_and_damping():
    """A third-party URDF: example-robot-data's double pendulum, package:// meshes, joint
    damping 0.05 N m s/rad. Its meshes load, M and C v + grad V match Pinocchio's, and the
    URDF's damping is kept (M qdd + C v + grad V = G tau - D v) unless damping=False
    (then qdd is pin.aba's)."""
    robot = pp.Robot.from_example_robot_data("double_pendulum", actuated=["joint1"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", MeshWarning)
        damped = MujocoPlant(robot)
    undamped = MujocoPlant(robot, damping=False)
    assert damped.model.nmesh >= 1 and damped.dropped_meshes == ()
    np.testing.assert_array_equal(damped.model.dof_damping, [0.05, 0.05])
    np.testing.assert_array_equal(undamped.model.dof_damping, [0.0, 0.0])
    worst = _residuals(robot, damped, samples=16)
    assert worst["M"] <= 1e-13 and worst["bias"] <= TOL_BIAS, worst
    q, v, tau = np.array([0.4, -1.1]), np.array([1.5, -0.7]), np.array([0.3])
    lhs = (
        robot.mass_matrix(q) @ damped.forward_dynamics(q, v, tau)
        + robot.coriolis_matrix(q, v) @ v
        + robot.potential_gradient(q)
    )
    np.testing.assert_allclose(lhs, np.array([0.0, tau[0]]) - 0.05 * v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        undamped.forward_dynamics(q, v, tau),
        robot.forward_dynamics(q, v, tau),
        rtol=1e-12,
        atol=1e-12,
    )


# ---------------------------------------------------------------------------- the motion
def test_free_and_forced_motion_keeps_the_energy_balance(cart):
    """With a constant cart force tau, H(q, v) - tau q_a is a first integral of eq. lagr
    (dH/dt = qdot_a tau): along MuJoCo's RK4 motion, measured with Pinocchio's M and V,
    its drift is RK4's error and shrinks about 16x when h halves."""

    def drift(h):
        plant = MujocoPlant(cart, timestep=h)
        plant.reset([2.5, -0.2], [3.0, 0.5])
        tau = np.array([0.7])

        def first_integral():
            q, v = plant.state()
            return 0.5 * v @ cart.mass_matrix(q) @ v + cart.potential_energy(q) - tau[0] * q[1]

        e0 = first_integral()
        worst = 0.0
        for _ in range(20):
            plant.step(tau, 0.1)
            worst = max(worst, abs(first_integral() - e0))
        assert plant.time == pytest.approx(2.0, abs=1e-12)
        return worst

    d1, d2 = drift(4e-3), drift(2e-3)
    assert d1 <= 1e-6, (d1, d2)
    assert d2 <= d1 / 8.0, (d1, d2)


def test_step_rejects_bad_arguments(cart_plant):
    with pytest.raises(ConfigurationError, match="whole number of physics steps"):
        cart_plant.step([0.0], 1.5e-3)
    with pytest.raises(ConfigurationError, match=r"tau has shape \(2,\); expected \(1,\)"):
        cart_plant.step([0.0, 1.0])
    with pytest.raises(ConfigurationError, match="non-finite"):
        cart_plant.reset([0.0, np.nan])
    with pytest.raises(ConfigurationError, match="timestep"):
        MujocoPlant(pp.load_model("cart_pole"), timestep=0.0)
    with pytest.raises(ConfigurationError, match="integrator"):
        MujocoPlant(pp.load_model("cart_pole"), integrator="RK45")


# ---------------------------------------------------------------------------- URDF handling
#: a tetrahedron in Wavefront OBJ, a format MuJoCo reads
_OBJ = """v 0 0 0
v 0.1 0 0
v 0 0.1 0
v 0 0 0.1
f 1 3 2
f 1 2 4
f 1 4 3
f 2 3 4
"""


def _with_mesh(filename):
    xml = pp.load_model("cart_pole").urdf_xml
    box = '<box size="0.3 0.2 0.1"/>'
    assert box in xml
    return xml.replace(box, f'<mesh filename="{filename}"/>')


def test_relative_and_package_meshes_are_resolved(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "cart.obj").write_text(_OBJ)
    path = tmp_path / "cart_pole.urdf"
    path.write_text(_with_mesh("meshes/cart.obj"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", MeshWarning)
        plant = MujocoPlant(pp.Robot.from_urdf(str(path)))
    assert plant.model.nmesh == 1 and plant.dropped_meshes == ()

    share = tmp_path / "share" / "my_robot" / "meshes"
    share.mkdir(parents=True)
    (share / "cart.obj").write_text(_OBJ)
    robot = pp.Robot.from_urdf(
        _with_mesh("package://my_robot/meshes/cart.obj"), package_dirs=[str(tmp_path / "share")]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error", MeshWarning)
        assert MujocoPlant(robot).model.nmesh == 1


def test_missing_mesh_is_dropped_with_a_warning(cart):
    robot = pp.Robot.from_urdf(_with_mesh("package://nowhere/cart.dae"))
    with pytest.warns(MeshWarning, match=r"cart_link.*package://nowhere/cart\.dae"):
        plant = MujocoPlant(robot)
    assert plant.model.nmesh == 0
    assert plant.dropped_meshes == (("cart_link", "package://nowhere/cart.dae"),)
    # the dynamics do not depend on geometry
    ref = MujocoPlant(pp.load_model("cart_pole"))
    q = np.array([0.3, 0.1])
    np.testing.assert_array_equal(plant.mass_matrix(q), ref.mass_matrix(q))


def test_a_urdf_mujoco_rejects_gives_a_urdf_error():
    """A moment tensor breaking the triangle inequality (A + B < C) is not physical. On a
    moving link the Robot refuses it; on a link fixed to its parent (a sensor frame) it is a
    load note, since Pinocchio merges it into the parent body, but MuJoCo keeps the body
    (fusestatic="false") and refuses it: the error names MuJoCo's reason and the link."""
    sensor = (
        '  <link name="sensor_link">\n    <inertial><origin xyz="0 0 0"/><mass value="0.01"/>'
        '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.05"/></inertial>\n'
        '  </link>\n  <joint name="sensor_mount" type="fixed"><parent link="pole_link"/>'
        '<child link="sensor_link"/><origin xyz="0 0 0.1"/></joint>\n</robot>'
    )
    xml = pp.load_model("cart_pole").urdf_xml.replace("</robot>", sensor)
    robot = pp.Robot.from_urdf(xml)
    assert any("sensor_link" in note for note in robot.load_notes)
    with pytest.raises(URDFError, match="MuJoCo rejected the URDF.*A \\+ B >= C") as info:
        MujocoPlant(robot)
    assert info.value.link == "sensor_link"


def test_a_robot_without_urdf_text_is_refused(cart):
    bare = pp.Robot(cart.model, ["cart"])
    with pytest.raises(URDFError, match="not built from a URDF"):
        MujocoPlant(bare)


# ---------------------------------------------------------------------------- optional import
def test_import_pidpbc_pin_does_not_import_mujoco():
    code = textwrap.dedent("""
        import sys
        import pidpbc_pin, pidpbc_pin.simulation, pidpbc_pin.simulation.mujoco
        assert "mujoco" not in sys.modules, "imported"
        print("ok")
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_missing_mujoco_names_the_extra():
    code = textwrap.dedent("""
        import sys
        sys.modules["mujoco"] = None  # what an environment without the package gives
        import pidpbc_pin as pp
        from pidpbc_pin.simulation.mujoco import MujocoPlant
        try:
            MujocoPlant(pp.load_model("cart_pole"))
        except pp.SimulationError as exc:
            print(exc)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    assert "pip install pidpbc_pin[mujoco]" in out.stdout, out.stdout


# ---------------------------------------------------------------------------- the closed loop
def test_simulate_mujoco_holds_the_torque_law_of_each_tick(cart):
    """Sampled at every tick: tau[k] is the law at (q, v, z1)[k], z1 follows the trapezoidal
    rule, qdd is MuJoCo's under the held torque, and t = k T."""
    c = pp.PIDPBC(cart, PAPER_GAINS, np.zeros(2))
    T = 0.01
    tr = simulate_mujoco(
        c, Q0_CART, t_final=0.5, control_period=T, substeps=4, solver=pp.Solver(n_out=51)
    )
    assert tr.success, tr.message
    assert tr.engine == "mujoco" and tr.control_period == T
    assert tr.coordinate_names == cart.coordinate_names
    np.testing.assert_allclose(tr.t, T * np.arange(51), rtol=0, atol=1e-15)
    for k in range(50):
        np.testing.assert_allclose(
            tr.tau[k], c.torque(tr.q[k], tr.v[k], tr.z1[k]), rtol=1e-12, atol=1e-12
        )
        if k + 1 < 50:
            yk, yk1 = c.y_d(tr.q[k], tr.v[k]), c.y_d(tr.q[k + 1], tr.v[k + 1])
            np.testing.assert_allclose(
                tr.z1[k + 1],
                tr.z1[k] + 0.5 * T * (yk + yk1),
                rtol=1e-12,
                atol=1e-14,
                err_msg=f"tick {k + 1}",
            )
        np.testing.assert_allclose(
            tr.qdd[k], cart.forward_dynamics(tr.q[k], tr.v[k], tr.tau[k]), rtol=1e-9, atol=1e-9
        )
    # t_final is not a tick: the last tick's torque and integrator are held to it
    np.testing.assert_array_equal(tr.tau[-1], tr.tau[-2])
    np.testing.assert_array_equal(tr.z1[-1], tr.z1[-2])
    mj = MujocoPlant(cart, timestep=T / 4)  # qdd is MuJoCo's own acceleration
    for k in (0, 17, 50):
        np.testing.assert_allclose(
            tr.qdd[k], mj.forward_dynamics(tr.q[k], tr.v[k], tr.tau[k]), rtol=1e-13, atol=1e-13
        )
    np.testing.assert_allclose(tr.y_d[3], c.y_d(tr.q[3], tr.v[3]), rtol=1e-14)
    assert tr.H_d[5] == pytest.approx(c.lyapunov(tr.q[5], tr.v[5]), rel=1e-14)
    assert tr.nfev == 4 * 4 * 50  # RK4: 4 evaluations per physics step


def test_simulate_engine_mujoco_is_simulate_mujoco(cart):
    c = pp.PIDPBC(cart, PAPER_GAINS, np.zeros(2))
    a = pp.simulate(
        c,
        Q0_CART,
        t_final=0.2,
        solver=pp.Solver(n_out=11),
        feedback=pp.Feedback(control_period=2e-3),
        engine="mujoco",
    )
    b = simulate_mujoco(c, Q0_CART, t_final=0.2, control_period=2e-3, solver=pp.Solver(n_out=11))
    assert a.engine == b.engine == "mujoco"
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.tau, b.tau)


def _compare(c, q0, t_final, T=1e-3, substeps=(1,), n_out=51, ref_steps=1, **kw):
    """max |x_mujoco - x_pinocchio| over the samples, per number of MuJoCo substeps.

    The reference is the Pinocchio engine's sampled-data run, whose fixed-step RK4 takes
    ``ref_steps`` steps a tick (max_step = T / ref_steps).
    """
    feedback = kw.pop("feedback", pp.Feedback())
    ref = pp.simulate(
        c,
        q0,
        t_final=t_final,
        solver=pp.Solver(n_out=n_out, max_step=T / ref_steps),
        feedback=dataclasses.replace(feedback, control_period=T),
        **kw,
    )
    assert ref.success, ref.message
    diffs = []
    for sub in substeps:
        tr = simulate_mujoco(
            c,
            q0,
            t_final=t_final,
            control_period=T,
            substeps=sub,
            solver=pp.Solver(n_out=n_out),
            feedback=feedback,
            **kw,
        )
        assert tr.success, tr.message
        np.testing.assert_allclose(tr.t, ref.t, rtol=0, atol=1e-12)
        diffs.append(max(np.abs(tr.q - ref.q).max(), np.abs(tr.v - ref.v).max()))
        np.testing.assert_allclose(tr.xi, ref.xi, rtol=0, atol=100 * max(diffs[-1], 1e-13))
    return ref, diffs


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "gains", "q0"),
    [("cart_pendulum_incline", PAPER_GAINS, Q0_CART), ("overhead_crane", CRANE_GAINS, Q0_CRANE)],
)
def test_agrees_with_the_pinocchio_engine(name, gains, q0):
    """5 s at T = 1 ms, the same held torques on both engines.

    - Same discretisation: MuJoCo's RK4 at h = T and the Pinocchio engine's fixed-step RK4
      at h = T agree far below their common RK4 error (they are the same scheme on the
      same equations of motion);
    - convergence: against the Pinocchio engine at h = T/8 (RK4 error 4096x smaller), the
      MuJoCo run's difference is its RK4 error: below TOL_LOOP and about 16x smaller at
      h = T/2.
    """
    robot = pp.load_model(name)
    c = pp.PIDPBC(robot, gains, np.zeros(robot.n))
    _, (same,) = _compare(c, q0, 5.0)
    ref, diffs = _compare(c, q0, 5.0, substeps=(1, 2), ref_steps=8)
    assert diffs[0] <= TOL_LOOP, (name, diffs)
    assert diffs[1] <= diffs[0] / 8.0, (name, diffs)
    assert same <= 0.1 * diffs[0], (name, same, diffs)
    # the loop did something: it regulated from q0 towards q* = 0
    assert np.abs(ref.q[-1]).max() <= 0.2 * np.abs(q0).max(), ref.q[-1]


@pytest.mark.parametrize("case", ["static form", "filtered derivative"])
def test_other_forms_of_the_law_as_the_pinocchio_engine(case):
    """The static form (z1 of eq. z11 from q, state_size 0) and the filtered derivative
    (xi = (z1, z2), Tustin on the filter of eq. appdif) on MuJoCo against the Pinocchio
    engine, 1 s at T = 1 ms."""
    if case == "static form":
        robot = pp.load_model("cart_pendulum_incline")
        c, q0, kw = (
            pp.PIDPBC(robot, PAPER_GAINS, np.zeros(2)),
            Q0_CART,
            {"feedback": pp.Feedback(form="static")},
        )
    else:
        robot = pp.load_model("overhead_crane")
        c = pp.PIDPBC(
            robot, CRANE_GAINS, np.zeros(4), derivative="filtered", derivative_filter=(30.0, 30.0)
        )
        q0, kw = Q0_CRANE, {}
    ref, diffs = _compare(c, q0, 1.0, n_out=11, **kw)
    assert diffs[0] <= TOL_SAME_RK4, (case, diffs)
    assert ref.xi.shape[1] == (0 if case == "static form" else 2 * robot.m)


def test_setpoints_noise_saturation_and_disturbance_as_the_pinocchio_engine(cart):
    """The controller side is the Pinocchio engine's: a set-point change at 0.5 s (z1 jumps,
    two samples at the change), seeded measurement noise per tick, saturated torque and a
    constant matched disturbance give the same run to MuJoCo's RK4 error."""
    c = pp.PIDPBC(cart, PAPER_GAINS, np.zeros(2))
    kw = {
        "setpoints": [(0.5, [-0.1])],
        "feedback": pp.Feedback(measurement_noise=(1e-4, 1e-3)),
        "physics": pp.Physics(disturbance=[0.2]),
        "seed": 3,
        "torque_limits": [6.0],
    }
    ref, diffs = _compare(c, Q0_CART, 1.0, n_out=21, **kw)
    assert diffs[0] <= TOL_SAME_RK4, diffs
    assert ref.setpoint_times == (0.5,) and np.count_nonzero(ref.t == 0.5) == 2
    assert ref.torque_saturation.count > 0  # the limit was active


def test_time_varying_disturbance_is_held_per_physics_step(cart):
    """d(t) held over each physics step h at its midpoint value: a second-order error, about
    4x smaller when h halves (MuJoCo's applied force is constant within a step)."""
    c = pp.PIDPBC(cart, PAPER_GAINS, np.zeros(2))
    _, diffs = _compare(
        c,
        Q0_CART,
        0.5,
        T=2e-3,
        substeps=(1, 2),
        n_out=11,
        physics=pp.Physics(disturbance=lambda t: np.array([0.5 * math.sin(20.0 * t)])),
        ref_steps=16,
    )
    assert diffs[0] <= 5e-5, diffs  # measured 1.8e-5 at h = 2 ms
    assert 0.15 <= diffs[1] / diffs[0] <= 0.35, diffs


def test_urdf_damping_as_the_pinocchio_engine():
    """example-robot-data's double pendulum (damping 0.05 N m s/rad) under a user's PD law:
    both engines apply the URDF damping (damping=True) or neither (damping=False)."""
    robot = pp.Robot.from_example_robot_data("double_pendulum", actuated=["joint1"])
    pd = PD(robot, kp=2.0, kd=0.5, q_star=[0.0, 0.5])
    q0 = np.array([0.3, 0.0])
    runs = {}
    for damping in (True, False):
        _, diffs = _compare(pd, q0, 2.0, physics=pp.Physics(damping=damping))
        assert diffs[0] <= TOL_SAME_RK4, (damping, diffs)
        runs[damping] = simulate_mujoco(
            pd, q0, t_final=2.0, solver=pp.Solver(n_out=51), physics=pp.Physics(damping=damping)
        )
    assert np.abs(runs[True].q - runs[False].q).max() > 1e-3  # damping matters here


def test_a_user_controller_runs_on_mujoco():
    """A static PD law (state_size 0) on the cart-pole's cart, pole hanging: the torque is the
    law at each tick and the cart goes to q_a*."""
    robot = pp.load_model("cart_pole")
    pd = PD(robot, kp=20.0, kd=10.0, q_star=[0.0, 0.3])
    tr = simulate_mujoco(
        pd, np.array([math.pi, 0.0]), t_final=8.0, control_period=2e-3, solver=pp.Solver(n_out=81)
    )
    assert tr.success, tr.message
    # the undamped pendulum keeps swinging and shaking the cart about its set point
    assert abs(tr.q[tr.t >= 6.0, 1].mean() - 0.3) <= 1e-2, tr.q[-1]
    ticks = slice(0, -1)  # the last sample, t_final, holds the last tick's torque
    np.testing.assert_allclose(
        tr.tau[ticks, 0], -20.0 * (tr.q[ticks, 1] - 0.3) - 10.0 * tr.v[ticks, 1], rtol=0, atol=1e-12
    )
    assert tr.H_d is None  # not a PID-PBC: no diagnostics


def test_stops_are_reported():
    robot = pp.load_model("cart_pole")
    q0 = np.array([math.pi, 0.01])
    singular = PD(robot, kp=-50.0, kd=0.0, singular_beyond=0.5)  # pushes the cart away
    tr = simulate_mujoco(singular, q0, t_final=5.0, solver=pp.Solver(n_out=11))
    assert tr.status == "singular_gain", tr.message
    assert "PD undefined" in tr.message and tr.t_end < 5.0
    assert abs(tr.q[-1, 1]) > 0.5

    runaway = simulate_mujoco(
        PD(robot, kp=-50.0, kd=0.0),
        q0,
        t_final=5.0,
        solver=pp.Solver(n_out=11, max_state_norm=10.0),
    )
    assert runaway.status == "diverged", runaway.message
    assert "max(|q|, |v|) reached 10" in runaway.message

    class WithMargin(PD):
        stop_status = "singular_gain"

        def stop_margin(self, q, v, xi):
            return 0.2 - abs(q[1])

    margin = simulate_mujoco(
        WithMargin(robot, kp=-50.0, kd=0.0), q0, t_final=5.0, solver=pp.Solver(n_out=11)
    )
    assert margin.status == "singular_gain", margin.message
    # stops at the first tick past 1e-3 of the initial margin 0.19
    assert 0.2 - 0.19e-3 <= abs(margin.q[-1, 1]) <= 0.21, margin.q[-1]


def test_simulate_mujoco_rejects_bad_arguments(cart):
    c = pp.PIDPBC(cart, PAPER_GAINS, np.zeros(2))
    # any t_final and t_eval are accepted (tests/test_mujoco_grid.py)
    with pytest.raises(ConfigurationError, match="substeps"):
        simulate_mujoco(c, Q0_CART, t_final=1.0, substeps=0)
    with pytest.raises(ConfigurationError, match="max_step"):
        simulate_mujoco(c, Q0_CART, t_final=1.0, solver=pp.Solver(max_step=1e-4))
    with pytest.raises(ConfigurationError, match=r"q0 has shape \(3,\)"):
        simulate_mujoco(c, np.zeros(3), t_final=1.0)
    with pytest.raises(ConfigurationError, match="plant"):
        simulate_mujoco(c, Q0_CART, t_final=1.0, plant=pp.load_model("cart_pole"))
    with pytest.raises(ConfigurationError, match="control_period"):
        pp.simulate(c, Q0_CART, t_final=1.0, engine="mujoco")
    with pytest.raises(ConfigurationError, match="record_dissipation"):
        simulate_mujoco(c, Q0_CART, t_final=1.0, solver=pp.Solver(record_dissipation=True))


def test_meshes_outside_the_robots_folders_are_not_read(tmp_path):
    """MuJoCo's compiler reads mesh files itself: one outside the URDF's folder and
    package_dirs (absolute, or a symlink leading out), or above max_mesh_bytes, is left out
    with a warning saying why, as for the visuals."""
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    (outside / "cart.obj").write_text(_OBJ)
    home = tmp_path / "robot"
    home.mkdir()
    (home / "link.obj").symlink_to(outside / "cart.obj")
    for name in (str(outside / "cart.obj"), "link.obj"):
        path = home / "cart_pole.urdf"
        path.write_text(_with_mesh(name))
        with pytest.warns(MeshWarning, match=r"refused: .*outside the allowed folders"):
            plant = MujocoPlant(pp.Robot.from_urdf(str(path)))
        assert plant.model.nmesh == 0 and plant.dropped_meshes == (("cart_link", name),)
    (home / "big.obj").write_text(_OBJ)
    path.write_text(_with_mesh("big.obj"))
    robot = pp.Robot.from_urdf(str(path), max_mesh_bytes=10)
    with pytest.warns(MeshWarning, match=r"refused: .*max_mesh_bytes = 10"):
        assert MujocoPlant(robot).model.nmesh == 0
