"""Honest outcomes: a run says whether it converged (``Trajectory.converged``), apart from why it
ended (``status``); the CLI's exit status, the batch table and ``pp.compare`` count converged
runs; ``PIDPBC(...)`` warns about gains that do not stabilise q*."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import cli
from pidpbc_pin.analysis.compare import HORIZON_GAIN, horizon
from pidpbc_pin.simulation import (
    CONVERGENCE_Q_TOL,
    CONVERGENCE_V_TOL,
    SETTLE_FRACTION,
    Trajectory,
)

SEC = pp.SEC_6_2
PAPER_GAINS = SEC.gains
IWP_GAINS = pp.Gains(ke=0.5, ka=0.5, ku=-20.0, KP=0.4, KI=2.0, KD=0.02)
CRANE_GAINS = pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07)
#: relative step across a tolerance for the just-inside / just-outside verdicts
EDGE = 1e-9


def _quiet(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` with a GainWarning expected (deliberately bad gains)."""
    with pytest.warns(pp.GainWarning):
        return fn(*args, **kwargs)


# ---------------------------------------------------------------------------- runs
@pytest.fixture(scope="module")
def sec_run(incline):
    """The paper's Sec. 6.2 scenario (two set points, 10 s, Prop. 3)."""
    return SEC.simulate(SEC.controller(incline))


@pytest.fixture(scope="module")
def short_run(paper):
    """The Sec. 6.2 start, stopped far too early (1 s): it reaches t_final, not q*."""
    return pp.simulate(paper, SEC.q0, t_final=1.0)


def test_the_papers_scenario_converged(sec_run):
    assert sec_run.success and sec_run.converged
    verdict = sec_run.convergence()
    assert verdict.converged is True and bool(verdict)
    assert verdict.final_error <= CONVERGENCE_Q_TOL and verdict.final_velocity <= CONVERGENCE_V_TOL
    # measured on the last segment (q_a* = -0.3 m from t = 5 s): the last tenth is 0.5 s
    assert verdict.window == pytest.approx(SETTLE_FRACTION * 5.0)
    assert 5.0 < verdict.settled_at <= 10.0 - verdict.window
    assert verdict.reason.startswith("converged:")
    assert "(converged)" in repr(sec_run)
    # the verdict reads the recorded states only: the lazy signals stay unevaluated
    assert sec_run.diagnostics_pending


def test_a_run_too_short_reaches_t_final_but_did_not_converge(short_run):
    assert short_run.status == "success" and short_run.success
    assert not short_run.converged
    verdict = short_run.convergence()
    assert verdict.final_error == np.abs(short_run.final_error()).max() > CONVERGENCE_Q_TOL
    assert verdict.reason.startswith("did not converge: final error")
    assert f"tolerance {CONVERGENCE_Q_TOL:g}" in verdict.reason
    assert "did not converge" in repr(short_run)


def test_a_reaction_wheel_that_falls_over_under_its_torque_limit_did_not_converge():
    """0.01 N m cannot hold the inertia-wheel pendulum up from 0.3 rad: it falls and the
    wheel spins up, yet the run reaches t_final ("success")."""
    iwp = pp.load_model("inertia_wheel_pendulum")
    ctrl = pp.PIDPBC(iwp, IWP_GAINS, np.zeros(2))
    free = pp.simulate(ctrl, [0.3, 0.0], t_final=10.0)
    assert free.converged  # the same loop without the limit converges
    held = pp.simulate(ctrl, [0.3, 0.0], t_final=10.0, torque_limits=0.01)
    assert held.status == "success" and not held.converged
    assert abs(held.q[-1, 0]) > 1.0  # the pendulum is down
    assert held.torque_saturation is not None and held.torque_saturation.exceeded


# ---------------------------------------------------------------------------- the boundary
def _synthetic(t, q, v, q_star=None, status="success"):
    N, n = q.shape
    z = np.zeros((N, 1))
    return Trajectory(
        t=t,
        q=q,
        v=v,
        qdd=np.zeros_like(q),
        tau=z,
        u=None,
        z1=None,
        z2=None,
        y_d=None,
        K=None,
        det_K=None,
        H_d=None,
        U=None,
        q_star=np.zeros((N, n)) if q_star is None else q_star,
        status=status,
        coordinate_names=("a", "b"),
    )


T = np.linspace(0.0, 10.0, 101)  # the window is the last second: [9, 10] s


def test_settling_inside_or_outside_the_final_stretch():
    """e(t) = 0.5 exp(-t): the band q_tol is left for the last time at t_c = ln(0.5 / q_tol),
    inside the final stretch (t_c = 9.05 s > 9 s: not settled) or just before (8.95 s)."""
    e = 0.5 * np.exp(-T)
    traj = _synthetic(T, np.column_stack([e, -e]), np.zeros((T.size, 2)))
    for t_c, expected in ((8.95, True), (9.05, False)):
        q_tol = 0.5 * math.exp(-t_c)
        verdict = traj.convergence(q_tol=q_tol, v_tol=1.0)
        assert verdict.converged is expected, (t_c, verdict)
        assert verdict.settled_at == pytest.approx(t_c, abs=0.01)
        assert traj.is_converged(q_tol=q_tol, v_tol=1.0) is expected
    # the final error alone: just above and just below it
    final = float(e[-1])
    still = _synthetic(T, np.full((T.size, 2), final), np.zeros((T.size, 2)))
    assert still.is_converged(q_tol=final * (1 + EDGE), v_tol=1.0)
    assert not still.is_converged(q_tol=final * (1 - EDGE), v_tol=1.0)


def test_velocity_just_inside_or_outside_its_tolerance():
    """q at q* throughout, |qdot| growing to b at t_end: the velocity decides."""
    b = 3e-3
    v = np.column_stack([b * T / T[-1], np.zeros(T.size)])
    traj = _synthetic(T, np.zeros((T.size, 2)), v)
    assert traj.is_converged(v_tol=b * (1 + EDGE))
    assert not traj.is_converged(v_tol=b * (1 - EDGE))
    assert traj.converged  # 3e-3 < CONVERGENCE_V_TOL
    fast = _synthetic(T, np.zeros((T.size, 2)), 10 * v)
    assert not fast.converged and "still moving" in fast.convergence().reason


def test_the_window_is_a_stretch_of_the_last_set_point():
    """q = 1 throughout; q* jumps from 0 to 1 at t = 5 s: converged to the last set point,
    over the last tenth of its segment (0.5 s), unless the window reaches before the jump."""
    t = np.concatenate([np.linspace(0, 5, 51), np.linspace(5, 10, 51)])
    q_star = np.zeros((t.size, 2))
    q_star[51:] = 1.0
    traj = _synthetic(t, np.ones((t.size, 2)), np.zeros((t.size, 2)), q_star=q_star)
    verdict = traj.convergence()
    assert verdict.converged and verdict.window == pytest.approx(0.5)
    assert verdict.settled_at == 5.0
    assert traj.convergence(window=2.0).window == 2.0
    assert traj.convergence(window=50.0).window == pytest.approx(5.0)  # at most the segment


def test_a_run_that_stopped_never_converged_and_no_set_point_is_no_verdict():
    zero = np.zeros((T.size, 2))
    assert _synthetic(T, zero, zero).converged
    for status in ("diverged", "singular_gain", "nan", "integration_failed"):
        stopped = _synthetic(T, zero, zero, status=status)
        assert not stopped.converged and stopped.convergence().converged is False, status
        assert f"the run stopped ({status})" in stopped.convergence().reason
    nowhere = _synthetic(T, zero, zero, q_star=np.full((T.size, 2), np.nan))
    assert nowhere.convergence().converged is None and nowhere.converged is False
    assert "no set point" in repr(nowhere)


@pytest.mark.parametrize("bad", [0.0, -1e-3, math.inf, math.nan, "1e-3", True])
def test_bad_tolerances_are_refused(short_run, bad):
    with pytest.raises(pp.ConfigurationError, match="q_tol must be a finite number > 0"):
        short_run.is_converged(q_tol=bad)
    with pytest.raises(pp.ConfigurationError, match="window must be a finite number > 0"):
        short_run.convergence(window=bad)


def test_npz_round_trip_keeps_the_verdict(tmp_path, sec_run, short_run):
    for name, traj in (("sec", sec_run), ("short", short_run)):
        traj.save_npz(tmp_path / name)
        back = Trajectory.load_npz(tmp_path / f"{name}.npz")
        assert back.converged == traj.converged, name
        assert back.convergence() == traj.convergence(), name


# ---------------------------------------------------------------------------- the CLI
def _simulate(capsys, tmp_path, *extra):
    args = ["simulate", SEC.model, *SEC.cli_args(), "--quiet", "--out", str(tmp_path), *extra]
    code = cli.main(args)
    return code, capsys.readouterr().out


def test_cli_exits_1_and_says_did_not_converge_when_t_final_is_too_short(capsys, tmp_path):
    code, out = _simulate(capsys, tmp_path, "--t-final", "6")
    assert code == cli.EXIT_NOT_CONVERGED == 1
    assert "status success" in out  # it reached t_final ...
    assert "did not converge: final error" in out  # ... and says where it ended
    assert f"tolerance {CONVERGENCE_Q_TOL:g}" in out
    assert Trajectory.load_npz(tmp_path / f"{SEC.model}.npz").t[-1] == 6.0  # files written


def test_cli_exits_0_when_the_run_converged(capsys, tmp_path):
    code, out = _simulate(capsys, tmp_path)
    assert code == cli.EXIT_OK, out
    assert "\nconverged: final error" in out


def test_cli_documents_the_exit_status_and_copies_the_tolerances():
    helps = cli.build_parser()._subparsers._group_actions[0].choices
    epilog = helps["simulate"].epilog
    assert "exit status: 0 when the run converged" in epilog and "1 when it did not" in epilog
    assert "did not converge" in epilog and "1e-3" in epilog and "1e-2" in epilog
    assert "exit status" in helps["demo"].epilog
    assert (cli.CONVERGENCE_Q_TOL, cli.CONVERGENCE_V_TOL, cli.SETTLE_FRACTION) == (
        CONVERGENCE_Q_TOL,
        CONVERGENCE_V_TOL,
        SETTLE_FRACTION,
    )


# ---------------------------------------------------------------------------- batches
def test_batch_table_counts_converged_runs(paper):
    q0s = [SEC.q0, [0.1, 0.2], SEC.q0]
    runs = pp.simulate_many(
        paper, q0s, options=[{}, {}, {"t_final": 1.0}], n_jobs=1, keep_trajectories=True
    )
    assert runs.counts() == {"success": 3}  # all three reached t_final ...
    assert runs.converged.tolist() == [True, True, False]  # ... two converged
    assert runs.converged.tolist() == [t.converged for t in runs.trajectories]
    assert runs.n_converged == 2 and runs[2].converged is False and runs[0].converged
    assert runs[1:].converged.tolist() == [True, False]
    df = runs.to_pandas()
    assert df["converged"].tolist() == [True, True, False]
    text = runs.summary()
    assert "converged: 2 of 3" in text
    assert "run 2 (success, did not converge): reached t_end = 1 s" in text
    assert "converged=2" in repr(runs)
    assert runs.to_dict()["converged_runs"] == 2


# ---------------------------------------------------------------------------- compare
@pytest.fixture(scope="module")
def slow_lqr(incline):
    """An LQR with a heavy torque weight: its slowest pole is about 7 times the PID-PBC's."""
    return pp.LQR(incline, np.zeros(2), R=100.0)


QUICK = dict(q0=[0.2, -0.3], mass_length=0.0, noise=None, saturation=None, region_samples=32)


def test_compare_runs_each_controller_over_its_own_horizon(paper, slow_lqr):
    decay_pid = -paper.poles().real.max()
    decay_lqr = -slow_lqr.poles().real.max()
    assert decay_lqr < decay_pid / 5
    labels = ["PID-PBC", "LQR"]
    fixed = pp.compare([paper, slow_lqr], dict(QUICK, t_final=5.0, horizon="fixed"), labels)
    assert fixed["PID-PBC"].nominal_converged == 1
    assert fixed["LQR"].nominal_converged == 0  # 5 s is too short for it ...
    assert fixed["LQR"].t_final == fixed["PID-PBC"].t_final == 5.0
    auto = pp.compare([paper, slow_lqr], dict(QUICK, t_final=5.0), labels)
    assert auto["LQR"].nominal_converged == 1  # ... its own horizon is not
    # t = ln(g e0 / tol) / (0.9 decay), e0 = 0.3, never below t_final
    expected = math.log(HORIZON_GAIN * 0.3 / 1e-3) / ((1 - SETTLE_FRACTION) * decay_lqr)
    assert auto["LQR"].t_final == pytest.approx(expected, rel=1e-12)
    assert auto["LQR"].decay_rate == pytest.approx(decay_lqr, rel=1e-12)
    assert auto["PID-PBC"].t_final == 5.0  # its own would be shorter: t_final is the floor
    text = str(auto)
    assert "horizon [s]" in text.splitlines()[0]
    assert f"{auto['LQR'].t_final:.3g}" in text and "c / decay" in text
    # a direct run over that horizon converges too
    traj = pp.simulate(
        slow_lqr, QUICK["q0"], t_final=auto["LQR"].t_final, solver=pp.Solver(n_out=1001)
    )
    assert traj.is_converged(q_tol=1e-3, v_tol=1e-2)
    # the cap
    capped = pp.compare([slow_lqr], dict(QUICK, t_final=5.0, max_t_final=10.0), ["LQR"])
    assert capped["LQR"].t_final == 10.0 and capped["LQR"].nominal_converged == 0
    assert any("the cap" in n for n in capped["LQR"].notes)


def test_horizon_without_poles_or_decay(incline):
    class NoPoles:
        q_star = np.zeros(2)

    assert horizon(NoPoles(), np.zeros((1, 2)), t_min=7.0)[0] == 7.0
    bad = _quiet(pp.PIDPBC, incline, pp.Gains(ke=1.0, ka=1.0, ku=2.0), np.zeros(2))
    t, decay, how = horizon(bad, np.full((1, 2), 0.1), t_min=7.0, t_max=30.0)
    assert t == 30.0 and decay < 0 and "no decay" in how


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"horizon": "long"}, "horizon must be 'auto' or 'fixed'"),
        ({"max_t_final": 5.0}, r"max_t_final \(5 s\) must be at least t_final"),
        ({"max_t_final": -1.0}, r"max_t_final must be in"),
    ],
)
def test_bad_horizons_are_refused(kwargs, match):
    with pytest.raises(pp.ConfigurationError, match=match):
        pp.Scenarios(q0=[0.2, -0.3], **kwargs)


# ---------------------------------------------------------------------------- the warning
def test_no_warning_for_the_papers_gains_and_other_stabilising_ones(incline, crane):
    iwp = pp.load_model("inertia_wheel_pendulum")
    with warnings.catch_warnings():
        warnings.simplefilter("error", pp.GainWarning)
        SEC.controller(incline)
        SEC.controller(incline, cancel_potential=False)
        pp.PIDPBC(crane, CRANE_GAINS, [0.0, 0.0, 0.5, 0.3])
        pp.PIDPBC(iwp, IWP_GAINS, np.zeros(2))


def test_warning_when_A7_fails_at_q_star(incline):
    """k_e k_u > 0 on the upright pendulum: V_d has a saddle at q* (A7), and a pole is
    unstable."""
    with pytest.warns(pp.GainWarning, match=r"fail A7 at q\* \(the Hessian of V_d") as rec:
        ctrl = pp.PIDPBC(incline, pp.Gains(ke=1.0, ka=1.0, ku=2.0), np.zeros(2))
    (w,) = [r.message for r in rec if isinstance(r.message, pp.GainWarning)]
    assert w.assumptions == ("A7",)
    assert not ctrl.check_gains(samples=16)["A7"].holds  # the sampled check agrees
    top = ctrl.poles()[np.argmax(ctrl.poles().real)]
    assert w.pole == top and top.real > 0
    assert f"pole at {top.real:+.3g} 1/s" in str(w)


def test_warning_for_a_pole_in_the_right_half_plane_alone(incline):
    """The paper's gains meet A5 and A7, but the a = b filtered derivative has a fast mode
    that grows (see check_gains' 'filter'): the pole is named, no assumption is."""
    with pytest.warns(pp.GainWarning, match=r"pole at \+\d+(\.\d+)? 1/s") as rec:
        ctrl = SEC.controller(incline, derivative="filtered", derivative_filter=(100.0, 100.0))
    (w,) = [r.message for r in rec if isinstance(r.message, pp.GainWarning)]
    assert w.assumptions == () and "fail" not in str(w)
    report = ctrl.check_gains(samples=16, domain=dict(SEC.operating_range))
    assert report["A7"].holds and not report["filter"].holds
    assert w.pole is not None and w.pole.real == ctrl.poles().real.max() > 10.0
    # the run from close to q* leaves it
    traj = pp.simulate(ctrl, [0.01, 0.0], t_final=0.5)
    assert not traj.converged


def test_warning_when_A5_fails_at_q_star(incline):
    """K_D chosen so that K(q_u*) / k_e = 1e-8: invertible, far below A5_MARGIN = 1e-6."""
    paper = SEC.controller(incline)
    gamma = (paper.nonlinear_gain(np.zeros(2))[0, 0] - PAPER_GAINS.ke) / PAPER_GAINS.KD
    kd = (1e-8 * PAPER_GAINS.ke - PAPER_GAINS.ke) / gamma
    assert kd > 0
    with pytest.warns(pp.GainWarning, match=r"fail A5") as rec:
        pp.PIDPBC(incline, PAPER_GAINS.replace(KD=kd), np.zeros(2))
    (w,) = [r.message for r in rec if isinstance(r.message, pp.GainWarning)]
    assert "A5" in w.assumptions


def test_internal_constructions_neither_check_nor_warn(incline):
    bad = pp.Gains(ke=1.0, ka=1.0, ku=2.0)
    paper = SEC.controller(incline)
    with warnings.catch_warnings():
        warnings.simplefilter("error", pp.GainWarning)
        pp.PIDPBC(incline, bad, np.zeros(2), _report=paper.report)  # the tuner's path
        ctrl = _quiet(pp.PIDPBC, incline, bad, np.zeros(2))
        ctrl.with_setpoint(np.array([0.0, -0.3]))  # set-point schedules


def test_the_tuner_does_not_warn_about_its_candidates(incline):
    """tune_gains builds many PIDPBCs, most of them with gains that fail somewhere: none
    warns (they take the internal path), and the tuned controller needs no warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", pp.GainWarning)
        res = pp.tune_gains(
            incline, np.zeros(2), domain={"pendulum": (-0.3, 0.9)}, samples=64, maxiter=2
        )
        pp.PIDPBC(incline, res.gains, np.zeros(2))  # public construction: stabilising
    assert res.decay_rate > 0


class _Free:
    """A controller of the protocol with zero torque and a set point given at construction."""

    state_size = 0

    def __init__(self, robot, q_star):
        self.robot, self.q_star = robot, q_star

    def initial_state(self, q0, v0):
        return np.zeros(0)

    def control(self, q, v, xi):
        return np.zeros(self.robot.m), np.zeros(0)


def test_a_controller_without_a_set_point(incline):
    """None (or the wrong size) is refused by name; NaN entries mean "no set point": the run
    is simulated and never counts as converged."""
    for bad in (None, [0.0], "zero"):
        with pytest.raises(pp.ConfigurationError, match=r"ctrl.q_star must be the set point"):
            pp.simulate(_Free(incline, bad), [0.1, 0.0], t_final=0.1)
    traj = pp.simulate(_Free(incline, np.full(2, np.nan)), [0.1, 0.0], t_final=0.1)
    assert traj.success and not traj.converged and traj.convergence().converged is None


def test_cli_prints_the_gain_warning_on_one_line(capsys, tmp_path):
    args = ["simulate", SEC.model, "--gains", "ke=1,ka=1,ku=2", "--q-star", "0", "0"]
    args += ["--q0", "0.1", "0", "--t-final", "0.5", "--quiet", "--out", str(tmp_path)]
    code = cli.main(args)
    out, err = capsys.readouterr()
    assert code == cli.EXIT_NOT_CONVERGED and "did not converge" in out
    (line,) = [x for x in err.splitlines() if "GainWarning" in x or "fail A7" in x]
    assert line.startswith("pidpbc: warning: PIDPBC(") and "pole at +7.21 1/s" in line
