"""The fused closed-loop vector field of the LQR baseline (``LQR.model_field``).

The field computes tau = tau* - K (x - x*) and qdd = M^-1 (G tau - C qdot - grad V) from
crba's M, the Coriolis matrix and gravity in one compiled call. Checked here: on every
bundled model the LQR applies to, at seeded random states and weights, the field against
the LQR's own law in NumPy (``tau* - K @ (x - x*)``) followed by ``pin.aba``, and against
the equations of motion from the Robot's M, C and grad V (a residual); the compiled torque
against NumPy's; the engine's fast vector field against its checked one (the same bits),
with every controller of a set-point schedule; whole runs fused against the checked path
(the same bits) and against the run over ``pin.aba``; the fallback at non-finite values;
and where the field does not apply.
"""

from __future__ import annotations

import inspect
import pickle

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin.analysis import lqr as lqrmod
from pidpbc_pin.simulation import closed_loop, options
from pidpbc_pin.simulation.engine import simulate

#: |tau_compiled - tau_numpy|_inf / max(|tau*|, |K|_inf |x - x*|_inf): the two sum the
#: same products in other orders (measured: <= 4.2e-16 on every bundled model)
TORQUE_RTOL = 1e-14
#: |qdd - qdd_aba|_inf / |qdd_aba|_inf, the field against pin.aba under NumPy's torque: LU
#: of M against the articulated-body recursion, plus the torques' rounding (measured:
#: <= 1.2e-14, the inclined cart-pendulum)
ACC_RTOL = 1e-13
#: |M qdd + C qdot + grad V - G tau|_inf relative to the largest term (measured: <= 5.1e-16)
EOM_RTOL = 1e-14
#: states of a fused run against the run over pin.aba, DOP853 at rtol 1e-9 [rad, m, rad/s,
#: m/s] (measured: <= 1.7e-13 on the 3 s runs below, with the same nfev)
RUN_ATOL = 1e-12
#: their recorded torques, relative to the largest: K times the states' difference
#: (measured: <= 8.3e-14, the inclined cart-pendulum)
RUN_TAU_RTOL = 1e-12

BUNDLED = sorted(pp.bundled_models())
#: the bundled models without springs or continuous joints
FUSED = ["cart_pendulum_incline", "cart_pole", "overhead_crane", "spherical_pendulum_puck"]


def _q_star(robot):
    q = np.zeros(robot.n)
    q[robot.s :] = 0.2
    return q


def _lqr(name, seed=None):
    """The LQR at q* = (q_u = 0, q_a = 0.2), default weights, or random diagonal ones for
    a seed."""
    robot = pp.load_model(name)
    if seed is None:
        return pp.LQR(robot, _q_star(robot))
    rng = np.random.default_rng(seed)
    Q = np.diag(rng.uniform(0.1, 20.0, 2 * robot.n))
    R = np.diag(rng.uniform(0.1, 5.0, robot.m))
    return pp.LQR(robot, _q_star(robot), Q=Q, R=R)


def _numpy_torque(ctrl, q, v):
    """The law written out independently of the compiled kernel."""
    return ctrl.tau_star - ctrl.K @ np.concatenate([q - ctrl.q_star, v])


def _torque_error(ctrl, q, v, tau):
    """|tau - tau_numpy|_inf relative to the largest term of the law."""
    e = np.concatenate([q - ctrl.q_star, v])
    scale = max(np.abs(ctrl.tau_star).max(), (np.abs(ctrl.K) @ np.abs(e)).max())
    return float(np.abs(tau - _numpy_torque(ctrl, q, v)).max()) / scale


def _relative(a, b):
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def _random_state(rng, robot):
    return rng.uniform(-1.0, 1.0, robot.n), rng.normal(0.0, 1.0, robot.n)


def test_the_field_applies_where_the_model_is_plain():
    have = [name for name in BUNDLED if _lqr(name).model_field() is not None]
    assert have == FUSED  # springs and a continuous joint keep the general path
    assert pp.load_model("two_mass_spring").has_springs
    assert pp.load_model("inertia_wheel_pendulum").has_continuous_joints


@pytest.mark.parametrize("name", FUSED)
def test_the_field_is_the_law_then_pin_aba(name):
    worst_tau = worst_acc = worst_eom = 0.0
    for trial in range(4):
        ctrl = _lqr(name, seed=trial)
        robot, n = ctrl.robot, ctrl.robot.n
        field = ctrl.model_field()
        rng = np.random.default_rng(100 + trial)
        for _ in range(25):
            q, v = _random_state(rng, robot)
            x = np.concatenate([q, v])
            out, ok = field(x)
            assert ok and out.shape == (2 * n,) and out.dtype == np.float64, name
            assert np.array_equal(out[:n], v), name
            tau_np = _numpy_torque(ctrl, q, v)
            tau = ctrl.torque(q, v)
            worst_tau = max(worst_tau, _torque_error(ctrl, q, v, tau))
            ref = robot.forward_dynamics(q, v, tau_np)  # pin.aba
            own = robot.forward_dynamics(q, v, ctrl.control(q, v)[0])
            worst_acc = max(worst_acc, _relative(out[n:], ref), _relative(out[n:], own))
            # the equations of motion from the Robot's own M, C, grad V
            M, C = robot.mass_matrix(q), robot.coriolis_matrix(q, v)
            gV = robot.potential_gradient(q)
            Gtau = np.concatenate([np.zeros(robot.s), tau])
            terms = [M @ out[n:], C @ v, gV, Gtau]
            res = terms[0] + terms[1] + terms[2] - terms[3]
            worst_eom = max(
                worst_eom, float(np.abs(res).max() / max(np.abs(t).max() for t in terms))
            )
    assert worst_tau <= TORQUE_RTOL, (name, worst_tau)
    assert worst_acc <= ACC_RTOL, (name, worst_acc)
    assert worst_eom <= EOM_RTOL, (name, worst_eom)


@pytest.mark.parametrize("name", BUNDLED)
def test_the_compiled_torque_is_the_numpy_law(name):
    ctrl = _lqr(name, seed=7)
    rng = np.random.default_rng(8)
    worst = 0.0
    for _ in range(30):
        q, v = _random_state(rng, ctrl.robot)
        tau = ctrl.torque(q, v)
        worst = max(worst, _torque_error(ctrl, q, v, tau))
        a, xi_dot = ctrl.control(q, v, np.zeros(0))
        b, xi_dot_b = ctrl.control_unchecked(q, v, np.zeros(0))
        assert np.array_equal(a, tau) and np.array_equal(b, tau), name
        assert xi_dot.shape == xi_dot_b.shape == (0,)
    assert worst <= TORQUE_RTOL, (name, worst)


def _loop(ctrl, q0, setpoints=(), t_final=3.0, **changes):
    kw = {
        k: p.default
        for k, p in inspect.signature(simulate).parameters.items()
        if k not in ("ctrl", "q0", "v0", "t_final", "setpoints", "deprecated")
    }
    kw.update(changes)
    return closed_loop.ClosedLoop(options.make_options(ctrl, q0, None, t_final, setpoints, kw))


@pytest.mark.parametrize("name", FUSED)
def test_fast_field_is_the_checked_one_with_every_controller_of_a_schedule(name):
    ctrl = _lqr(name)
    n = ctrl.robot.n
    q_other = _q_star(ctrl.robot)
    q_other[ctrl.robot.s :] = -0.1
    loop = _loop(ctrl, np.full(n, 0.1), setpoints=[(1.0, q_other)])
    assert loop.fused
    fast = loop.continuous_rhs()
    rng = np.random.default_rng(13)
    for seg in (0, 1):
        if seg:
            loop.switch(1, loop.initial_state())
            assert np.array_equal(loop.ctrl.q_star, q_other)
        for _ in range(20):
            x = loop.initial_state()
            x += rng.normal(0.0, 0.3, 2 * n)
            a, b = fast(0.0, x), loop.rhs(0.0, x)
            assert _relative(a, b) <= ACC_RTOL, (name, seg, a - b)
            tau = _numpy_torque(loop.ctrl, x[:n], x[n:])
            ref = ctrl.robot.forward_dynamics(x[:n], x[n:], tau)
            assert _relative(b[n:], ref) <= ACC_RTOL, name
    assert loop.monitor.nfev == 80


def _checked_only(monkeypatch):
    """Make the engine evaluate every step on its checked path (``ClosedLoop.rhs``)."""
    monkeypatch.setattr(closed_loop.ClosedLoop, "continuous_rhs", lambda self: self.rhs)


@pytest.mark.parametrize("name", FUSED)
def test_the_fused_run_is_the_checked_run_and_the_pin_aba_run(name, monkeypatch):
    ctrl = _lqr(name)
    n = ctrl.robot.n
    q0 = _q_star(ctrl.robot) + 0.15
    kw = {"t_final": 3.0, "solver": pp.Solver(n_out=61, rtol=1e-9, atol=1e-11)}
    assert _loop(ctrl, q0).fused
    fused = pp.simulate(ctrl, q0, **kw)
    with monkeypatch.context() as mp:
        _checked_only(mp)
        checked = pp.simulate(ctrl, q0, **kw)
    with monkeypatch.context() as mp:
        mp.setattr(type(ctrl), "model_field", lambda self: None)
        assert not _loop(ctrl, q0).fused
        general = pp.simulate(ctrl, q0, **kw)
    assert fused.success and checked.success and general.success
    assert fused.nfev == checked.nfev == general.nfev, (fused.nfev, checked.nfev, general.nfev)
    for other in (checked, general):
        for a, b in ((fused.q, other.q), (fused.v, other.v)):
            assert np.abs(a - b).max() <= RUN_ATOL, (name, np.abs(a - b).max())
        dtau = _relative(fused.tau, other.tau)
        assert dtau <= RUN_TAU_RTOL, (name, dtau)
    # and it regulates: the CARE's Lyapunov function has fallen along the run
    V0, V1 = ctrl.lyapunov(q0, np.zeros(n)), ctrl.lyapunov(fused.q[-1], fused.v[-1])
    assert V1 < V0, (name, V0, V1)
    assert fused.q.shape == (61, n)


def test_a_non_finite_state_is_redone_and_named_by_the_checked_field():
    ctrl = _lqr("cart_pendulum_incline")
    loop = _loop(ctrl, np.array([0.1, 0.3]))
    x = loop.initial_state()
    x[0] = np.nan
    out, ok = ctrl.model_field()(x)
    assert not ok
    res = loop.continuous_rhs()(0.0, x)
    assert np.all(np.isnan(res))
    assert loop.monitor.bad_what == "the integrator's trial state"
    assert loop.monitor.nfev == 1  # counted once, by the checked field


def test_an_overflowing_acceleration_is_redone_and_named_by_the_checked_field():
    ctrl = _lqr("overhead_crane")
    loop = _loop(ctrl, np.full(4, 0.1))
    x = loop.initial_state()
    x[4] = 1e200  # C qdot overflows; tau stays finite
    with np.errstate(over="ignore"):  # the checks' |x|^2 overflows too (then entry by entry)
        assert np.all(np.isfinite(ctrl.torque(x[:4], x[4:])))
        out, ok = ctrl.model_field()(x)
        assert not ok and not np.all(np.isfinite(out))
        res = loop.continuous_rhs()(0.0, x)
    assert not np.all(np.isfinite(res))
    assert loop.monitor.bad_what == "the closed-loop vector field (forward dynamics)"
    assert loop.monitor.nfev == 1


class _Saturated(pp.LQR):
    """An LQR whose torque is clipped: another law, which the field must not bypass."""

    def torque(self, q, v):
        return np.clip(super().torque(q, v), -0.5, 0.5)


class _OtherError(pp.LQR):
    """An LQR that wraps the angle error: another law through ``error``."""

    def error(self, q, v):
        e = super().error(q, v)
        e[0] = np.arctan2(np.sin(e[0]), np.cos(e[0]))
        return e


class _OtherControl(pp.LQR):
    def control(self, q, v, xi=None):
        tau, rate = super().control(q, v, xi)
        return 2.0 * tau, rate


@pytest.mark.parametrize("cls", [_Saturated, _OtherError, _OtherControl])
def test_a_subclass_with_its_own_law_keeps_it(cls):
    robot = pp.load_model("cart_pendulum_incline")
    ctrl = cls(robot, np.zeros(2))
    assert ctrl.model_field() is None
    assert not _loop(ctrl, np.array([0.2, 0.4])).fused
    q, v = np.array([4.0, 0.4]), np.array([0.5, -2.0])
    a, _ = ctrl.control(q, v, np.zeros(0))
    b, _ = ctrl.control_unchecked(q, v, np.zeros(0))
    plain = pp.LQR(robot, np.zeros(2)).control(q, v)[0]
    assert np.array_equal(a, b) and not np.allclose(a, plain), cls.__name__
    tr = pp.simulate(ctrl, np.array([0.2, 0.1]), t_final=0.2, solver=pp.Solver(n_out=3))
    assert tr.success
    np.testing.assert_array_equal(tr.tau[0], ctrl.control(tr.q[0], tr.v[0])[0])


def test_a_subclass_with_the_same_law_keeps_the_field():
    class Named(pp.LQR):
        def __repr__(self):
            return "Named()"

    ctrl = Named(pp.load_model("cart_pole"), np.zeros(2))
    assert ctrl.model_field() is not None
    assert ctrl.with_setpoint(np.array([0.0, 0.3])).model_field() is not None


@pytest.mark.parametrize("name", ["two_mass_spring", "inertia_wheel_pendulum"])
def test_springs_and_continuous_joints_keep_the_general_path(name):
    ctrl = _lqr(name)
    assert ctrl.model_field() is None
    q0 = _q_star(ctrl.robot) + 0.05
    assert not _loop(ctrl, q0).fused
    tr = pp.simulate(ctrl, q0, t_final=1.0, solver=pp.Solver(n_out=3))
    assert tr.success and np.all(np.isfinite(tr.q))


def test_a_controller_pickles_after_a_fused_run():
    ctrl = _lqr("overhead_crane")
    q0 = np.full(4, 0.1)
    tr = pp.simulate(ctrl, q0, t_final=0.5, solver=pp.Solver(n_out=2))
    assert tr.success and "_field" in ctrl.__dict__
    back = pickle.loads(pickle.dumps(ctrl))
    assert not any(key in back.__dict__ for key in lqrmod._CACHES)
    assert back.model_field() is not None
    again = pp.simulate(back, q0, t_final=0.5, solver=pp.Solver(n_out=2))
    assert np.array_equal(again.q, tr.q) and again.nfev == tr.nfev


def test_the_field_checks_nothing_and_bad_input_stays_with_control():
    ctrl = _lqr("cart_pole")
    with pytest.raises(pp.PidPbcError, match="q"):
        ctrl.control(np.zeros(3), np.zeros(2))
    with pytest.raises(pp.PidPbcError, match="v"):
        ctrl.torque(np.zeros(2), np.array([np.nan, 0.0]))


def test_worker_processes_run_the_fused_field_bit_for_bit():
    """simulate_many pickles the LQR to joblib's processes, which rebuild the field."""
    ctrl = _lqr("overhead_crane")
    q0s = ctrl.q_star + np.array(
        [[0.1, 0.0, 0.0, 0.1], [-0.1, 0.05, 0.1, 0.0], [0.0, 0.1, 0.0, 0.2]]
    )
    kw = {"t_final": 1.0, "solver": pp.Solver(n_out=5), "keep_trajectories": True}
    serial = pp.simulate_many(ctrl, q0s, n_jobs=1, **kw)
    par = pp.simulate_many(ctrl, q0s, n_jobs=2, chunk_size=1, **kw)
    assert par.workers == 2
    for a, b, q0 in zip(serial.trajectories, par.trajectories, q0s, strict=True):
        assert a.success and b.success
        assert np.array_equal(a.q, b.q) and np.array_equal(a.v, b.v) and a.nfev == b.nfev
        alone = pp.simulate(ctrl, q0, t_final=1.0, solver=pp.Solver(n_out=5))
        assert np.array_equal(alone.q, a.q)
