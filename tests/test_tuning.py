"""pp.tune_gains: determinism, the paper's decay rate beaten, every bundled model
controlled from its certified region, infeasibility explained, the CLI round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest
from spectra import matched

import pidpbc_pin as pp
from pidpbc_pin import cli
from pidpbc_pin.analysis.tuning import gains_text

PAPER_GAINS = pp.SEC_6_2.gains  # Sec. 6.2
SEC62_DOMAIN = {"pendulum": (-0.3, 0.9)}  # where the paper's gains pass A5 and A7 (demo)

#: Domains of the upright pendulums (the whole circle cannot satisfy A5/A7: see
#: test_infeasible_domain_names_the_condition); None: the model's default domain.
DOMAINS = {
    "cart_pole": {"pole": (-0.5, 0.5)},
    "cart_pendulum_incline": SEC62_DOMAIN,
    "spherical_pendulum_puck": {"tilt1": (-0.5, 0.5), "tilt2": (-0.5, 0.5)},
}
#: A small search budget that keeps the suite fast.
QUICK = {"samples": 64, "maxiter": 6, "popsize": 6, "region_samples": 256}
#: |q(T) - q*| after runs from the certified region [rad], [m].
TOL_CONVERGED = 1e-5


@pytest.fixture(scope="module")
def sec62(incline):
    """Tuned on the operating domain of Sec. 6.2 with a budget that finds the optimum."""
    return pp.tune_gains(
        incline,
        np.zeros(2),
        domain=SEC62_DOMAIN,
        samples=128,
        maxiter=15,
        popsize=8,
        region_samples=512,
    )


def _fd_decay(ctrl, h=1e-6):
    """-max Re of the eigenvalues of the static-form closed loop in (q, qdot) by central
    differences of the library's own vector field: an independent linearisation."""
    n = ctrl.robot.n

    def f(x):
        q, v = x[:n], x[n:]
        return np.concatenate([v, ctrl.robot.forward_dynamics(q, v, ctrl.static_torque(q, v))])

    x0 = np.concatenate([ctrl.q_star, np.zeros(n)])
    J = np.column_stack([(f(x0 + h * e) - f(x0 - h * e)) / (2 * h) for e in np.eye(2 * n)])
    return float(-np.linalg.eigvals(J).real.max())


# ---------------------------------------------------------------------------- Sec. 6.2
def test_sec62_decay_rate_at_least_the_papers(incline, sec62):
    paper = pp.PIDPBC(incline, PAPER_GAINS, np.zeros(2))
    assert paper.check_gains(samples=128, domain=SEC62_DOMAIN).lyapunov_stable
    paper_rate = float(-paper.poles().real.max())
    assert sec62.report.lyapunov_stable, str(sec62.report)
    assert sec62.decay_rate >= paper_rate, (sec62.decay_rate, paper_rate)
    # the decay rate is -max Re of ctrl.poles(), and agrees with a finite-difference one
    assert sec62.decay_rate == float(-sec62.controller.poles().real.max())
    assert sec62.decay_rate == pytest.approx(_fd_decay(sec62.controller), rel=1e-5)
    assert paper_rate == pytest.approx(_fd_decay(paper), rel=1e-5)


def test_sec62_gains_are_normalised_and_equivalent_under_the_symmetries(incline):
    """k_e = 1, |k_a| = 1: scaling (k_e, K) by c, or (k_a, k_u) by c and K by 1/c, leaves the
    law unchanged; the paper's gains in that form give the same torques."""
    norm = pp.Gains(ke=1.0, ka=1.0, ku=-10.0, KP=10.0, KI=20.0, KD=1.0)
    a = pp.PIDPBC(incline, PAPER_GAINS, np.zeros(2))
    b = pp.PIDPBC(incline, norm, np.zeros(2))
    rng = np.random.default_rng(1)
    for _ in range(5):
        q, v = rng.uniform(-0.3, 0.3, 2), rng.uniform(-1, 1, 2)
        np.testing.assert_allclose(a.static_torque(q, v), b.static_torque(q, v), rtol=1e-10)
    np.testing.assert_allclose(*matched(a.poles(), b.poles()), rtol=1e-9)


def test_the_search_is_deterministic(incline):
    a = pp.tune_gains(incline, np.zeros(2), domain=SEC62_DOMAIN, **QUICK)
    b = pp.tune_gains(incline, np.zeros(2), domain=SEC62_DOMAIN, **QUICK)
    assert a.gains == b.gains and a.decay_rate == b.decay_rate
    np.testing.assert_array_equal(a.poles, b.poles)
    assert a.region.level == b.region.level and a.evaluations == b.evaluations


# ---------------------------------------------------------------------------- every model
@pytest.mark.slow
@pytest.mark.parametrize("name", pp.bundled_models())
def test_every_bundled_model_is_tuned_and_converges_from_its_region(name):
    robot = pp.load_model(name)
    res = pp.tune_gains(robot, np.zeros(robot.n), domain=DOMAINS.get(name), **QUICK)
    assert res.report.lyapunov_stable, (name, str(res.report))
    assert res.decay_rate > 0 and not res.region.empty, (name, str(res))
    assert res.nominal.status == "success", (name, res.nominal)
    t_final = min(60.0, 30.0 / res.decay_rate)
    Q0, V0 = res.region.sample(3, seed=1)
    for q0, v0 in zip(Q0, V0, strict=True):
        tr = pp.simulate(res.controller, q0, v0, t_final=t_final, solver=pp.Solver(n_out=101))
        assert tr.success, (name, q0, v0, tr.message)
        assert np.abs(tr.final_error()).max() <= TOL_CONVERGED, (name, q0, tr.final_error())


def test_lemma1_holds_where_it_can():
    """A hanging load (V_u minimum): all three signs equal; an upright pendulum: k_e k_u < 0
    and a note says why Lemma 1 is given up."""
    crane = pp.tune_gains(pp.load_model("overhead_crane"), np.zeros(4), **QUICK)
    assert crane.lemma1 and crane.report["Lemma1"].holds and crane.sign_pattern == "(+, +, +)"
    pend = pp.tune_gains(pp.load_model("inertia_wheel_pendulum"), np.zeros(2), **QUICK)
    assert not pend.lemma1 and pend.gains.ke * pend.gains.ku < 0
    assert any("R2" in note for note in pend.notes)


def test_diagonal_gains():
    crane = pp.load_model("overhead_crane")
    res = pp.tune_gains(crane, np.zeros(4), diagonal=True, **QUICK)
    for name in ("KP", "KI", "KD"):
        K = np.asarray(getattr(res.gains, name))
        assert K.shape == (2, 2) and K[0, 1] == K[1, 0] == 0.0 and np.all(np.diag(K) > 0)
    assert res.report.lyapunov_stable, str(res.report)
    # the CLI syntax takes scalars: a diagonal of equal entries is one, others are refused
    assert "KP=3.0" in gains_text(pp.Gains(ke=1.0, ka=1.0, ku=2.0, KP=3.0 * np.eye(2)))
    with pytest.raises(pp.ConfigurationError, match="scalars only"):
        gains_text(pp.Gains(ke=1.0, ka=1.0, ku=2.0, KP=np.diag([1.0, 2.0])))


def test_region_objective_certifies_more_of_the_domain(incline):
    decay = pp.tune_gains(incline, np.zeros(2), domain=SEC62_DOMAIN, **QUICK)
    region = pp.tune_gains(incline, np.zeros(2), domain=SEC62_DOMAIN, objective="region", **QUICK)
    assert region.objective == "region" and region.report.lyapunov_stable
    assert 0.0 < region.value <= 1.0
    assert region.region.fraction > decay.region.fraction, (str(region.region), str(decay.region))


# ---------------------------------------------------------------------------- infeasible
def test_flat_potential_cannot_meet_A7():
    """Without gravity the cart-pole's V_u is flat: no gains give V_d a strict minimum."""
    robot = pp.load_model("cart_pole", gravity=0.0)
    with pytest.raises(pp.GainError, match=r"flat at q_u\* along the direction \(pole"):
        pp.tune_gains(robot, np.zeros(2), **QUICK)


def test_saddle_potential_cannot_meet_A7():
    """A spring stiffer than gravity on tilt1 only: V_u has a saddle at the upright."""
    base = pp.load_model("spherical_pendulum_puck")
    robot = pp.Robot.from_urdf(base.urdf_xml, gravity=base.gravity, springs={"tilt1": 5.0})
    assert pp.check_assumptions(robot, samples=32).in_class
    with pytest.raises(pp.GainError, match="saddle"):
        pp.tune_gains(robot, np.zeros(4), **QUICK)


def test_infeasible_domain_names_the_condition():
    """On the whole circle (given: a given domain keeps its meaning) the upright cart-pole's
    coupling vanishes at +-90 deg, where K(q_u) or M_d must change sign: the error says
    which condition and where."""
    robot = pp.load_model("cart_pole")
    with pytest.raises(
        pp.GainError,
        match=r"no gains meet A5 and A7.*(A5|A7).*at q = .*"
        r"narrow the domain",
    ):
        pp.tune_gains(
            robot, np.zeros(2), domain={"pole": (-np.pi, np.pi)}, samples=64, maxiter=4, popsize=6
        )


def test_lemma1_required_on_an_upright_pendulum_is_refused(incline):
    with pytest.raises(pp.GainError, match="Lemma 1's sign condition and A7 cannot both"):
        pp.tune_gains(incline, np.zeros(2), domain=SEC62_DOMAIN, lemma1=True, **QUICK)


def test_robot_outside_the_class_and_bad_equilibrium(incline):
    pendubot = pp.Robot.from_example_robot_data("double_pendulum", actuated=["joint1"])
    with pytest.raises(pp.NotInClassError, match="A3"):
        pp.tune_gains(pendubot, np.zeros(2), **QUICK)
    with pytest.raises(pp.EquilibriumError, match="not an assignable"):
        pp.tune_gains(incline, [0.3, 0.0], **QUICK)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"objective": "fast"}, "objective must be one of"),
        ({"domain": {"pendulum": (0.1, 0.5)}}, "must contain q"),
        ({"maxiter": 0}, "maxiter"),
        ({"lemma1": "yes"}, "lemma1"),
        ({"det_margin": 0.0}, "det_margin"),
        ({"samples": -1}, "samples"),
    ],
)
def test_bad_arguments_are_named(incline, kwargs, match):
    with pytest.raises(pp.ConfigurationError, match=match):
        pp.tune_gains(incline, np.zeros(2), **kwargs)
    with pytest.raises(pp.ConfigurationError, match="pidpbc_pin.Robot"):
        pp.tune_gains("cart_pole", np.zeros(2))


# ---------------------------------------------------------------------------- outputs
def test_nominal_run_is_the_stated_run(sec62):
    """The peak torque against an independent simulate from the stated initial state: half
    way from q* to the certified region's boundary towards the upper corner of its extent,
    from rest, 10 s; the start lies in the region, its double (up to the bisection) on
    its boundary."""
    ctrl = sec62.controller
    q0 = sec62.nominal.q0
    d = sec62.region.extent[1] - ctrl.q_star
    t = (q0 - ctrl.q_star) / d
    assert np.allclose(t, t[0], rtol=1e-9) and 0.0 < t[0] <= 0.5
    assert sec62.region.contains(q0)
    assert not sec62.region.contains(ctrl.q_star + 2.0 * (t[0] + 1e-6) * d)
    tr = pp.simulate(ctrl, q0, t_final=10.0, solver=pp.Solver(n_out=401, rtol=1e-8, atol=1e-10))
    np.testing.assert_allclose(sec62.nominal.peak_torque, np.abs(tr.tau).max(axis=0), rtol=1e-12)
    again = pp.nominal_run(ctrl, domain=SEC62_DOMAIN, region=sec62.region)
    np.testing.assert_array_equal(again.peak_torque, sec62.nominal.peak_torque)


def test_text_html_dict_and_gains_syntax(sec62):
    text = str(sec62)
    for part in ("decay rate", "A5, A7       hold", "region", "peak |tau|", "R2"):
        assert part in text, part
    assert "pidpbc-tuning" in sec62._repr_html_()
    d = json.loads(json.dumps(sec62.to_dict()))
    assert d["decay_rate"] == sec62.decay_rate and d["gain_report"]["lyapunov_stable"]
    # the printed line parses back to the same gains, bit for bit
    assert cli._parse_gains(sec62.gains_text()) == sec62.gains


def test_cli_tune_then_simulate(tmp_path, capsys):
    code = cli.main(
        [
            "tune",
            "cart_pendulum_incline",
            "--q-star",
            "0",
            "0",
            "--domain",
            "pendulum=-0.3:0.9",
            "--samples",
            "64",
            "--maxiter",
            "6",
        ]
    )
    out = capsys.readouterr().out
    assert code == 0, out
    assert "\ndomain used (given): --domain pendulum=-0.3:0.9 cart=" in out
    line = next(x for x in out.splitlines() if x.startswith("--gains "))
    gains = line.split(" ", 1)[1]
    code = cli.main(
        [
            "simulate",
            "cart_pendulum_incline",
            "--gains",
            gains,
            "--q-star",
            "0",
            "0",
            "--q0",
            "0.05",
            "0.1",
            "--t-final",
            "10",
            "--out",
            str(tmp_path),
            "--quiet",
        ]
    )
    out = capsys.readouterr().out
    assert code == 0, out
    assert "status success" in out and (tmp_path / "cart_pendulum_incline.npz").exists()


def test_cli_tune_errors(capsys):
    assert (
        cli.main(
            [
                "tune",
                "cart_pole",
                "--q-star",
                "0",
                "0",
                "--domain",
                "pole=-3.1416:3.1416",
                "--samples",
                "32",
                "--maxiter",
                "2",
            ]
        )
        == 1
    )
    assert "no gains" in capsys.readouterr().err
    assert cli.main(["tune", "cart_pole", "--q-star", "0", "0", "--domain", "pole=x:1"]) == 2
    assert "LO and HI must be numbers" in capsys.readouterr().err
    assert (
        cli.main(["tune", "cart_pole", "--q-star", "0", "0", "--domain", "pole=-1:1", "pole=-2:2"])
        == 2
    )
    assert "twice" in capsys.readouterr().err


def test_mixed_objective_trades_decay_for_peak_torque(incline):
    """{"torque": 1}: Nelder-Mead from the decay optimum lowers the nominal run's peak
    torque, keeping A5 and A7; the recorded value is -peak/peak_0."""
    decay = pp.tune_gains(incline, np.zeros(2), domain=SEC62_DOMAIN, **QUICK)
    mixed = pp.tune_gains(
        incline,
        np.zeros(2),
        domain=SEC62_DOMAIN,
        objective={"torque": 1.0},
        mix_evaluations=12,
        **QUICK,
    )
    assert mixed.objective == "mix(torque=1)" and mixed.report.lyapunov_stable
    peak, peak0 = mixed.nominal.peak_torque.max(), decay.nominal.peak_torque.max()
    assert peak < peak0
    assert mixed.value == pytest.approx(-peak / peak0, rel=1e-3)  # rounding of the gains
    with pytest.raises(pp.ConfigurationError, match="objective weight 'speed'"):
        pp.tune_gains(incline, np.zeros(2), objective={"speed": 1.0})
    with pytest.raises(pp.ConfigurationError, match="must not all be 0"):
        pp.tune_gains(incline, np.zeros(2), objective={"decay": 0.0})
