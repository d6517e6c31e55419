"""``engine="mujoco"`` on any time grid: t_final, t_eval and set-point times off the tick grid.

The rule (``pidpbc_pin.simulation.mujoco.run_mujoco``): the ticks stay at k T; an interval
between consecutive instants (ticks, set-point times, t_final) is integrated in
ceil(L / h) equal MuJoCo steps (shortened ones where it ends off the grid), so the run ends
on t_final exactly; an output time inside a step is one RK4 step of the partial length from
the step's start, which is then put back. These are the Pinocchio engine's own fixed steps
and samples, so at the same h the two engines agree to round-off of their dynamics codes
(TOL_SAME_RK4, as in tests/test_mujoco.py); against a finer run, the samples off the step
grid have the run's own O(h^4) error, no interpolation error on top.

MuJoCo is started for real (no mocks) on the bundled inclined cart-pendulum (Sec. 6.2).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import pidpbc_pin as pp

mujoco = pytest.importorskip("mujoco", reason="MuJoCo engine tests need pip install .[mujoco]")

Q0 = np.array([math.radians(20.0), -0.6])
#: notebook 03's horizon ``15 / decay`` for a decay rate that is no round number [1/s]
T_FINAL = 15.0 / 7.3
#: MuJoCo's RK4 and the Pinocchio engine's fixed-step RK4 at the same steps: the same
#: scheme on the same equations of motion, apart only in the round-off of the two dynamics
#: codes (and MuJoCo's inertia floors, relative 1e-12); as in tests/test_mujoco.py
#: (measured here: 6e-12 over 2 s).
TOL_SAME_RK4 = 1e-10


@pytest.fixture(scope="module")
def ctrl():
    robot = pp.load_model("cart_pendulum_incline")
    return pp.PIDPBC(robot, pp.SEC_6_2.gains, np.zeros(2))


def _diff(a, b):
    """max(|q_a - q_b|, |v_a - v_b|) per sample."""
    assert a.t.shape == b.t.shape
    return np.maximum(np.abs(a.q - b.q).max(axis=1), np.abs(a.v - b.v).max(axis=1))


@pytest.mark.parametrize(
    ("t_final", "T", "substeps"),
    [(T_FINAL, 1e-3, 1), (T_FINAL, 4e-3, 4), (7.77e-3, 3e-3, 3)],
)
def test_any_t_final_ends_on_it_exactly(ctrl, t_final, T, substeps):
    """The last tick is at floor(t_final / T) T, its torque held to t_final; the interval
    after it takes ceil(L / h) shortened steps (counted by nfev), and the run agrees with
    the Pinocchio engine's run of the same sampled law at every sample."""
    h = T / substeps
    kw = {
        "t_final": t_final,
        "solver": pp.Solver(max_step=h, t_eval=[0.0, t_final]),
        "feedback": pp.Feedback(control_period=T),
    }
    mj = pp.simulate(ctrl, Q0, engine="mujoco", **kw)
    assert mj.status == "success", mj.message
    assert mj.t[-1] == t_final  # exactly, not the nearest multiple of h
    last_tick = math.floor(t_final / T)
    rest = t_final - last_tick * T
    assert 0 < rest < T  # t_final is off the tick grid
    assert mj.nfev == 4 * (last_tick * substeps + math.ceil(rest / h))
    ref = pp.simulate(ctrl, Q0, **kw)
    assert ref.success, ref.message
    np.testing.assert_array_equal(mj.t, ref.t)
    assert _diff(mj, ref).max() <= TOL_SAME_RK4
    np.testing.assert_allclose(mj.tau, ref.tau, rtol=0, atol=1e3 * TOL_SAME_RK4)


def test_t_eval_off_the_grid_agrees_with_the_pinocchio_engine(ctrl):
    """Output times between physics steps and between ticks, at an odd t_final: the same
    samples as the Pinocchio engine (same steps, same partial step for a sample)."""
    T = 2e-3
    h = T / 2
    k = np.arange(1, 41)
    fraction = 0.1 + 0.8 * ((0.618 * k) % 1.0)  # of a step past the step k * 50
    t_eval = np.r_[0.0, h * (50 * k + fraction)]
    kw = {
        "t_final": T_FINAL,
        "solver": pp.Solver(max_step=h, t_eval=t_eval),
        "feedback": pp.Feedback(control_period=T),
    }
    mj = pp.simulate(ctrl, Q0, engine="mujoco", **kw)
    ref = pp.simulate(ctrl, Q0, **kw)
    assert mj.success and ref.success, (mj.message, ref.message)
    np.testing.assert_array_equal(mj.t, np.r_[t_eval, T_FINAL])
    assert _diff(mj, ref).max() <= TOL_SAME_RK4
    np.testing.assert_allclose(mj.z1, ref.z1, rtol=0, atol=1e2 * TOL_SAME_RK4)
    # qdd is MuJoCo's acceleration at the sample, under the torque held there
    robot = ctrl.robot
    for k in (3, 17, 40):
        np.testing.assert_allclose(
            mj.qdd[k], robot.forward_dynamics(mj.q[k], mj.v[k], mj.tau[k]), rtol=1e-8, atol=1e-8
        )


def test_samples_off_the_step_grid_have_the_runs_own_fourth_order_error(ctrl):
    """Against the Pinocchio engine at h = T/32 (RK4 error 32**4 times smaller): the error
    of a sample 0.37 h past a step is that of the samples on the steps beside it (no
    interpolation error on top: measured ratio 1.01), and falls 16x when h halves (fourth
    order; asserted >= 8x)."""
    T = 4e-3
    on = T * np.arange(0, int(T_FINAL / T), 25)
    off = on[:-1] + 0.37 * T + 1.234e-4
    t_eval = np.sort(np.r_[on, off])
    is_on = np.isin(t_eval, on)
    kw = {"t_final": T_FINAL, "feedback": pp.Feedback(control_period=T)}
    ref = pp.simulate(ctrl, Q0, solver=pp.Solver(t_eval=t_eval, max_step=T / 32), **kw)
    errors = []
    for substeps in (1, 2):
        solver = pp.Solver(t_eval=t_eval, max_step=T / substeps)
        mj = pp.simulate(ctrl, Q0, engine="mujoco", solver=solver, **kw)
        assert mj.success, mj.message
        e = _diff(mj, ref)[:-1]  # the last row is t_final
        e_on, e_off = e[is_on].max(), e[~is_on].max()
        assert e_off <= 1.2 * e_on, (substeps, e_on, e_off)
        errors.append(e_off)
    assert errors[0] <= 1e-7, errors  # measured 3.2e-8 at h = 4 ms
    assert errors[1] <= errors[0] / 8.0, errors  # measured 16x


def test_the_run_does_not_depend_on_its_output_times(ctrl):
    """After a sample's partial step the step's start is put back: the state at t_final is
    the same, bit for bit, with 2 output times or with 301 off the grid."""
    kw = {"t_final": T_FINAL, "feedback": pp.Feedback(control_period=1e-3)}
    few = pp.simulate(ctrl, Q0, engine="mujoco", solver=pp.Solver(n_out=2), **kw)
    many = pp.simulate(ctrl, Q0, engine="mujoco", solver=pp.Solver(n_out=301), **kw)
    assert few.t[-1] == many.t[-1] == T_FINAL
    np.testing.assert_array_equal(few.q[-1], many.q[-1])
    np.testing.assert_array_equal(few.v[-1], many.v[-1])
    np.testing.assert_array_equal(few.z1[-1], many.z1[-1])


def test_a_set_point_time_off_the_grid(ctrl):
    """A set-point change at 0.5003 s (between ticks of 1 ms): z1 jumps there, two samples
    at the change, the next tick at 0.501 s; as the Pinocchio engine."""
    kw = {
        "t_final": 1.0 + 3.7e-4,
        "solver": pp.Solver(n_out=23),
        "feedback": pp.Feedback(control_period=1e-3),
        "setpoints": [(0.5003, [-0.1])],
    }
    mj = pp.simulate(ctrl, Q0, engine="mujoco", **kw)
    ref = pp.simulate(ctrl, Q0, **kw)
    assert mj.success and ref.success, (mj.message, ref.message)
    assert mj.setpoint_times == (0.5003,) and np.count_nonzero(mj.t == 0.5003) == 2
    assert _diff(mj, ref).max() <= TOL_SAME_RK4
    np.testing.assert_allclose(mj.z1, ref.z1, rtol=0, atol=1e2 * TOL_SAME_RK4)
