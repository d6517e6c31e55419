"""Every run ends with a status (issue 18, item 3).

- a sampled-data run that diverges ends ``"diverged"`` (Brent's method on the step that
  crosses ``max_state_norm`` with scipy's smallest rtol, 4 eps: it used to raise a raw
  ValueError), through the API, a batch row and the CLI (exit 1, files written);
- gains and times whose arithmetic overflows are refused up front with a named error
  naming the value and the bound (``GAIN_BOUND``, ``MAX_T_FINAL``, the fixed steps of a
  sampled run against ``max_steps``);
- ``max_state_norm`` has a finite default, and a run that cannot meet its step budget (a
  stiff loop of huge gains, which used to spend its 10**6 steps, minutes, to say so)
  stops at the first pace check with the budget in the message.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import cli
from pidpbc_pin.controller import GAIN_BOUND
from pidpbc_pin.errors import ConfigurationError, GainError
from pidpbc_pin.simulation import continuous, sampled
from pidpbc_pin.simulation.options import MAX_T_FINAL, fixed_steps

#: gains that make the two-mass-spring loop unstable (continuous and sampled alike): its
#: state grows until it reaches max_state_norm (its M is constant, so K never becomes
#: singular and the run cannot stop for another reason first)
UNSTABLE = "ke=1,ka=1,ku=-2,KP=5,KI=1,KD=0"
Q0_SPRING = np.array([0.3, 0.1])
Q0_CART = np.array([math.radians(20.0), -0.6])


@pytest.fixture(scope="module")
def unstable():
    robot = pp.load_model("two_mass_spring")
    with warnings.catch_warnings():  # a warning about the gains is not the subject here
        warnings.simplefilter("ignore")
        return pp.PIDPBC(robot, pp.Gains(ke=1.0, ka=1.0, ku=-2.0, KP=5.0, KI=1.0), np.zeros(2))


@pytest.fixture(scope="module")
def cart_ctrl():
    return pp.PIDPBC(pp.load_model("cart_pendulum_incline"), pp.SEC_6_2.gains, np.zeros(2))


# ---------------------------------------------------------------------------- diverged
def test_brents_rtol_is_at_least_scipys_minimum():
    """scipy's brentq refuses rtol < 4 eps (8.9e-16) with a ValueError."""
    assert sampled._RTOL >= 4 * np.finfo(float).eps
    assert continuous._EPS * 4 >= 4 * np.finfo(float).eps


def test_a_diverging_sampled_run_ends_diverged(unstable):
    """The crossing of max_state_norm is located inside the fixed step (Brent's method on
    the partial RK4 step): the last sample sits on the bound."""
    tr = pp.simulate(unstable, Q0_SPRING, t_final=15.0, feedback=pp.Feedback(control_period=0.01))
    assert tr.status == "diverged", tr.message
    assert "max(|q|, |v|) reached 10000" in tr.message
    assert tr.t[-1] < 15.0
    last = max(np.abs(tr.q[-1]).max(), np.abs(tr.v[-1]).max())
    assert last == pytest.approx(1e4, rel=1e-9)
    assert not tr.success


def test_a_regulated_sampled_run_stops_at_a_low_bound(cart_ctrl):
    """The Sec. 6.2 loop at 1 ms with max_state_norm = 0.7 (the cart's speed passes it):
    "diverged" at the crossing, not a ValueError."""
    tr = pp.simulate(
        cart_ctrl,
        Q0_CART,
        t_final=2.0,
        solver=pp.Solver(max_state_norm=0.7),
        feedback=pp.Feedback(control_period=1e-3),
    )
    assert tr.status == "diverged", tr.message
    assert max(np.abs(tr.q[-1]).max(), np.abs(tr.v[-1]).max()) == pytest.approx(0.7, rel=1e-9)


def test_a_batch_row_records_diverged(unstable):
    runs = pp.simulate_many(
        unstable,
        np.array([Q0_SPRING, 0.5 * Q0_SPRING]),
        t_final=15.0,
        feedback=pp.Feedback(control_period=0.01),
        n_jobs=1,
    )
    assert runs.status == ("diverged", "diverged"), runs.message
    table = runs.to_pandas()
    assert list(table["status"]) == ["diverged", "diverged"]


def test_the_cli_exits_1_and_writes_its_files(tmp_path, capsys):
    out = tmp_path / "o"
    args = [
        "simulate",
        "two_mass_spring",
        "--gains",
        UNSTABLE,
        "--q-star",
        "0",
        "0",
        "--q0",
        "0.3",
        "0.1",
        "--t-final",
        "15",
        "--control-period",
        "0.01",
        "--quiet",
        "--out",
        str(out),
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = cli.main(args)
    text = capsys.readouterr().out
    assert code == 1, text
    assert "diverged" in text
    written = [p for p in out.iterdir() if p.is_file() and p.stat().st_size > 0]
    assert written, text
    for p in written:
        assert f"wrote {p}" in text or p.name in text


# ---------------------------------------------------------------------------- refused up front
@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"KP": 1e300}, r"gain KP has an entry of magnitude 1e\+300, above the bound 1e\+50"),
        ({"KD": [[1.0, 0.0], [0.0, 1e51]]}, r"gain KD .* 1e\+51, above the bound 1e\+50"),
        ({"ke": 1e-300}, r"gain ke = 1e-300 is outside 1e-50 <= \|ke\| <= 1e\+50"),
        ({"ka": 1e60}, r"gain ka = 1e\+60 is outside"),
    ],
)
def test_gains_that_overflow_are_refused(changes, match):
    with pytest.raises(GainError, match=match):
        pp.SEC_6_2.gains.replace(**changes)


def test_gain_bound_is_inclusive_and_covers_inverses(cart_ctrl):
    robot = cart_ctrl.robot
    g = pp.SEC_6_2.gains
    assert GAIN_BOUND == 1e50
    assert g.replace(KP=GAIN_BOUND).KP == GAIN_BOUND
    with pytest.raises(GainError, match=r"gain KI has smallest eigenvalue 1e-60, below 1e-50"):
        pp.PIDPBC(robot, g.replace(KI=1e-60), np.zeros(2))


def test_times_that_overflow_are_refused(cart_ctrl):
    with pytest.raises(ConfigurationError, match=r"t_final = 1e\+300 s is above .* 1e\+09 s"):
        pp.simulate(cart_ctrl, Q0_CART, t_final=1e300)
    # t_final / control_period beyond the tick count (an existing bound, named)
    with pytest.raises(ConfigurationError, match=r"control_period = 1e-06 s is too small"):
        pp.simulate(cart_ctrl, Q0_CART, t_final=1e8, feedback=pp.Feedback(control_period=1e-6))
    # at the bound: accepted (and stopped at once by a small budget)
    tr = pp.simulate(
        cart_ctrl, Q0_CART, t_final=MAX_T_FINAL, solver=pp.Solver(max_steps=5, n_out=2)
    )
    assert tr.status == "integration_failed" and "max_steps = 5" in tr.message


def test_a_sampled_run_over_its_step_budget_is_refused_up_front(cart_ctrl):
    """The fixed steps of a sampled run are known before it starts: 2 s at h = 1 ms are
    2000 steps, refused with max_steps = 1999 (naming both), run with 2000."""
    assert fixed_steps(2.0, 1e-3, math.inf) == 2000
    assert fixed_steps(2.0 + 3.3e-4, 4e-3, math.inf) == 500 * 4 + 1
    with pytest.raises(ConfigurationError, match=r"needs 2000 fixed RK4 steps .* max_steps = 1999"):
        pp.simulate(
            cart_ctrl,
            Q0_CART,
            t_final=2.0,
            solver=pp.Solver(max_steps=1999),
            feedback=pp.Feedback(control_period=1e-3),
        )
    tr = pp.simulate(
        cart_ctrl,
        Q0_CART,
        t_final=2.0,
        solver=pp.Solver(max_steps=2000),
        feedback=pp.Feedback(control_period=1e-3),
    )
    assert tr.status == "success", tr.message
    # the default budget (10**6 steps) refuses 2000 s at 1 ms instead of running 10**6 steps
    with pytest.raises(ConfigurationError, match=r"needs 2000000 fixed RK4 steps"):
        pp.simulate(cart_ctrl, Q0_CART, t_final=2000.0, feedback=pp.Feedback(control_period=1e-3))


# ---------------------------------------------------------------------------- budgets
def test_max_state_norm_defaults_to_a_finite_value():
    default = pp.Solver().max_state_norm
    assert math.isfinite(default) and default == 1e4


def test_a_stiff_loop_that_cannot_meet_its_budget_says_so(cart_ctrl):
    """K_P = 1e40 (within GAIN_BOUND) makes the continuous loop so stiff that DOP853 takes
    steps of ~1e-41 s: 10 s would need ~1e41 steps. It used to spend its 10**6 steps
    (minutes) before stopping; the pace check stops it after 1000 steps, naming the budget
    and the steps the rest would need."""
    ctrl = pp.PIDPBC(cart_ctrl.robot, pp.SEC_6_2.gains.replace(KP=1e40), np.zeros(2))
    tr = pp.simulate(ctrl, Q0_CART, t_final=10.0)
    assert tr.status == "integration_failed", tr.message
    assert "the step budget max_steps = 1000000 cannot be met" in tr.message
    assert "more steps" in tr.message
    assert tr.t[-1] < 1e-20


def test_the_pace_check_leaves_an_ordinary_run_alone(cart_ctrl):
    """The Sec. 6.2 loop over 20 s with steps of at most 2 ms: 10**4 steps, ten pace checks
    (each projects at most 10**4 steps, far within the budget), and it reaches t_final."""
    tr = pp.simulate(cart_ctrl, Q0_CART, t_final=20.0, solver=pp.Solver(max_step=2e-3, n_out=11))
    assert tr.status == "success", tr.message
    assert tr.nfev >= 12 * 5 * continuous.PACE_STEPS  # DOP853: 12 evaluations a step


def test_pace_stop_rule():
    """Stop when the steps to t_final at the recent mean step exceed PACE_FACTOR times the
    steps left; else None."""
    factor = continuous.PACE_FACTOR
    left = 1e6
    # 1000 steps over 1 s: 9 s more need 9000 steps, far within the budget
    assert continuous.pace_stop(0.0, 1.0, 1000, 10.0, left, 10**6) is None
    # exactly at the factor: not stopped; just above it: stopped
    mean = 1e-9
    t_final = 1.0 + factor * left * mean
    assert continuous.pace_stop(1.0 - 1000 * mean, 1.0, 1000, t_final, left, 10**6) is None
    msg = continuous.pace_stop(1.0 - 1000 * mean, 1.0, 1000, 2 * t_final, left, 10**6)
    assert msg is not None and "max_steps = 1000000 cannot be met" in msg
    # no progress at all (steps of 0 s at t = 0 in floating point)
    assert continuous.pace_stop(0.0, 0.0, 1000, 10.0, left, 10**6) is not None


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--gains", "ke=5,ka=50,ku=-500,KP=1e300,KI=2"], "above the bound 1e+50"),
        (["--gains", "ke=5,ka=50,ku=-500,KP=1,KI=2", "--t-final", "1e300"], "1e+09 s"),
    ],
)
def test_the_cli_refuses_overflowing_input_with_exit_2(tmp_path, capsys, extra, match):
    args = ["simulate", "cart_pendulum_incline", "--q-star", "0", "0", "--quiet"]
    code = cli.main([*args, *extra, "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and match in err, err
