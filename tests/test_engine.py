"""The simulation engine beyond the PID-PBC: any controller of the protocol, a plant that is
not the model (damping, disturbance, noise, saturation, velocity limits), option checks.

Robots are the bundled benchmarks; the PID-PBC cases use the Sec. 6.2 gains of Romero et
al. 2018 on the inclined cart-pendulum (k_e = 5, k_a = 50, k_u = -500, K_P = 1, K_I = 2,
K_D = 0.1).
"""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from option_groups import grouped

import pidpbc_pin as pp
from pidpbc_pin.errors import ConfigurationError
from pidpbc_pin.simulation import Controller, check_controller

PAPER_GAINS = pp.SEC_6_2.gains  # Sec. 6.2
Q0 = np.array([math.radians(20.0), -0.6])

#: energy balance E(t) - E(0) + int qdot^T D qdot dt, relative to E's swing (rtol 1e-10 run)
TOL_ENERGY = 1e-7
#: equilibrium offset under a constant disturbance vs its closed form [m]
TOL_OFFSET = 1e-6


class PD:
    """A user's own controller: PID on the actuated coordinates, written in a few lines.

    tau = -k_p e - k_d qdot_a - k_i xi, xi_dot = e = q_a - q_a*.
    """

    def __init__(self, robot, q_star, kp=20.0, kd=5.0, ki=0.0):
        self.robot = robot
        self.q_star = np.asarray(q_star, dtype=float)
        self.kp, self.kd, self.ki = kp, kd, ki
        self.seen = []  # the measurements the controller received

    @property
    def state_size(self):
        return self.robot.m

    def initial_state(self, q0, v0):
        return np.zeros(self.robot.m)

    def control(self, q, v, xi):
        s = self.robot.s
        e = q[s:] - self.q_star[s:]
        self.seen.append(np.concatenate([q, v]))
        return -self.kp * e - self.kd * v[s:] - self.ki * xi, e


class Zero(PD):
    """tau = 0; integrates q_dot^T D q_dot as its 'dissipation' for the energy balance."""

    def __init__(self, robot, D):
        super().__init__(robot, np.zeros(robot.n))
        self.D = D

    @property
    def state_size(self):
        return 0

    def initial_state(self, q0, v0):
        return np.zeros(0)

    def control(self, q, v, xi):
        return np.zeros(self.robot.m), np.zeros(0)

    def dissipation_rate(self, q, v, xi, xi_dot):
        return float(v @ (self.D * v))


def _incline_xml(**params):
    return pp.models.cart_pendulum_incline(**params)


def _energy(robot, q, v):
    return np.array(
        [
            0.5 * vk @ robot.mass_matrix(qk) @ vk + robot.potential_energy(qk)
            for qk, vk in zip(q, v, strict=True)
        ]
    )


# ---------------------------------------------------------------------------- any controller
def test_user_pd_controller_regulates_the_two_mass_spring():
    robot = pp.load_model("two_mass_spring")
    q_star = np.array([0.0, 0.1])
    pd = PD(robot, q_star, kp=4.0, kd=4.0, ki=0.5)
    assert isinstance(pd, Controller)
    tr = pp.simulate(pd, np.array([0.1, -0.2]), t_final=40.0, solver=pp.Solver(n_out=401))
    assert tr.success, tr.message
    assert np.abs(tr.final_error()).max() <= 2e-4, tr.final_error()
    assert np.abs(tr.q[0] - q_star).max() >= 0.1  # it did have something to regulate
    assert tr.xi.shape == (401, 1) and tr.tau.shape == (401, 1)
    # xi integrates the error: its last value is the integral of q_a - q_a* (trapezoid)
    e = tr.q[:, 1] - q_star[1]
    trap = float(np.sum(np.diff(tr.t) * (e[1:] + e[:-1]) / 2))
    assert abs(tr.xi[-1, 0] - trap) <= 1e-4 * max(1.0, abs(trap)), (tr.xi[-1, 0], trap)
    for name in ("u", "z1", "z2", "y_d", "K", "det_K", "H_d", "U"):
        assert getattr(tr, name) is None, name
    np.testing.assert_allclose(
        tr.tau[:, 0], -4 * e - 4 * tr.v[:, 1] - 0.5 * tr.xi[:, 0], rtol=0, atol=1e-12
    )


def test_user_controller_in_sampled_data_holds_the_previous_rate():
    """Without sampled_update the engine integrates xi by holding the previous tick's rate
    (forward Euler): xi_k = xi_{k-1} + T e_{k-1}; the run approaches the continuous one."""
    robot = pp.load_model("two_mass_spring")
    pd = PD(robot, np.array([0.0, 0.1]), ki=2.0)
    t_eval = np.linspace(0.0, 5.0, 51)
    ref = pp.simulate(pd, np.array([0.1, -0.2]), t_final=5.0, solver=pp.Solver(t_eval=t_eval))
    T = 1e-3
    pd.seen.clear()
    tr = pp.simulate(
        pd,
        np.array([0.1, -0.2]),
        t_final=5.0,
        solver=pp.Solver(t_eval=t_eval),
        feedback=pp.Feedback(control_period=T),
    )
    assert tr.success and tr.control_period == T
    seen = np.array(pd.seen)
    assert len(seen) == 5001  # one measurement per tick (and one at the initial check)
    e = seen[1:, 1] - 0.1
    np.testing.assert_allclose(tr.xi[1, 0], T * np.sum(e[:100]), rtol=1e-12, atol=1e-15)
    assert np.abs(tr.q - ref.q).max() <= 5e-3


def test_plots_cope_with_a_controller_without_diagnostics():
    from pidpbc_pin.viz import plot_trajectory

    robot = pp.load_model("two_mass_spring")
    tr = pp.simulate(
        PD(robot, np.zeros(2)), np.array([0.1, -0.2]), t_final=2.0, solver=pp.Solver(n_out=21)
    )
    fig = plot_trajectory(tr)
    gids = {line.get_gid() for ax in fig.get_axes() for line in ax.get_lines()}
    assert "tau[0]" in gids and "K" not in gids and "u[0]" not in gids


class _NoControl:
    def __init__(self, robot):
        self.robot, self.q_star, self.state_size = robot, np.zeros(robot.n), 0

    def initial_state(self, q0, v0):
        return np.zeros(0)


def test_objects_that_are_not_controllers_are_refused(robot):
    with pytest.raises(ConfigurationError, match="ctrl is None"):
        pp.simulate(None, Q0)
    with pytest.raises(ConfigurationError, match=r"no 'control' \(control\(q, v, xi\)"):
        pp.simulate(_NoControl(robot), Q0)
    with pytest.raises(ConfigurationError, match="'robot'.*'q_star'.*'state_size'"):
        pp.simulate(object(), Q0)
    bad = _NoControl(robot)
    bad.control = lambda q, v, xi: (np.zeros(1), np.zeros(0))
    bad.state_size = True
    with pytest.raises(ConfigurationError, match="state_size must be an integer"):
        check_controller(bad)


def test_pidpbc_satisfies_the_protocol(ctrl):
    from pidpbc_pin.simulation import SupportsSampledData, SupportsSetpoints, SupportsStop

    for proto in (Controller, SupportsStop, SupportsSetpoints, SupportsSampledData):
        assert isinstance(ctrl, proto), proto
    assert ctrl.state_size == 1 and ctrl.with_form("static").state_size == 0
    tau, rate = ctrl.control(Q0, np.zeros(2), ctrl.initial_state(Q0, np.zeros(2)))
    np.testing.assert_array_equal(tau, ctrl.torque(Q0, np.zeros(2), ctrl.initial_integrator(Q0)))
    np.testing.assert_array_equal(rate, ctrl.y_d(Q0, np.zeros(2)))
    c2 = ctrl.with_setpoint(np.array([0.0, -0.3]))
    np.testing.assert_allclose(
        ctrl.state_jump(c2, np.zeros(1)), ctrl.integrator_jump(np.array([0.0, -0.3])), rtol=1e-14
    )


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"q0": "abc"}, "q0 must be 2 numbers"),
        ({"q0": [True, 0.0]}, "q0 must be 2 numbers"),
        ({"n_out": "many"}, "n_out must be an integer"),
        ({"n_out": 10**10}, r"n_out must be an integer in \[2, 10000000\]"),
        ({"n_out": True}, "n_out must be an integer"),
        ({"n_out": 2.5}, "n_out must be an integer"),
        ({"progress": "yes"}, "progress must be callable"),
        ({"control_period": 1e-9}, "control_period = 1e-09 s is too small"),
        ({"max_step": 1e-9}, "max_step = 1e-09 s is too small"),
        ({"t_final": True}, "t_final must be a number"),
        ({"rtol": True}, "rtol must be a number"),
        ({"control_period": True}, "control_period must be a number"),
        ({"det_threshold": "0.1"}, "det_threshold must be a number"),
        ({"record_dissipation": 1}, "record_dissipation must be True or False"),
        ({"max_steps": True}, "max_steps must be a positive integer"),
        ({"engine": "bullet"}, "engine must be one of"),
        ({"torque_limits": -1.0}, "torque_limits must be 1 limits > 0"),
        ({"torque_limits": "max"}, "torque_limits must be None, 'urdf'"),
        ({"disturbance": [1.0, 2.0]}, r"disturbance has shape \(2,\); expected \(1,\)"),
        ({"disturbance": lambda t: [np.nan]}, "disturbance.0.0. has non-finite"),
        ({"measurement_noise": 0.01}, "measurement_noise needs control_period"),
        ({"measurement_noise": -0.1, "control_period": 0.01}, "must be >= 0"),
        ({"seed": 1.5}, "seed must be an integer"),
        ({"damping": "no"}, "damping must be True or False"),
        ({"xi0": [0.0, 1.0]}, r"xi0 has shape \(2,\); expected \(1,\)"),
        ({"form": "static", "setpoints": [(1.0, [0.1])], "xi0": [1.0]}, "xi0 has shape"),
    ],
)
def test_bad_options_name_the_argument(ctrl, kwargs, match):
    args = {"q0": Q0, "t_final": 2.0}
    args.update(kwargs)
    q0 = args.pop("q0")
    with pytest.raises(ConfigurationError, match=match):
        pp.simulate(ctrl, q0, **grouped(args))  # a bad field raises as its group is made


# ---------------------------------------------------------------------------- the plant
def test_plant_with_other_joints_is_refused(ctrl, robot):
    with pytest.raises(ConfigurationError, match="same joints in the same order"):
        pp.simulate(ctrl, Q0, plant=pp.load_model("cart_pole"))
    xml = robot.urdf_xml.replace(
        'name="pendulum" type="revolute"', 'name="pendulum" type="continuous"'
    )
    other = pp.Robot.from_urdf(xml, actuated=["cart"])
    with pytest.raises(ConfigurationError, match="pendulum: revolute vs continuous"):
        pp.simulate(ctrl, Q0, plant=other)
    with pytest.raises(ConfigurationError, match="plant must be a pidpbc_pin.Robot"):
        pp.simulate(ctrl, Q0, plant="robot.urdf")


def test_the_same_plant_gives_the_same_run(ctrl, robot):
    a = pp.simulate(ctrl, Q0, t_final=2.0, solver=pp.Solver(n_out=21))
    b = pp.simulate(
        ctrl,
        Q0,
        t_final=2.0,
        solver=pp.Solver(n_out=21),
        plant=pp.Robot.from_urdf(robot.urdf_xml, actuated=["cart"]),
    )
    np.testing.assert_array_equal(a.q, b.q)
    assert b.plant_name == "cart_pendulum_incline"


def _damped(robot, damping):
    xml = robot.urdf_xml.replace(
        '<joint name="pendulum" type="revolute">',
        f'<joint name="pendulum" type="revolute">\n    <dynamics damping="{damping}"/>',
    )
    return pp.Robot.from_urdf(xml, actuated=["cart"])


def test_urdf_damping_is_applied_and_balances_the_energy(robot):
    """Zero torque on a plant with pendulum damping d: E(t) - E(0) = -int d qdot_u^2 dt."""
    plant = _damped(robot, 0.02)
    D = plant.damping_coefficients
    np.testing.assert_array_equal(D, [0.02, 0.0])
    zero = Zero(robot, D)
    q0 = np.array([0.5, 0.0])
    tr = pp.simulate(
        zero,
        q0,
        t_final=3.0,
        solver=pp.Solver(
            n_out=61, record_dissipation=True, det_threshold=0.0, rtol=1e-10, atol=1e-12
        ),
        plant=plant,
    )
    assert tr.success, tr.message
    E = _energy(plant, tr.q, tr.v)
    balance = E - E[0] + tr.dissipation
    assert np.abs(balance).max() <= TOL_ENERGY * np.ptp(E), np.abs(balance).max()
    assert tr.dissipation[-1] > 1e-3  # the damping did take energy out
    # switched off, the energy is conserved instead
    off = pp.simulate(
        zero,
        q0,
        t_final=3.0,
        solver=pp.Solver(n_out=61, rtol=1e-10, atol=1e-12),
        physics=pp.Physics(damping=False),
        plant=plant,
    )
    E_off = _energy(plant, off.q, off.v)
    assert np.abs(E_off - E_off[0]).max() <= TOL_ENERGY * np.ptp(E)
    np.testing.assert_allclose(
        tr.qdd[10],
        plant.forward_dynamics(tr.q[10], tr.v[10] * [1, 1], tr.tau[10])
        - np.linalg.solve(plant.mass_matrix(tr.q[10]), D * tr.v[10]),
        rtol=1e-9,
        atol=1e-12,
    )


def test_constant_disturbance_shifts_the_equilibrium_as_eq_z11_predicts(ctrl):
    """A matched constant force d on the cart. At rest u = -d and K(q*) u = -K_I z_1
    (eq. bark), while the integrated z_1 stays k_a (q_a - q_a*) + (k_a - k_u)(V_N - V_N*)
    (eq. z11): the PID-PBC's integrator is a function of q, so it does not remove the offset;
    the cart settles at q_a* + K(q*) d / (k_a K_I)."""
    d = 0.5
    tr = pp.simulate(
        ctrl, Q0, t_final=30.0, solver=pp.Solver(n_out=301), physics=pp.Physics(disturbance=[d])
    )
    assert tr.success, tr.message
    K = ctrl.nonlinear_gain(np.zeros(2))[0, 0]
    offset = K * d / (PAPER_GAINS.ka * 2.0)
    assert abs(tr.q[-1, 0]) <= TOL_OFFSET, tr.q[-1]
    assert abs(tr.q[-1, 1] - offset) <= TOL_OFFSET, (tr.q[-1, 1], offset)
    np.testing.assert_allclose(tr.u[-1], [-d], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(tr.disturbance, np.full((301, 1), d))
    # a time-varying disturbance is recorded as given
    tv = pp.simulate(
        ctrl,
        Q0,
        t_final=2.0,
        solver=pp.Solver(n_out=21),
        physics=pp.Physics(disturbance=lambda t: [0.2 * math.sin(t)]),
    )
    np.testing.assert_allclose(tv.disturbance[:, 0], 0.2 * np.sin(tv.t), rtol=0, atol=1e-15)


def test_heavier_plant_with_the_sec62_gains(ctrl):
    """Pendulum and cart 20 % heavier than the model: the gravity compensation of V_a is
    then short by 0.2 (M_c + m) g sin(psi), a constant matched disturbance; the loop still
    converges, to the offset the closed form of the previous test gives for that force."""
    p = pp.models.CartPendulumInclineParams()
    heavy = pp.Robot.from_urdf(
        _incline_xml(pendulum_mass=1.2 * p.pendulum_mass, cart_mass=1.2 * p.cart_mass)
    )
    tr = pp.simulate(ctrl, Q0, t_final=30.0, solver=pp.Solver(n_out=301), plant=heavy)
    assert tr.success, tr.message
    # plant equilibrium tau = grad V_a^plant = 1.2 grad V_a^model: u = -d with
    d = 0.2 * (p.cart_mass + p.pendulum_mass) * p.gravity * math.sin(p.incline)
    K = ctrl.nonlinear_gain(np.zeros(2))[0, 0]
    offset = K * d / (PAPER_GAINS.ka * 2.0)
    assert np.abs(tr.v[-1]).max() <= 1e-6, tr.v[-1]
    assert abs(tr.q[-1, 0]) <= TOL_OFFSET and abs(tr.q[-1, 1] - offset) <= TOL_OFFSET, (
        tr.q[-1],
        offset,
    )


def test_torque_saturation_is_applied_and_counted(ctrl):
    lim = 5.0  # at 3 N the pendulum swings into det K = 0 (the run stops as singular_gain)
    tr = pp.simulate(ctrl, Q0, t_final=5.0, solver=pp.Solver(n_out=501), torque_limits=[lim])
    assert tr.success, tr.message
    rep = tr.torque_saturation
    assert rep is not None and rep.unit == "samples"
    assert np.all(np.abs(tr.tau) <= lim)
    at_limit = np.abs(tr.tau[:, 0]) == lim
    assert rep.count == int(at_limit.sum()) > 0
    assert rep.count == int((np.abs(tr.tau_command[:, 0]) > lim).sum())
    assert rep.peak_ratio[0] == pytest.approx(np.abs(tr.tau_command[:, 0]).max() / lim, rel=1e-14)
    free = pp.simulate(ctrl, Q0, t_final=5.0, solver=pp.Solver(n_out=501))
    assert np.abs(tr.q - free.q).max() > 1e-3  # it did change the motion
    # sampled data counts ticks
    sd = pp.simulate(
        ctrl,
        Q0,
        t_final=2.0,
        solver=pp.Solver(n_out=21),
        feedback=pp.Feedback(control_period=0.01),
        torque_limits=[lim],
    )
    assert sd.torque_saturation.unit == "ticks" and sd.torque_saturation.count > 0
    # the URDF's 1000 N is never reached
    urdf = pp.simulate(ctrl, Q0, t_final=2.0, solver=pp.Solver(n_out=21), torque_limits="urdf")
    assert urdf.torque_saturation.count == 0
    assert urdf.torque_saturation.peak_ratio[0] == pytest.approx(
        np.abs(urdf.tau).max() / 1000.0, rel=1e-12
    )


def test_torque_limits_urdf_needs_an_effort_limit(ctrl, robot):
    xml = robot.urdf_xml.replace('effort="1000.0"', 'effort="0.0"')
    with pytest.raises(ConfigurationError, match=r"no finite effort limit > 0.*'cart'"):
        pp.simulate(
            ctrl, Q0, plant=pp.Robot.from_urdf(xml, actuated=["cart"]), torque_limits="urdf"
        )


def test_velocity_limits_are_reported(ctrl, robot):
    xml = robot.urdf_xml.replace('velocity="100.0" lower="-1.0"', 'velocity="0.5" lower="-1.0"')
    plant = pp.Robot.from_urdf(xml, actuated=["cart"])
    np.testing.assert_array_equal(plant.velocity_limits, [100.0, 0.5])
    np.testing.assert_array_equal(plant.effort_limits, [np.inf, 1000.0])
    # read from the URDF once: each call gets its own copy, and pickling drops the cache
    plant.velocity_limits[1] = 7.0
    np.testing.assert_array_equal(plant.velocity_limits, [100.0, 0.5])
    back = pickle.loads(pickle.dumps(plant))
    assert "_urdf_limits" not in back.__dict__
    np.testing.assert_array_equal(back.velocity_limits, [100.0, 0.5])
    tr = pp.simulate(ctrl, Q0, t_final=3.0, solver=pp.Solver(n_out=301), plant=plant)
    rep = tr.velocity_limit
    ratio = np.abs(tr.v) / [100.0, 0.5]
    assert rep.count == int(np.any(ratio > 1, axis=1).sum()) > 0
    np.testing.assert_allclose(rep.peak_ratio, ratio.max(axis=0), rtol=1e-15)
    assert rep.over[0] == 0


def test_measurement_noise_is_seen_by_the_controller_only():
    robot = pp.load_model("two_mass_spring")
    pd = PD(robot, np.array([0.0, 0.1]))
    std = (0.01, 0.05)
    q0 = np.array([0.1, -0.2])
    tr = pp.simulate(
        pd,
        q0,
        t_final=2.0,
        solver=pp.Solver(t_eval=np.arange(0.0, 2.0 + 1e-9, 1e-3)),
        feedback=pp.Feedback(control_period=1e-3, measurement_noise=std),
        seed=7,
    )
    seen = np.array(pd.seen[1:])  # skip the engine's initial check of the law
    true = np.column_stack([tr.q, tr.v])[: len(seen)]
    noise = seen - true
    assert abs(noise[:, :2].std() / 0.01 - 1) <= 0.05 and abs(noise[:, 2:].std() / 0.05 - 1) <= 0.05
    assert np.abs(noise.mean(axis=0)).max() <= 4 * 0.05 / math.sqrt(len(seen))
    pd.seen.clear()
    again = pp.simulate(
        pd,
        q0,
        t_final=2.0,
        solver=pp.Solver(t_eval=tr.t),
        feedback=pp.Feedback(control_period=1e-3, measurement_noise=std),
        seed=7,
    )
    np.testing.assert_array_equal(again.q, tr.q)
    other = pp.simulate(
        pd,
        q0,
        t_final=2.0,
        solver=pp.Solver(t_eval=tr.t),
        feedback=pp.Feedback(control_period=1e-3, measurement_noise=std),
        seed=8,
    )
    assert np.abs(other.q - tr.q).max() > 0


def test_controller_still_pickles_after_a_run(ctrl):
    pp.simulate(ctrl, Q0, t_final=0.5, solver=pp.Solver(n_out=3))
    back = pickle.loads(pickle.dumps(ctrl))
    a = pp.simulate(ctrl, Q0, t_final=0.5, solver=pp.Solver(n_out=3))
    b = pp.simulate(back, Q0, t_final=0.5, solver=pp.Solver(n_out=3))
    np.testing.assert_array_equal(a.q, b.q)


def test_trajectory_pickles_with_its_diagnostics(ctrl):
    tr = pp.simulate(ctrl, Q0, t_final=1.0, solver=pp.Solver(n_out=11))
    assert tr.diagnostics_pending
    tau = tr.tau  # tau alone first (a batch's peak torque): diagnostics still deferred
    assert tr.diagnostics_pending and "H_d" not in tr.__dict__
    np.testing.assert_array_equal(tr.tau, tau)
    back = pickle.loads(pickle.dumps(tr))
    assert not tr.diagnostics_pending
    np.testing.assert_array_equal(back.H_d, tr.H_d)
    np.testing.assert_array_equal(back.tau, tr.tau)
    assert not back.diagnostics_pending


#: recorded H_d, U (V_N integrated along the motion) vs the per-sample methods (quadrature),
#: relative to max |H_d| of the run
TOL_DIAG_HU = 1e-9
CRANE_GAINS = pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07)


def _case(name, robot):
    if name == "springs":  # springs with rest positions: V_u, grad V by the batched path
        xml = pp.models.two_mass_spring()
        tms = pp.Robot.from_urdf(xml, springs={"spring": (2.0, 0.05), "mass1": (1.0, 0.02)})
        gains = pp.Gains(ke=1.0, ka=2.0, ku=5.0, KP=1.0, KI=1.0, KD=0.1)
        return pp.PIDPBC(tms, gains, np.array([0.05, 0.1])), np.array([0.1, -0.1]), {}
    if name == "crane":
        crane = pp.load_model("overhead_crane")
        return pp.PIDPBC(crane, CRANE_GAINS, np.zeros(4)), np.array([0.3, -0.2, -0.5, 0.4]), {}
    c = pp.PIDPBC(robot, PAPER_GAINS, np.zeros(2), cancel_potential=(name != "no cancel"))
    kw = {
        "static": {"feedback": pp.Feedback(form="static")},
        "sampled": {"feedback": pp.Feedback(control_period=2e-3)},
        "heavier plant": {"plant": pp.Robot.from_urdf(_incline_xml(cart_mass=0.55))},
        "noise": {"feedback": pp.Feedback(control_period=2e-3, measurement_noise=1e-3), "seed": 1},
    }
    return c, Q0, kw.get(name, {})


@pytest.mark.parametrize(
    "name",
    ["cancel", "no cancel", "static", "sampled", "heavier plant", "noise", "crane", "springs"],
)
def test_recorded_diagnostics_match_the_per_sample_methods(robot, name):
    """Every recorded signal against the PIDPBC method that defines it, at every sample;
    H_d and U rest on V_N integrated along the motion instead of a quadrature per sample."""
    c, q0, kw = _case(name, robot)
    tr = pp.simulate(
        c, q0, t_final=2.0, solver=pp.Solver(n_out=41), setpoints=[(1.0, c.q_star)], **kw
    )
    assert tr.success, tr.message
    scale = np.abs(tr.H_d).max()
    for k in range(len(tr)):
        ck = tr.controller if tr.t[k] < 1.0 or k == 20 else tr.controller.with_setpoint(c.q_star)
        qk, vk = tr.q[k], tr.v[k]
        z1 = tr.z1[k]
        assert abs(tr.H_d[k] - ck.lyapunov(qk, vk)) <= TOL_DIAG_HU * scale, (name, k)
        assert abs(tr.U[k] - ck.storage(qk, vk, z1)) <= TOL_DIAG_HU * scale, (name, k)
        np.testing.assert_allclose(tr.K[k], ck.nonlinear_gain(qk), rtol=1e-12)
        np.testing.assert_allclose(tr.det_K[k], ck.det_gain(qk), rtol=1e-12)
        np.testing.assert_allclose(tr.y_d[k], ck.y_d(qk, vk), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(tr.u[k], ck.input_u(qk, tr.tau[k]), rtol=1e-12, atol=1e-13)
        if kw.get("form") == "static":
            np.testing.assert_allclose(
                z1, ck.initial_integrator(qk), rtol=0, atol=TOL_DIAG_HU * np.abs(tr.z1).max()
            )


def test_the_engine_does_not_import_the_controller_module():
    import subprocess
    import sys

    code = (
        "import sys, pidpbc_pin.simulation as s; "
        "print('pidpbc_pin.controller' in sys.modules, 'scipy.integrate' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


# ---------------------------------------------------------------------------- fixed step
def test_sampled_data_is_one_rk4_integration_per_tick(ctrl):
    """1 kHz for 1 s with outputs on the ticks: exactly 4 evaluations (one RK4 step) a tick."""
    tr = pp.simulate(
        ctrl,
        Q0,
        t_final=1.0,
        solver=pp.Solver(t_eval=np.linspace(0.0, 1.0, 101)),
        feedback=pp.Feedback(control_period=1e-3),
    )
    assert tr.success and tr.nfev == 4 * 1000, tr.nfev


def test_sampled_data_fixed_step_error_is_fourth_order_and_small(ctrl):
    """T = 4 ms: the default step h = 1 ms and h/2, h/4 against h/8. The error falls as h^4
    and is far below the O(T) effect of the zero-order hold (test_simulate: ~1e-3)."""
    t_eval = np.linspace(0.0, 2.0, 21)
    kw = {"t_final": 2.0, "feedback": pp.Feedback(control_period=4e-3)}
    ref = pp.simulate(ctrl, Q0, solver=pp.Solver(t_eval=t_eval, max_step=1.25e-4), **kw)
    errs = [
        float(
            np.abs(
                pp.simulate(ctrl, Q0, solver=pp.Solver(t_eval=t_eval, max_step=h), **kw).q - ref.q
            ).max()
        )
        for h in (1e-3, 5e-4, 2.5e-4)
    ]
    assert errs[0] <= 1e-7, errs
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(10.0 <= r <= 22.0 for r in ratios), (errs, ratios)


def test_sampled_data_samples_between_ticks_lie_on_the_motion(ctrl):
    """A sample inside a tick (partial RK4 step) agrees with a run whose ticks it falls on."""
    T = 0.01
    t_mid = np.array([0.255, 0.505])
    a = pp.simulate(
        ctrl,
        Q0,
        t_final=1.0,
        solver=pp.Solver(t_eval=t_mid),
        feedback=pp.Feedback(control_period=T),
    )
    grid = np.union1d(np.arange(0.0, 1.0 + 1e-12, 0.005), t_mid)
    b = pp.simulate(
        ctrl,
        Q0,
        t_final=1.0,
        solver=pp.Solver(t_eval=grid, max_step=0.005),
        feedback=pp.Feedback(control_period=T),
    )
    for ts in t_mid:
        np.testing.assert_allclose(a.sample(ts).q, b.sample(ts).q, rtol=0, atol=1e-9)


# ---------------------------------------------------------------------------- joint limits
def test_initial_state_and_set_points_outside_the_joint_limits_are_refused(ctrl):
    """The inclined cart's rail is +-1 m (URDF <limit>): a start or a set point beyond it is
    refused naming the coordinate and the limits; 'warn' simulates with a warning; 'ignore'
    checks nothing. Just inside the limit is accepted."""
    lo, hi = ctrl.robot.position_limits()
    i = ctrl.robot.coordinate_names.index("cart")
    assert np.isfinite(lo[i]) and np.isfinite(hi[i])
    outside = np.array([0.1, hi[i] + 1e-6])
    with pytest.raises(pp.ConfigurationError, match=r"q0: cart = .* outside its joint limits"):
        pp.simulate(ctrl, outside, t_final=0.1, solver=pp.Solver(n_out=2))
    with pytest.raises(pp.ConfigurationError, match=r"setpoints\[0\] q_star: cart"):
        pp.simulate(
            ctrl,
            [0.1, 0.0],
            t_final=0.2,
            solver=pp.Solver(n_out=2),
            setpoints=[(0.1, [lo[i] - 0.5])],
        )
    inside = pp.simulate(
        ctrl, np.array([0.1, hi[i] - 1e-6]), t_final=0.05, solver=pp.Solver(n_out=2)
    )
    assert inside.success, inside.message
    with pytest.warns(pp.JointLimitWarning, match="outside its joint limits"):
        warned = pp.simulate(
            ctrl,
            outside,
            t_final=0.05,
            solver=pp.Solver(n_out=2),
            physics=pp.Physics(joint_limits="warn"),
        )
    assert warned.q[0, i] == outside[i]
    ignored = pp.simulate(
        ctrl,
        outside,
        t_final=0.05,
        solver=pp.Solver(n_out=2),
        physics=pp.Physics(joint_limits="ignore"),
    )
    np.testing.assert_array_equal(ignored.q, warned.q)
    with pytest.raises(pp.ConfigurationError, match="joint_limits must be one of"):
        pp.simulate(ctrl, [0.1, 0.0], t_final=0.05, physics=pp.Physics(joint_limits=True))


def test_a_continuous_joint_has_no_limit_to_refuse():
    robot = pp.load_model("inertia_wheel_pendulum")
    lo, hi = robot.position_limits()
    assert np.all(np.isinf(lo)) and np.all(np.isinf(hi))
