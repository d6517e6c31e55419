"""The stepper for a control loop, ``ctrl.discrete(dt)``: the engine's sampled-data mode one
tick at a time, its own Pinocchio data, saturation with anti-windup, bad input.

The reference is ``simulate(ctrl, ..., control_period=dt)``: the (q, v) it recorded at its
ticks are replayed through a stepper, which must return the torques the engine held, to
``TOL_REPLAY`` (bit for bit: one code makes both ticks). The closed loops are the inclined
cart-pendulum of Sec. 6.2 of Romero et al. 2018 with the paper's gains, and the overhead
crane (two actuated coordinates).
"""

from __future__ import annotations

import contextlib
import math
import pickle
import threading
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import pidpbc_pin as pp
from pidpbc_pin.discrete import DiscretePIDPBC
from pidpbc_pin.errors import ConfigurationError, EquilibriumError, GainError

PAPER_GAINS = pp.SEC_6_2.gains  # Sec. 6.2
CRANE_GAINS = pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07)
Q0 = np.array(pp.SEC_6_2.q0)
T = 0.01

#: stepper vs engine on the same (q, v): |tau_step - tau_engine| / (1 + |tau_engine|); zero,
#: since a tick of the stepper is the engine's own (``PIDPBC.sampled_update``): bit for bit
TOL_REPLAY = 0.0
#: final regulation error [rad], [m] of the saturated closed loop after 20 s
TOL_FINAL = 1e-3


def _ticks(traj, dt: float) -> list[int]:
    """Rows of a sampled-data trajectory recorded at controller ticks, not t_final. A set-point
    change records two samples at its instant; on a tick the second (after the jump and the
    tick) holds the torque of the tick."""
    rows = []
    for k, t in enumerate(traj.t[:-1]):
        on_tick = abs(t / dt - round(t / dt)) < 1e-6
        if on_tick and traj.t[k + 1] != t:
            rows.append(k)
    return rows


def _replay(stepper, traj, dt: float, setpoints=()) -> tuple[np.ndarray, np.ndarray, list]:
    """Feed the engine's (q, v) at its ticks through the stepper: (tau, z1, rows)."""
    pending = list(setpoints)
    taus, z1s, rows = [], [], _ticks(traj, dt)
    for k in rows:
        while pending and pending[0][0] <= traj.t[k]:
            stepper.set_q_star(pending.pop(0)[1])
        taus.append(stepper.step(traj.q[k], traj.v[k]))
        z1s.append(stepper.z1)
    return np.array(taus), np.array(z1s), rows


CASES = {
    "exact": dict(
        model="cart_pendulum_incline",
        gains=PAPER_GAINS,
        q0=Q0,
        setpoints=[(0.705, [0.0, -0.3])],
        kw={},
    ),
    "filtered": dict(
        model="cart_pendulum_incline",
        gains=PAPER_GAINS.replace(KD=0.0),
        q0=Q0,
        setpoints=[],
        kw={"derivative": "filtered", "derivative_filter": (20.0, 20.0)},
    ),
    "no_cancellation": dict(
        model="cart_pendulum_incline",
        gains=PAPER_GAINS,
        q0=Q0,
        setpoints=[(0.5, [0.0, 0.2])],
        kw={"cancel_potential": False},
    ),
    "crane_m2": dict(
        model="overhead_crane",
        gains=CRANE_GAINS,
        q0=np.array([0.2, -0.1, 0.3, -0.2]),
        setpoints=[],
        kw={},
    ),
}


def _warns_if(expected: bool):
    """``pytest.warns(GainWarning)`` when ``expected``, else a context that checks nothing."""
    if expected:
        return pytest.warns(pp.GainWarning, match=r"q\* is not stabilised")
    return contextlib.nullcontext()


@pytest.mark.parametrize("case", sorted(CASES))
def test_replay_matches_the_engines_sampled_data_mode(case):
    spec = CASES[case]
    robot = pp.load_model(spec["model"])
    # the filtered case: a = b filtering of the paper's gains has an unstable fast mode
    with _warns_if(case == "filtered"):
        ctrl = pp.PIDPBC(robot, spec["gains"], np.zeros(robot.n), **spec["kw"])
    t_final = 1.2
    traj = pp.simulate(
        ctrl,
        spec["q0"],
        t_final=t_final,
        solver=pp.Solver(t_eval=np.linspace(0.0, t_final, 121)),
        feedback=pp.Feedback(control_period=T),
        setpoints=[(t, q) for t, q in spec["setpoints"]],
    )
    assert traj.success, traj.message
    stepper = ctrl.discrete(T)
    stepper.reset(spec["q0"], np.zeros(robot.n))
    taus, z1s, rows = _replay(stepper, traj, T, spec["setpoints"])
    assert len(rows) == 120, (case, len(rows))
    err = np.abs(taus - traj.tau[rows]) / (1.0 + np.abs(traj.tau[rows]))
    assert err.max() <= TOL_REPLAY, (case, float(err.max()))
    zerr = np.abs(z1s - traj.z1[rows]) / (1.0 + np.abs(traj.z1[rows]))
    assert zerr.max() <= TOL_REPLAY, (case, float(zerr.max()))
    assert stepper.ticks == 120


def test_first_step_resets_at_its_own_state(ctrl):
    auto, explicit = ctrl.discrete(T), ctrl.discrete(T)
    v0 = np.array([0.1, -0.2])
    explicit.reset(Q0, v0)
    assert np.array_equal(auto.step(Q0, v0), explicit.step(Q0, v0))
    np.testing.assert_array_equal(auto.z1, ctrl.initial_integrator(Q0))


def test_reset_with_an_explicit_integrator(ctrl):
    st = ctrl.discrete(T)
    st.reset(Q0, z1=0.25)
    np.testing.assert_array_equal(st.z1, [0.25])
    tau = st.step(Q0, np.zeros(2))
    np.testing.assert_allclose(tau, ctrl.torque(Q0, np.zeros(2), [0.25]), rtol=1e-13)


def test_set_point_change_jumps_the_integrator(ctrl):
    st = ctrl.discrete(T)
    st.reset(Q0)
    st.step(Q0, np.zeros(2))
    before = st.z1
    jump = st.set_q_star([0.0, -0.3])
    np.testing.assert_allclose(jump, ctrl.integrator_jump([0.0, -0.3]), rtol=1e-13)
    np.testing.assert_allclose(st.z1, before + jump, rtol=1e-13)
    np.testing.assert_array_equal(st.q_star, [0.0, -0.3])
    with pytest.raises(EquilibriumError, match="not an assignable equilibrium"):
        st.set_q_star([0.3, 0.0])
    np.testing.assert_array_equal(st.q_star, [0.0, -0.3])  # unchanged by the refusal
    np.testing.assert_allclose(st.z1, before + jump, rtol=1e-13)


# ---------------------------------------------------------------------------- own data
def _motion(n_steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    qs = Q0 + 0.3 * rng.standard_normal((n_steps, 2))
    vs = rng.standard_normal((n_steps, 2))
    return qs, vs


def _drive(stepper: DiscretePIDPBC, qs: np.ndarray, vs: np.ndarray) -> np.ndarray:
    stepper.reset(qs[0], vs[0])
    return np.array([stepper.step(q, v) for q, v in zip(qs, vs, strict=True)])


def test_each_stepper_has_its_own_pinocchio_data(ctrl, robot):
    a, b = ctrl.discrete(T), ctrl.discrete(T)
    assert a.controller.robot.data is not robot.data
    assert a.controller.robot.data is not b.controller.robot.data
    assert a.controller.robot.model is robot.model  # the model is shared, read only


def test_a_stepper_never_computes_on_the_controllers_data(ctrl, robot):
    """The controller's cached fast paths are bound to its robot's ``pin.Data``; the stepper's
    copy drops them, so a step leaves that data as it was."""
    xi0 = ctrl.initial_state(Q0, np.zeros(2))
    ctrl.sampled_update(Q0, np.zeros(2), xi0, T, None)  # builds the controller's fast path
    stepper = ctrl.discrete(T)
    stepper.reset(Q0)
    robot.mass_matrix(np.array([0.7, 0.3]))  # robot.data now holds M at that q
    before = robot.data.M.copy()
    stepper.step(Q0, np.array([0.1, -0.2]))
    stepper.step(Q0 + 0.05, np.array([0.1, -0.2]))
    np.testing.assert_array_equal(robot.data.M, before)


def test_a_static_form_controller_steps_as_the_integrator_form(ctrl):
    """The stepper integrates z1 by Tustin's rule whatever the form of the controller."""
    qs, vs = _motion(50, 5)
    static = ctrl.with_form("static").discrete(T)
    assert static.controller.form == "integrator"
    np.testing.assert_array_equal(_drive(static, qs, vs), _drive(ctrl.discrete(T), qs, vs))


def test_tustin_is_exact_for_a_rate_linear_in_time():
    """z(T) = z0 + a T + b T^2 / 2 for dz/dt = a + b t: the trapezoid is exact there."""
    z0, a, b = np.array([0.3, -1.0]), np.array([2.0, 0.5]), np.array([-4.0, 7.0])
    for period in (1e-3, 0.01, 0.7):
        exact = z0 + a * period + 0.5 * b * period**2
        got = pp.PIDPBC.tustin(z0, a, a + b * period, period)
        np.testing.assert_allclose(got, exact, rtol=0, atol=1e-15)


def test_two_steppers_in_two_threads_match_serial(ctrl, robot):
    inputs = [_motion(400, seed) for seed in (1, 2)]
    serial = [_drive(ctrl.discrete(T), qs, vs) for qs, vs in inputs]
    results: dict[int, np.ndarray] = {}
    barrier = threading.Barrier(3)

    def work(i: int) -> None:
        st = ctrl.discrete(T)
        barrier.wait()
        results[i] = _drive(st, *inputs[i])

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for th in threads:
        th.start()
    barrier.wait()
    rng = np.random.default_rng(3)
    for _ in range(400):  # the robot's own data in use at the same time, from this thread
        robot.mass_matrix(rng.uniform(-1, 1, 2))
    for th in threads:
        th.join(timeout=120)
    for i in range(2):
        np.testing.assert_array_equal(results[i], serial[i])


def _drive_pickled(blob: bytes, qs: np.ndarray, vs: np.ndarray) -> np.ndarray:
    return _drive(pickle.loads(blob), qs, vs)


def test_a_stepper_sent_to_another_process_gives_the_same_torques(ctrl):
    qs, vs = _motion(200, 4)
    here = _drive(ctrl.discrete(T), qs, vs)
    blob = pickle.dumps(ctrl.discrete(T))
    with ProcessPoolExecutor(max_workers=1, mp_context=get_context("spawn")) as pool:
        there = pool.submit(_drive_pickled, blob, qs, vs).result(timeout=300)
    np.testing.assert_array_equal(there, here)


# ---------------------------------------------------------------------------- saturation
def _closed_loop(ctrl, robot, t_final: float, **kw) -> dict:
    """The stepper on the Pinocchio plant: (q, v) at each tick, held torque integrated
    accurately in between (solve_ivp), set point -0.3 m from 5 s on."""
    st = ctrl.discrete(T, **kw)
    q, v = Q0.copy(), np.zeros(2)
    st.reset(q, v)
    taus, frozen, sync = [], 0, []
    for k in range(int(round(t_final / T))):
        if k == 500:
            st.set_q_star([0.0, -0.3])
        z1_before = st.z1
        tau = st.step(q, v)
        taus.append(tau)
        if st.frozen:
            frozen += 1
            np.testing.assert_array_equal(st.z1, z1_before)  # held, not integrated
        if not st.saturated:
            sync.append(np.array_equal(st.z1, st.z1_pid))

        def rhs(t, x, tau=tau):
            return np.concatenate([x[2:], robot.forward_dynamics(x[:2], x[2:], tau)])

        sol = solve_ivp(rhs, (0.0, T), np.concatenate([q, v]), rtol=1e-10, atol=1e-12)
        q, v = sol.y[:2, -1], sol.y[2:, -1]
    return dict(q=q, q_star=st.q_star, tau=np.array(taus), frozen=frozen, sync=sync, stepper=st)


def test_limits_never_reached_change_nothing(ctrl):
    qs, vs = _motion(200, 5)
    free = _drive(ctrl.discrete(T), qs, vs)
    wide = _drive(ctrl.discrete(T, torque_limits=1e6), qs, vs)
    np.testing.assert_array_equal(wide, free)


def test_saturation_clips_and_conditional_integration_keeps_the_equilibrium(ctrl, robot):
    """5.5 N against a peak demand of 7.1 N: 25 saturated ticks; z1 is held on the ticks
    where integrating would push the torque further out, and is the paper's integrator
    again once the torque is back inside, so the loop still settles at q*."""
    res = _closed_loop(ctrl, robot, 20.0, torque_limits=5.5)
    assert np.all(np.abs(res["tau"]) <= 5.5)
    assert np.sum(np.isclose(np.abs(res["tau"]), 5.5)) >= 10
    assert res["frozen"] >= 1, "the anti-windup never acted in this scenario"
    assert all(res["sync"]), "z1 differs from the paper's integrator outside saturation"
    st = res["stepper"]
    np.testing.assert_array_equal(st.z1, st.z1_pid)
    assert np.max(np.abs(res["q"] - res["q_star"])) < TOL_FINAL, res["q"]
    plain = _closed_loop(ctrl, robot, 20.0, torque_limits=5.5, anti_windup=None)
    assert plain["frozen"] == 0 and all(plain["sync"])
    assert np.max(np.abs(plain["q"] - plain["q_star"])) < TOL_FINAL


def test_urdf_effort_limits(robot):
    """The URDF's <limit effort> of the actuated joint (the cart's 1000 N lowered to 2.5 N)."""
    np.testing.assert_array_equal(
        pp.PIDPBC(robot, PAPER_GAINS, np.zeros(2))
        .discrete(T, torque_limits="urdf")
        .torque_limits[1],
        [1000.0],
    )
    xml = robot.urdf_xml.replace('effort="1000.0"', 'effort="2.5"')
    assert xml != robot.urdf_xml
    other = pp.Robot.from_urdf(xml, ["cart"], gravity=robot.gravity, name="limited")
    c = pp.PIDPBC(other, PAPER_GAINS, np.zeros(2))
    st = c.discrete(T, torque_limits="urdf")
    np.testing.assert_array_equal(st.torque_limits[1], [2.5])
    tau = _drive(st, *_motion(50, 7))
    assert np.abs(tau).max() == pytest.approx(2.5)


def test_asymmetric_limits(ctrl):
    qs, vs = _motion(100, 6)
    tau = _drive(ctrl.discrete(T, torque_limits=([-0.5], [2.0])), qs, vs)
    assert tau.min() >= -0.5 and tau.max() <= 2.0
    assert np.isclose(tau.min(), -0.5) and np.isclose(tau.max(), 2.0)


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "dt, kw, message",
    [
        (0.0, {}, r"dt must be finite and > 0 \[s\], got 0\.0"),
        (-0.01, {}, r"dt must be finite and > 0 \[s\]"),
        ("abc", {}, r"dt must be a number > 0 \[s\], got str 'abc'"),
        (True, {}, r"dt must be a number > 0 \[s\], got bool True"),
        (math.nan, {}, r"dt must be finite and > 0 \[s\], got nan"),
        (1e-9, {}, r"dt = 1e-09 s is outside the accepted range \[1e-06, 10\] s"),
        (T, {"torque_limits": "abc"}, r"torque_limits must be None, 'urdf', a positive bound"),
        (T, {"torque_limits": [1.0, 2.0, 3.0]}, r"torque_limits .* got shape \(3,\)"),
        (T, {"torque_limits": ([1.0], [-1.0])}, r"lower < upper"),
        (T, {"torque_limits": math.nan}, r"lower < upper and no NaN"),
        (T, {"torque_limits": ([0.5], [1.0])}, r"must contain tau = 0"),
        (T, {"anti_windup": "yes"}, r"anti_windup must be 'conditional' or None, got 'yes'"),
        (T, {"anti_windup": True}, r"anti_windup must be 'conditional' or None, got True"),
    ],
)
def test_bad_arguments_are_named(ctrl, dt, kw, message):
    with pytest.raises(ConfigurationError, match=message):
        ctrl.discrete(dt, **kw)


def test_not_a_controller():
    with pytest.raises(ConfigurationError, match="controller must be a pidpbc_pin.PIDPBC"):
        DiscretePIDPBC(None, T)


@pytest.mark.parametrize(
    "q, v, message",
    [
        ("0 0", [0.0, 0.0], r"q must be 2 finite numbers .* got str '0 0'"),
        ([0.0, math.nan], [0.0, 0.0], r"q has non-finite entries \(NaN or inf\) at cart"),
        ([0.0, 0.0], [0.0], r"v has shape \(1,\); expected \(2,\)"),
        ([0.0, 0.0], [[0.0, 0.0], [0.0, 0.0]], r"v has shape \(2, 2\)"),
        ([0.0, True], [0.0, 0.0], r"q must be 2 finite numbers"),
        ([10**400, 0.0], [0.0, 0.0], r"q must be 2 finite numbers"),
    ],
)
def test_bad_measurements_leave_the_state_unchanged(ctrl, q, v, message):
    st = ctrl.discrete(T)
    st.reset(Q0)
    st.step(Q0, np.zeros(2))
    z1, ticks = st.z1, st.ticks
    with pytest.raises(ConfigurationError, match=message):
        st.step(q, v)
    np.testing.assert_array_equal(st.z1, z1)
    assert st.ticks == ticks


def test_singular_gain_is_a_gain_error_and_leaves_the_state_unchanged(robot):
    """KD chosen so that det K(q_u) = 0 at q_u = 0.5 rad: K = ke + KD * gamma(q_u)."""
    ctrl0 = pp.PIDPBC(robot, PAPER_GAINS, np.zeros(2))
    q_bad = np.array([0.5, 0.0])
    k_minus_ke = (ctrl0.nonlinear_gain(q_bad)[0, 0] - PAPER_GAINS.ke) / PAPER_GAINS.KD
    kd = -PAPER_GAINS.ke / k_minus_ke
    gains = PAPER_GAINS.replace(KD=kd)
    with pytest.warns(pp.GainWarning, match=r"q\* is not stabilised"):
        c = pp.PIDPBC(robot, gains, np.zeros(2), check_class=False)
    assert abs(c.det_gain(q_bad)) < 1e-9
    st = c.discrete(T)
    st.reset(Q0)
    st.step(np.zeros(2), np.zeros(2))
    z1 = st.z1
    with pytest.raises(GainError, match="K\\(q_u\\) is singular"):
        st.step(q_bad, np.zeros(2))
    np.testing.assert_array_equal(st.z1, z1)


# ---------------------------------------------------------------------------- the example
def _example():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "hardware_loop.py"
    spec = importlib.util.spec_from_file_location("hardware_loop", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_example_hardware_loop_regulates_on_the_pinocchio_plant(capsys):
    ex = _example()
    assert ex.main(["--t-final", "10"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("plant pinocchio: 1000 ticks of 10 ms"), out
    res = ex.run("pinocchio", 10.0)
    assert np.max(np.abs(res["error"])) < TOL_FINAL, res
    assert res["peak"] <= ex.TORQUE_LIMIT and res["saturated"] > 0


def test_example_hardware_loop_on_mujoco_agrees_with_pinocchio():
    pytest.importorskip("mujoco", reason="the mujoco extra is not installed")
    try:
        import pidpbc_pin.simulation.mujoco  # noqa: F401
    except ImportError as exc:
        pytest.skip(f"the MuJoCo plant is not in this build: {exc}")
    ex = _example()
    pin_run, mj_run = ex.run("pinocchio", 10.0), ex.run("mujoco", 10.0)
    assert np.max(np.abs(mj_run["error"])) < TOL_FINAL, mj_run
    np.testing.assert_allclose(mj_run["error"], pin_run["error"], atol=1e-5)


# ---------------------------------------------------------------------------- saturated tick
def _sprung_and_continuous() -> dict[str, pp.PIDPBC]:
    """The cart-pole with a spring on the cart (springs: the checked tick, the law and
    PIDPBC.tustin) and with a continuous hinge (nq != nv: the tick maps configurations
    itself)."""
    plain = pp.load_model("cart_pole")
    act = list(plain.actuated_joints)
    sprung = pp.Robot.from_urdf(plain.urdf_xml, actuated=act, springs={act[0]: 3.0})
    cont_xml = plain.urdf_xml.replace('type="revolute"', 'type="continuous"')
    continuous = pp.Robot.from_urdf(cont_xml, actuated=act)
    assert continuous.has_continuous_joints and sprung.has_springs
    # the paper's gains are the inclined cart-pendulum's: on the cart-pole they do not
    # stabilise q* (only the tick's arithmetic is tested here)
    with pytest.warns(pp.GainWarning, match=r"q\* is not stabilised"):
        springs = pp.PIDPBC(sprung, PAPER_GAINS, np.zeros(2))
    with pytest.warns(pp.GainWarning, match=r"q\* is not stabilised"):
        cont = pp.PIDPBC(continuous, PAPER_GAINS, np.zeros(2))
    return {"springs": springs, "continuous": cont}


def _saturating_case(name: str) -> tuple[pp.PIDPBC, np.ndarray, np.ndarray, float]:
    """(controller, qs, vs, bound): a sampled-data transient and 0.4 of its peak torque."""
    if name in ("springs", "continuous"):
        ctrl, q0 = _sprung_and_continuous()[name], np.full(2, 0.2)
    else:
        spec = CASES[name]
        robot = pp.load_model(spec["model"])
        ctrl, q0 = pp.PIDPBC(robot, spec["gains"], np.zeros(robot.n), **spec["kw"]), spec["q0"]
    traj = pp.simulate(
        ctrl,
        q0,
        t_final=1.0,
        solver=pp.Solver(t_eval=np.linspace(0, 1, 101)),
        feedback=pp.Feedback(control_period=T),
    )
    free = ctrl.discrete(T)
    free.reset(traj.q[0], traj.v[0])
    peak = max(float(np.max(np.abs(free.step(q, v)))) for q, v in zip(traj.q, traj.v, strict=True))
    return ctrl, traj.q, traj.v, 0.4 * peak


#: tick of a set-point change to q* = (0, -0.3) in the saturated replays of the cart-pendulum
#: (from Q0 alone the anti-windup never holds z1 there)
SWITCH = (60, np.array([0.0, -0.3]))


def _switch(case: str, k: int) -> np.ndarray | None:
    return SWITCH[1] if k == SWITCH[0] and case in ("exact", "no_cancellation") else None


def _reference_anti_windup(case, ctrl, qs, vs, bound):
    """Conditional integration with resynchronisation written out from the module docstring
    on the controller's public, checked calls: ``evaluate`` (a new pass over the dynamics
    for every torque), ``PIDPBC.tustin`` and, at a set-point change, ``integrator_jump``.
    Rows (tau, z1, z1_pid, frozen, saturated)."""
    z1 = z1_pid = np.asarray(ctrl.initial_integrator(qs[0]), dtype=float)
    y_prev, rows = None, []
    for k, (q, v) in enumerate(zip(qs, vs, strict=True)):
        q_new = _switch(case, k)
        if q_new is not None:
            jump = ctrl.integrator_jump(q_new)
            ctrl, z1, z1_pid = ctrl.with_setpoint(q_new), z1 + jump, z1_pid + jump
        y = ctrl.evaluate(q, v, z1_pid)[1]  # y_d: the compiled kernel's, z1 does not enter
        pid_new = z1_pid if y_prev is None else pp.PIDPBC.tustin(z1_pid, y_prev, y, T)
        tau = ctrl.evaluate(q, v, pid_new)[0]
        new, frozen, saturated = pid_new, False, bool(np.any(np.abs(tau) > bound))
        if saturated and y_prev is not None:
            cand = pid_new if np.array_equal(z1, z1_pid) else pp.PIDPBC.tustin(z1, y_prev, y, T)
            tau_cand, tau_old = ctrl.evaluate(q, v, cand)[0], ctrl.evaluate(q, v, z1)[0]
            out = ((tau_cand > bound) & (tau_cand > tau_old)) | (
                (tau_cand < -bound) & (tau_cand < tau_old)
            )
            frozen = bool(np.any(out))
            new, tau = (z1.copy(), tau_old) if frozen else (cand, tau_cand)
        tau = np.clip(tau, -bound, bound)
        z1, z1_pid, y_prev = new, pid_new, y
        rows.append(np.concatenate([tau, z1, z1_pid, [frozen, saturated]]))
    return np.array(rows)


def _saturated_replay(case: str, st: DiscretePIDPBC, qs: np.ndarray, vs: np.ndarray) -> np.ndarray:
    """The stepper's rows (tau, z1, z1_pid, frozen, saturated) along (qs, vs)."""
    st.reset(qs[0], vs[0])
    rows = []
    for k, (q, v) in enumerate(zip(qs, vs, strict=True)):
        if _switch(case, k) is not None:
            st.set_q_star(_switch(case, k))
        tau = st.step(q, v)
        rows.append(np.concatenate([tau, st.z1, st.z1_pid, [st.frozen, st.saturated]]))
    return np.array(rows)


@pytest.mark.parametrize("case", ["exact", "no_cancellation", "crane_m2", "springs", "continuous"])
def test_saturated_ticks_match_the_anti_windup_written_out(case):
    """The clamp reuses the tick's M, C, grad V (read back from the stepper's own data);
    the reference evaluates every torque afresh: the same numbers, bit for bit, on ticks
    where z1 is held, released and resynchronised."""
    ctrl, qs, vs, bound = _saturating_case(case)
    got = _saturated_replay(case, ctrl.discrete(T, torque_limits=bound), qs, vs)
    ref = _reference_anti_windup(case, ctrl, qs, vs, bound)
    assert ref[:, -2].sum() >= 3, (case, "too few held ticks to test the clamp")
    assert ref[:, -1].sum() > ref[:, -2].sum(), (case, "no saturated tick that integrates")
    np.testing.assert_array_equal(got, ref, err_msg=case)


class _CountingPinocchio:
    """Counts the calls of crba, computeCoriolisMatrix and computeGeneralizedGravity (the
    real functions are called)."""

    NAMES = ("crba", "computeCoriolisMatrix", "computeGeneralizedGravity")

    def __init__(self, monkeypatch) -> None:
        import pinocchio as pin

        self.calls = dict.fromkeys(self.NAMES, 0)
        for name in self.NAMES:
            real = getattr(pin, name)

            def counted(*args, _real=real, _name=name):
                self.calls[_name] += 1
                return _real(*args)

            monkeypatch.setattr(pin, name, counted)


@pytest.mark.parametrize("case", ["exact", "crane_m2", "springs", "continuous"])
def test_the_clamp_adds_no_pass_over_the_dynamics(case, monkeypatch):
    """A saturated tick, held or integrating, calls crba, Coriolis and gravity as often as
    the unsaturated tick at the same measurement: once each on the compiled tick (no
    springs, nq = nv); the NumPy tick of springs or continuous joints makes its own two."""
    ctrl, qs, vs, bound = _saturating_case(case)
    counter = _CountingPinocchio(monkeypatch)  # before the steppers build their fast tick
    st, free = ctrl.discrete(T, torque_limits=bound), ctrl.discrete(T)
    st.reset(qs[0], vs[0])
    free.reset(qs[0], vs[0])
    held = 0
    for k, (q, v) in enumerate(zip(qs, vs, strict=True)):
        if _switch(case, k) is not None:
            st.set_q_star(_switch(case, k))  # (its quadratures are not a tick's)
            free.set_q_star(_switch(case, k))
        c0 = dict(counter.calls)
        free.step(q, v)
        c1 = dict(counter.calls)
        st.step(q, v)
        c2 = dict(counter.calls)
        held += st.frozen
        free_calls = {name: c1[name] - c0[name] for name in counter.NAMES}
        sat_calls = {name: c2[name] - c1[name] for name in counter.NAMES}
        assert sat_calls == free_calls, (case, k, st.saturated, st.frozen)
        if case in ("exact", "crane_m2"):
            assert set(sat_calls.values()) == {1}, (case, k, sat_calls)
    assert held >= 3, case


class _OwnEvaluate(pp.PIDPBC):
    """A subclass with its own ``evaluate`` (the same law) that leaves its robot's
    ``pin.Data`` at another configuration: the clamp must not take the tick's dynamics
    terms from there."""

    def evaluate(self, q, v, z1, z2=None):
        out = super().evaluate(q, v, z1, z2)
        self.robot.mass_matrix(np.asarray(q) + 0.3)
        return out


#: a subclass's tick (its own evaluate, y_d by NumPy) against the compiled one: rounding
TOL_SUBCLASS = 1e-12


def test_a_subclass_with_its_own_evaluate_saturates_as_the_plain_controller():
    ctrl, qs, vs, bound = _saturating_case("crane_m2")
    sub = _OwnEvaluate(ctrl.robot, CRANE_GAINS, np.zeros(4))
    plain = _saturated_replay("crane_m2", ctrl.discrete(T, torque_limits=bound), qs, vs)
    got = _saturated_replay("crane_m2", sub.discrete(T, torque_limits=bound), qs, vs)
    np.testing.assert_array_equal(got[:, -2:], plain[:, -2:])  # held and saturated ticks
    assert plain[:, -2].sum() >= 3
    np.testing.assert_allclose(got[:, :-2], plain[:, :-2], rtol=TOL_SUBCLASS, atol=TOL_SUBCLASS)
