"""IDA-PBC for underactuation degree one (pidpbc_pin.ida): matching, torque, H_d, runs, checks.

The torque is checked against evaluations that share nothing with the law but the model:
finite differences of H and H_d (the matching equations' residuals and the law's bracket),
the cart-pole's kinetic ODE solved in closed form, and the closed-form linearisation of the
target; H_d against an energy balance along runs on Pinocchio's ``aba``.
"""

from __future__ import annotations

import doctest
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad

import pidpbc_pin as pp
from pidpbc_pin.ida import check, controller, matching

ROBOTS = ("cart_pole", "cart_pendulum_incline", "inertia_wheel_pendulum")
DATA = Path(__file__).parent / "data"
#: Two-link arm of Spong 1995 (tests/data/acrobot.urdf: the source in its comment).
ARM = (DATA / "acrobot.urdf").read_text()
FURUTA = (DATA / "furuta.urdf").read_text()


def _load(name: str) -> pp.Robot:
    if name == "furuta":
        return pp.Robot.from_urdf(FURUTA, actuated=["arm"])
    return pp.load_model(name)


#: Relative step of the central differences of H, H_d, V, V_d.
FD_STEP = 1e-6
#: Tolerance of a residual evaluated by those differences, relative to its terms' size
#: (central differences of step 1e-6: truncation ~1e-12, rounding ~1e-10).
FD_TOL = 1e-7
#: Tolerance of the cart-pole closed form against the tabulated ODE solution (the Hermite
#: table's interpolation error is ~1e-12 relative; quad's Gamma ~1e-12).
CLOSED_FORM_TOL = 1e-8


@pytest.fixture(scope="module", params=(*ROBOTS, "furuta"))
def ida(request: pytest.FixtureRequest) -> pp.IDAPBC:
    robot = _load(request.param)
    return pp.IDAPBC(robot, np.zeros(robot.n))


def _states(ctrl: pp.IDAPBC, k: int, seed: int = 1) -> list[tuple[np.ndarray, np.ndarray]]:
    """k seeded states with q_r inside 80 % of the solved interval, |q_a| <= 0.3, |v| <= 1."""
    rng = np.random.default_rng(seed)
    lo, hi = ctrl.interval
    out = []
    for _ in range(k):
        q = rng.uniform(-0.3, 0.3, ctrl.robot.n)
        q[ctrl.r] = rng.uniform(0.8 * lo, 0.8 * hi)
        out.append((q, rng.uniform(-1.0, 1.0, ctrl.robot.n)))
    return out


def _grad(f, q: np.ndarray) -> np.ndarray:
    g = np.empty(len(q))
    for k in range(len(q)):
        e = np.zeros(len(q))
        e[k] = FD_STEP * max(1.0, abs(q[k]))
        g[k] = (f(q + e) - f(q - e)) / (2 * e[k])
    return g


# ------------------------------------------------------------------ (a) matching and torque
def test_matching_residuals_by_finite_differences(ida: pp.IDAPBC) -> None:
    """(KE) and (PE) with every gradient by central differences of the scalar functions
    vanish at random states, and the law's bracket so evaluated gives the same torque."""
    robot = ida.robot
    s = robot.s
    for q, v in _states(ida, 6):
        M, Md = robot.mass_matrix(q), ida.desired_inertia(q)
        p = M @ v
        pt = np.linalg.solve(Md, p)
        J2 = ida.interconnection(q, v)
        T = _grad(lambda x, p=p: p @ np.linalg.solve(robot.mass_matrix(x), p), q)
        Td = _grad(lambda x, p=p: p @ np.linalg.solve(ida.desired_inertia(x), p), q)
        gV = _grad(robot.potential_energy, q)
        gVd = _grad(ida.desired_potential, q)
        MdMi = Md @ np.linalg.inv(M)
        ke = T - MdMi @ Td + 2 * J2 @ pt
        pe = gV - MdMi @ gVd
        scale_ke = max(np.abs(T).max(), np.abs(MdMi @ Td).max(), 1e-12)
        scale_pe = max(np.abs(gV).max(), np.abs(MdMi @ gVd).max(), 1e-12)
        assert abs(ke[0]) <= FD_TOL * scale_ke, (robot.name, q, v, ke)
        assert abs(pe[0]) <= FD_TOL * scale_pe, (robot.name, q, pe)
        bracket = 0.5 * T + gV - MdMi @ (0.5 * Td + gVd) + J2 @ pt
        u_fd = bracket[s:] - ida.K_v @ pt[s:]
        u = ida.torque(q, v)
        assert np.allclose(u, u_fd, rtol=FD_TOL, atol=FD_TOL * np.abs(bracket).max()), (
            robot.name,
            u,
            u_fd,
        )
        assert abs(ida.matching_residual(q, v)) <= 1e-9 * max(scale_ke, scale_pe)


def test_cart_pole_closed_form() -> None:
    """Cart-pole (M = [[m l^2, m l c], [m l c, M_c + m]], V = m g l cos q_1): (ODE-KE) reads
    (m_d11 / Delta)' = -2 b s m_11 k_2 / Delta^2 with Delta = det M, b = m l, k_2 = m_d12, so
    m_d11 = Delta (m_d11(0)/Delta(0) + 2 b m_11 k_2 (F(cos q_1) - F(1))),
    F(u) = u / (2 a^2 (a^2 - b^2 u^2)) + ln((a + b u)/(a - b u)) / (4 a^3 b), a^2 = m_11 m_22;
    the torque written from it by hand (2 DOF, G = (0, 1)) agrees with the law."""
    mc, m, length, g = 1.0, 0.1, 0.5, 9.81  # CartPoleParams defaults
    m11, b, m22, mgl = m * length**2, m * length, mc + m, m * g * length
    ctrl = pp.IDAPBC(pp.load_model("cart_pole"), np.zeros(2))
    k1, k2, k3 = ctrl.inertia[0, 0], ctrl.inertia[0, 1], ctrl.inertia[1, 1]
    a = np.sqrt(m11 * m22)

    def F(u: float) -> float:
        return u / (2 * a**2 * (a**2 - b**2 * u**2)) + np.log((a + b * u) / (a - b * u)) / (
            4 * a**3 * b
        )

    def Mq(q1: float) -> np.ndarray:
        return np.array([[m11, b * np.cos(q1)], [b * np.cos(q1), m22]])

    def md11(q1: float) -> float:
        det = m11 * m22 - (b * np.cos(q1)) ** 2
        return det * (k1 / (m11 * m22 - b**2) + 2 * b * m11 * k2 * (F(np.cos(q1)) - F(1.0)))

    def w(q1: float) -> np.ndarray:
        return np.linalg.solve(Mq(q1), np.array([md11(q1), k2]))

    for q, v in _states(ctrl, 5, seed=3):
        q1 = q[0]
        assert abs(ctrl.desired_inertia(q)[0, 0] - md11(q1)) <= CLOSED_FORM_TOL * abs(md11(q1))
        M = Mq(q1)
        Md = np.array([[md11(q1), k2], [k2, k3]])
        det = m11 * m22 - (b * np.cos(q1)) ** 2
        dmd = -2 * b * np.sin(q1) * (m11 * k2 - b * np.cos(q1) * md11(q1)) / det
        ww = w(q1)
        gamma = quad(lambda x: w(x)[1] / w(x)[0], 0.0, q1, epsabs=1e-14, epsrel=1e-13)[0]
        z = q[1] - gamma
        P = ctrl.potential_gain[0, 0]
        dVd = np.array([-mgl * np.sin(q1) / ww[0] - ww[1] / ww[0] * P * z, P * z])
        p = M @ v
        pt = np.linalg.solve(Md, p)
        dM = np.array([[0.0, -b * np.sin(q1)], [-b * np.sin(q1), 0.0]])
        gH = np.array([-0.5 * v @ dM @ v - mgl * np.sin(q1), 0.0])
        gHd = dVd - np.array([0.5 * dmd * pt[0] ** 2, 0.0])
        W = np.linalg.solve(M, Md)
        S = -W.T @ dM @ W + np.array([[ww[0] * dmd, 0.0], [0.0, 0.0]])
        j12 = pt @ np.array([-S[0, 1], -S[1, 1] / 2])
        J2pt = np.array([j12 * pt[1], -j12 * pt[0]])
        u = (gH - Md @ np.linalg.solve(M, gHd) + J2pt)[1] - ctrl.K_v[0, 0] * pt[1]
        assert abs(ctrl.torque(q, v)[0] - u) <= CLOSED_FORM_TOL * max(1.0, abs(u)), (q, v)


def test_linearisation_closed_form(ida: pp.IDAPBC) -> None:
    """linearize() (Pinocchio's plant derivatives + central differences of the torque)
    against the target's linearisation in closed form; the poles in the left half plane."""
    robot = ida.robot
    M = robot.mass_matrix(ida.q_star)
    w = np.linalg.solve(M, ida.inertia[:, 0])
    vpp = robot.potential_hessian(ida.q_star)[0, ida.r] / w[ida.r]
    A = matching.linear_closed_loop(M, ida.inertia, ida.r, vpp, ida.potential_gain, ida.K_v)
    L = ida.linearize().A
    assert np.abs(L - A).max() <= 1e-8 * np.abs(A).max(), robot.name
    assert np.all(ida.poles().real < 0), robot.name


# ------------------------------------------------------------------ (b), (c) runs
T_FINAL = {
    "cart_pole": 15.0,
    "cart_pendulum_incline": 15.0,
    "inertia_wheel_pendulum": 5.0,
    "furuta": 5.0,
}
#: Energy balance tolerance, relative to H_d(0): the run's integration tolerance (rtol
#: 1e-8 on the state) carried into H_d.
BALANCE_TOL = 1e-5


def test_hd_decreases_and_runs_converge(ida: pp.IDAPBC) -> None:
    """From 3 seeded samples of the certified set (H_d <= c*/2, at rest): H_d never
    increases (beyond the balance tolerance), H_d(t) + int p~_a^T K_v p~_a = H_d(0), and
    every run converges."""
    robot = ida.robot
    level = ida.certified_level()
    assert level > 0
    rng = np.random.default_rng(7)
    lo, hi = ida.interval
    others = [k for k in range(robot.n) if k != ida.r]
    starts = []
    while len(starts) < 3:  # rejection sampling of {H_d <= c*/2} at rest, about V_d's valley
        q0 = np.array(ida.q_star)
        q0[ida.r] = rng.uniform(0.5 * lo, 0.5 * hi)
        q0[others] -= ida.characteristic(q0)  # now z(q0) = 0
        q0[others] += rng.uniform(-0.1, 0.1, robot.n - 1)
        if ida.lyapunov(q0, np.zeros(robot.n)) <= 0.5 * level:
            assert ida.contains(q0, np.zeros(robot.n))
            starts.append(q0)
    for q0 in starts:
        traj = pp.simulate(
            ida,
            q0,
            t_final=T_FINAL[robot.name],
            solver=pp.Solver(record_dissipation=True, rtol=1e-9, atol=1e-11),
        )
        assert traj.status == "success", (robot.name, q0, traj.message)
        Hd = np.asarray(traj.H_d)
        Hd_ref = np.array([ida.lyapunov(q, v) for q, v in zip(traj.q, traj.v, strict=True)])
        assert np.allclose(Hd, Hd_ref)
        assert Hd[0] > 0
        assert np.max(np.diff(Hd)) <= BALANCE_TOL * Hd[0], (robot.name, q0)
        balance = np.abs(Hd + np.asarray(traj.dissipation) - Hd[0]).max()
        assert balance <= BALANCE_TOL * Hd[0], (robot.name, q0, balance / Hd[0])
        assert traj.converged, (robot.name, q0, traj.q[-1], traj.v[-1])


def test_protocol_members() -> None:
    """simulate_many, basin_map, with_setpoint, discrete(dt) on the IDAPBC unchanged."""
    robot = pp.load_model("inertia_wheel_pendulum")
    ida = pp.IDAPBC(robot, np.zeros(2))
    runs = pp.simulate_many(ida, [[0.05, 0.0], [-0.05, 0.0]], t_final=2.0, n_jobs=1)
    assert len(runs) == 2
    basin = pp.basin_map(ida, {"pendulum": [-0.05, 0.05]}, t_final=2.0, n_jobs=1)
    assert len(basin.to_pandas()) == 2
    moved = ida.with_setpoint([0.0, 1.0])
    assert np.allclose(moved.q_star, [0.0, 1.0])
    assert abs(moved.lyapunov([0.0, 1.0], [0.0, 0.0])) <= 1e-12
    stepper = ida.discrete(0.01)
    stepper.reset([0.1, 0.0])
    q, v = np.array([0.1, 0.0]), np.array([0.0, 0.3])
    assert np.array_equal(stepper.step(q, v), ida.torque(q, v))
    with pytest.raises(pp.IdaPbcError, match="outside the interval"):
        pp.IDAPBC(pp.load_model("cart_pole"), np.zeros(2)).torque([1.0, 0.0], [0.0, 0.0])


# ------------------------------------------------------------------ (d) the checker
def test_check_in_setting() -> None:
    for name in ROBOTS:
        robot = pp.load_model(name)
        report = pp.check_idapbc(robot)
        assert report.holds, (name, str(report))
        assert report.q_r == robot.coordinate_names[0]
        assert report.to_dict()["holds"] is True


def test_check_two_unactuated() -> None:
    robot = pp.load_model("spherical_pendulum_puck")
    report = pp.check_idapbc(robot)
    assert not report.holds
    assert [r.name for r in report.failed()] == ["degree one"]
    assert report["degree one"].residual == 2.0
    with pytest.raises(pp.IdaPbcError, match="degree one"):
        pp.IDAPBC(robot, np.zeros(4))


_TWO_LINK_CART = """<robot name="cart_double_pendulum">
  <link name="world"/>
  <link name="cart"><inertial><mass value="1.0"/><inertia ixx="0.01" iyy="0.01" izz="0.01"
    ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="link1"><inertial><origin xyz="0 0 0.25"/><mass value="0.2"/><inertia
    ixx="0.002" iyy="0.002" izz="0.0001" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="link2"><inertial><origin xyz="0 0 0.25"/><mass value="0.2"/><inertia
    ixx="0.002" iyy="0.002" izz="0.0001" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="slide" type="prismatic"><parent link="world"/><child link="cart"/>
    <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="100" velocity="10"/></joint>
  <joint name="shoulder" type="revolute"><parent link="cart"/><child link="link1"/>
    <axis xyz="0 1 0"/><limit lower="-3.14" upper="3.14" effort="100" velocity="10"/></joint>
  <joint name="elbow" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.5"/><axis xyz="0 1 0"/>
    <limit lower="-3.14" upper="3.14" effort="100" velocity="10"/></joint>
</robot>"""


def test_check_inertia_on_two_coordinates() -> None:
    """A double pendulum on a cart, cart and elbow actuated: s = 1, but M depends on the
    shoulder and the elbow; the report names that condition and where."""
    robot = pp.Robot.from_urdf(_TWO_LINK_CART, actuated=["slide", "elbow"])
    report = pp.check_idapbc(robot, samples=16)
    assert not report.holds
    bad = report.failed()[0]
    assert bad.name == "M on one coordinate"
    assert bad.residual > 1e-3 and bad.worst_q is not None
    assert "shoulder" in bad.message and "elbow" in bad.message
    with pytest.raises(pp.IdaPbcError, match="M on one coordinate"):
        pp.IDAPBC(robot, np.zeros(3), samples=16)


def test_check_given_domain_says_where() -> None:
    """On the cart-pole the design does not reach +-1.2 rad: the report says where M_d or
    the ODE gives out inside the wanted interval."""
    report = pp.check_idapbc(pp.load_model("cart_pole"), domain=(-1.2, 1.2))
    assert not report.holds
    bad = report.failed()[0]
    assert bad.name == "M_d > 0" and bad.residual < 0
    assert bad.worst_q is not None and 0.3 < abs(bad.worst_q[0]) <= 1.2
    first = re.search(r"below 0.001 from pole = (-?[\d.]+) rad", bad.message)
    assert first is not None and 0.45 < abs(float(first.group(1))) < 0.6, bad.message
    # the default domain stops short of that point: the valid interval the report states
    default = pp.check_idapbc(pp.load_model("cart_pole"))
    assert default.holds and default.interval is not None
    assert 0.45 < default.interval[1] < abs(float(first.group(1)))


@pytest.mark.parametrize(
    ("actuated", "pidpbc_fails", "idapbc_fails"),
    [
        (["elbow"], {"A2", "A4"}, "potential on q_r"),  # acrobot
        (["shoulder"], {"A3", "A4"}, "potential on q_r"),  # pendubot
    ],
)
def test_two_link_arm_verdicts(
    actuated: list[str], pidpbc_fails: set[str], idapbc_fails: str
) -> None:
    """Spong's two-link arm as acrobot and as pendubot: outside both methods, each report
    naming its failing condition (IDA-PBC: M depends on the elbow alone, but dV/dq_u on both
    angles, outside the closed solution of the potential PDE used here)."""
    robot = pp.Robot.from_urdf(ARM, actuated=actuated)
    pid = pp.check_assumptions(robot, samples=64, seed=0)
    assert not pid.in_class
    assert {r.name for r in pid.failed()} & {"A1", "A2", "A3", "A4", "A6"} == pidpbc_fails
    report = pp.check_idapbc(robot, samples=16)
    assert not report.holds
    assert report["M on one coordinate"].holds and "elbow" in report["M on one coordinate"].message
    assert report.failed()[0].name == idapbc_fails


def test_furuta_verdicts() -> None:
    """The Furuta pendulum of tests/data: outside PID-PBC (A3: m_aa is not constant), inside
    IDA-PBC (its runs are in test_hd_decreases_and_runs_converge)."""
    robot = _load("furuta")
    pid = pp.check_assumptions(robot, samples=64, seed=0)
    assert {r.name for r in pid.failed()} & {"A1", "A2", "A3", "A4", "A6"} == {"A3"}
    report = pp.check_idapbc(robot, samples=16)
    assert report.holds and report.q_r == "pendulum"


@pytest.mark.parametrize("module", [controller, check])
def test_docstring_examples(module: object) -> None:
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)  # type: ignore[arg-type]
    assert result.attempted > 0 and result.failed == 0


def test_bad_input_names_the_cause() -> None:
    robot = pp.load_model("cart_pole")
    q = np.zeros(2)
    with pytest.raises(pp.ConfigurationError, match="positive definite"):
        pp.IDAPBC(robot, q, inertia=[[1.0, 2.0], [2.0, 1.0]])
    with pytest.raises(pp.ConfigurationError, match="symmetric"):
        pp.IDAPBC(robot, q, inertia=[[1.0, 0.5], [0.0, 1.0]])
    with pytest.raises(pp.ConfigurationError, match="damping"):
        pp.IDAPBC(robot, q, damping=-1.0)
    with pytest.raises(pp.ConfigurationError, match="potential_gain"):
        pp.IDAPBC(robot, q, potential_gain=[1.0, 2.0])
    with pytest.raises(pp.ConfigurationError, match="must contain q_r"):
        pp.IDAPBC(robot, q, domain=(0.1, 0.3))
    with pytest.raises(pp.ConfigurationError, match="lower < upper"):
        pp.IDAPBC(robot, q, domain=(0.3, -0.3))
    with pytest.raises(pp.IdaPbcError, match="equilibrium") as info:
        pp.IDAPBC(robot, [0.3, 0.0])
    assert info.value.condition == "equilibrium"
    report = pp.check_idapbc(robot, [0.3, 0.0])
    assert report.failed()[0].name == "equilibrium" and report.failed()[0].residual > 0.1


@pytest.mark.parametrize("period", [None, 1e-3])
def test_a_run_leaving_the_solved_interval_stops_as_left_domain(period):
    """A design that swings q_r past the end of its interval: the engine stops the run there
    (continuous: at the stop margin's crossing; sampled: at the tick that finds q_r outside)
    as "left_domain", named in the message; basin_map counts such a run as stopped."""
    robot = pp.load_model("cart_pendulum_incline")
    base = pp.IDAPBC(robot, np.zeros(2))
    ida = pp.IDAPBC(robot, np.zeros(2), potential_gain=2 * base.potential_gain, damping=base.K_v)
    traj = pp.simulate(
        ida, [np.deg2rad(20), -0.6], t_final=30.0, feedback=pp.Feedback(control_period=period)
    )
    assert traj.status == "left_domain", traj.message
    assert "interval" in traj.message and not traj.converged
    lo, hi = ida.interval
    s_end = traj.q[-1, ida.r]
    if period is None:  # stopped on the margin, just inside the interval
        assert lo < s_end < hi and min(s_end - lo, hi - s_end) <= 2e-3 * (hi - lo)
    grid = {"pendulum": [np.deg2rad(20)], "cart": [-0.6]}
    basin = pp.basin_map(ida, grid, 30.0, n_jobs=1)
    assert basin.counts()["stopped"] == 1


def test_plots_and_compare_take_an_ida_run():
    """The plots draw an IDA-PBC run (its H_d as the Lyapunov panel) and a basin with the
    IDA-PBC's certified region over it; compare certifies the IDA-PBC's region."""
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from pidpbc_pin.viz import plots

    robot = pp.load_model("cart_pole")
    ida = pp.IDAPBC(robot, np.zeros(2))
    traj = pp.simulate(ida, [0.1, 0.0], t_final=5.0)
    assert traj.converged
    fig = Figure()
    ax = fig.subplots()
    assert plots.plot_lyapunov(traj, ax=ax) is not None
    assert np.all(np.diff(np.asarray(traj.H_d)) <= 1e-12 * float(traj.H_d[0]))
    plots.plot_trajectory(traj)
    basin = pp.basin_map(ida, {"pole": np.linspace(-0.3, 0.3, 3)}, 5.0, n_jobs=1)
    region = pp.region_of_attraction(ida, samples=256)
    plots.plot_basin(basin, region=region)
    cmp = pp.compare([ida], pp.Scenarios(q0=[[0.1, 0.0]], t_final=5.0, region_samples=256))
    assert cmp.to_pandas().iloc[0]["region_fraction"] > 0
