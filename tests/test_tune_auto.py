"""One call from a robot to a working controller: ``pp.tune_gains(robot, q_star)`` without a
domain finds it (and says why each side stops), honours the torque limits, and its nominal
run starts inside the certified region; domains default to a box centred on q*."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import cli, validation
from pidpbc_pin.analysis._box import first_crossing, unit_directions
from pidpbc_pin.analysis.region import _Bank, _TorqueBank

#: |q(T) - q*| after a run from the certified region [rad], [m].
TOL_CONVERGED = 1e-3
#: Relative agreement of the banked torque with the law's own evaluation.
TOL_TORQUE = 1e-9
#: Seeded samples of each certified region simulated.
RUNS = 3
#: The quick models (the others take longer: marked slow).
FAST = ("inertia_wheel_pendulum", "two_mass_spring", "overhead_crane")


def _with_effort(base: pp.Robot, effort: str) -> pp.Robot:
    """The bundled model with its actuated joints' <limit effort> replaced."""
    xml = base.urdf_xml.replace('effort="1000.0"', f'effort="{effort}"')
    assert xml != base.urdf_xml
    return pp.Robot.from_urdf(xml, gravity=base.gravity)


def _converges(res, limit=None):
    """Runs from seeded samples of the certified region: converged, settled, |tau| within the
    URDF limit (simulated with torque_limits='urdf' when a limit is declared)."""
    ctrl = res.controller
    t_final = min(60.0, 30.0 / res.decay_rate)
    Q0, V0 = res.region.sample(RUNS, seed=1)
    for q0, v0 in zip(Q0, V0, strict=True):
        kw = {} if limit is None else {"torque_limits": "urdf"}
        tr = pp.simulate(ctrl, q0, v0, t_final=t_final, solver=pp.Solver(n_out=201), **kw)
        name = ctrl.robot.name
        assert tr.success, (name, q0, v0, tr.message)
        err = np.abs(tr.q - ctrl.q_star).max(axis=1)
        assert err[-1] < TOL_CONVERGED, (name, q0, v0, err[-1])
        assert err[-20:].max() < TOL_CONVERGED, (name, "not settled", err[-20:])
        if limit is not None:
            assert np.all(np.abs(tr.tau) <= limit), (name, np.abs(tr.tau).max(), limit)


# ---------------------------------------------------------------------------- the one call
@pytest.mark.parametrize(
    "name",
    [n if n in FAST else pytest.param(n, marks=pytest.mark.slow) for n in pp.bundled_models()],
)
def test_one_call_on_each_bundled_model(name):
    robot = pp.load_model(name)
    res = pp.tune_gains(robot, np.zeros(robot.n))
    search = res.domain_search
    assert search is not None and res.report.lyapunov_stable, (name, str(res))
    lo, hi = res.domain
    flo, fhi = search.feasible
    assert np.all(lo <= 0.0) and np.all(hi >= 0.0), (name, res.domain)
    assert np.all(flo <= lo) and np.all(hi <= fhi), (name, search.feasible)
    assert len(search.sides) == 2 * robot.s
    for d in search.sides:
        assert d.reason in ("limit", "coupling", "A5", "A7"), d
        if d.reason in ("A5", "A7"):
            assert d.q is not None and d.reason in d.detail and abs(d.feasible_bound) > abs(d.bound)
    # the domain is stated in the summary and the dict
    assert "domain       found by the search" in str(res)
    assert res.to_dict()["domain_search"]["sides"][0]["reason"] == search.sides[0].reason
    # the URDF's 1000 N / N m are honoured and stated
    np.testing.assert_array_equal(res.torque_limit, robot.effort_limits[robot.s :])
    assert np.all(res.peak_torque <= res.torque_limit), (name, res.peak_torque)
    _converges(res, limit=robot.effort_limits[robot.s :])


@pytest.mark.slow
def test_upright_cart_pole_stops_before_the_coupling_vanishes():
    """The coupling m_au = m l cos(pole) vanishes at +-90 deg: the whole circle has no gains,
    the search stops short of it on both sides, at A5 or A7, and says where."""
    robot = pp.load_model("cart_pole")
    res = pp.tune_gains(robot, np.zeros(2), samples=128, maxiter=10)
    flo, fhi = res.domain_search.feasible
    assert -np.pi / 2 < flo[0] < 0.0 < fhi[0] < np.pi / 2
    for d in res.domain_search.sides:
        assert d.reason in ("A5", "A7") and d.q is not None, d
        assert d.bound == pytest.approx(0.5 * d.feasible_bound, rel=1e-12)
    # the domain's upper side, grown once more past the found edge, really fails
    with pytest.raises(pp.GainError, match="no gains meet A5 and A7"):
        pp.tune_gains(
            robot,
            np.zeros(2),
            domain={"pole": (flo[0], np.pi / 2)},
            samples=128,
            maxiter=10,
        )


def test_hanging_crane_takes_its_joint_limits():
    res = pp.tune_gains(pp.load_model("overhead_crane"), np.zeros(4), samples=64, maxiter=4)
    assert res.domain_search.probes == 1
    assert all(d.reason == "limit" and "URDF limit" in d.detail for d in res.domain_search.sides)
    np.testing.assert_array_equal(res.domain[1][:2], [np.pi / 2, np.pi / 2])


def test_a_given_domain_keeps_its_meaning(incline):
    box = {"pendulum": (-0.3, 0.9)}
    res = pp.tune_gains(incline, np.zeros(2), domain=box, samples=64, maxiter=4)
    assert res.domain_search is None and res.domain_reason == "given by the caller"
    np.testing.assert_array_equal(res.domain[0], [-0.3, -1.0])


# ---------------------------------------------------------------------------- torque limits
def test_the_banked_torque_is_the_laws():
    """tau(alpha) = c + beta alpha + gamma alpha^2 on qdot = alpha w against
    PIDPBC.static_torque, with and without cancellation; the closed-form crossing of a
    limit lands on it."""
    crane = pp.load_model("overhead_crane")
    rng = np.random.default_rng(0)
    qs = rng.uniform(-0.5, 0.5, size=(12, 4))
    ws = unit_directions(rng, 12, 4)
    bank = _Bank(crane, qs, np.zeros(4))
    g = pp.Gains(ke=1.0, ka=1.0, ku=2.0, KP=1.0, KI=2.0, KD=0.3)
    for cancel in (True, False):
        ctrl = pp.PIDPBC(crane, g, np.zeros(4), cancel_potential=cancel)
        tb = _TorqueBank(crane, bank, ws, cancel, ctrl.q_star)
        c, beta, gamma = tb.coefficients(g, ctrl.KP, ctrl.KI, ctrl.KD)
        for k in range(12):
            for a in (0.0, 0.8, 3.1):
                law = ctrl.static_torque(qs[k], a * ws[k])
                ray = c[k] + beta[k] * a + gamma[k] * a**2
                assert np.abs(law - ray).max() <= TOL_TORQUE * (1.0 + np.abs(law).max())
        limit = np.full(2, 0.7 * np.abs(c).max())
        alpha = first_crossing(c, beta, gamma, limit)
        for k in np.flatnonzero(np.isfinite(alpha) & (alpha > 0)):
            tau = ctrl.static_torque(qs[k], alpha[k] * ws[k])
            assert np.abs(tau).max() == pytest.approx(limit[0], rel=1e-9)


def test_region_honours_a_torque_limit(paper):
    free = pp.region_of_attraction(
        paper, {"pendulum": (-0.3, 0.9)}, samples=512, torque_limits=None
    )
    assert free.torque_limit is None and free.peak_torque is not None
    limit = 0.3 * float(free.peak_torque[0])
    held = pp.region_of_attraction(
        paper, {"pendulum": (-0.3, 0.9)}, samples=512, torque_limits=limit
    )
    assert held.binding == "torque" and held.level < free.level
    assert held.peak_torque[0] <= limit * (1 + 1e-9)
    q, v = held.binding_state[:2], held.binding_state[2:]
    assert abs(paper.static_torque(q, v)[0]) == pytest.approx(limit, rel=1e-6)
    assert paper.lyapunov(q, v) == pytest.approx(held.level, rel=1e-12)
    assert "limit |tau| <=" in str(held)
    with pytest.raises(pp.ConfigurationError, match="torque_limits must be"):
        pp.region_of_attraction(paper, torque_limits="effort")


def test_one_newton_metre_wheel_is_tuned_within_its_limit():
    """A reaction-wheel pendulum whose URDF declares 1 N m: the one call keeps the torque
    within it over the region, and runs with the limit applied converge."""
    robot = _with_effort(pp.load_model("inertia_wheel_pendulum"), "1.0")
    res = pp.tune_gains(robot, np.zeros(2))
    np.testing.assert_array_equal(res.torque_limit, [1.0])
    assert res.peak_torque[0] <= 1.0 and not res.region.empty
    _converges(res, limit=1.0)
    # ignoring the limit gives faster, stronger gains
    free = pp.tune_gains(robot, np.zeros(2), torque_limits=None, samples=64, maxiter=6)
    assert free.torque_limit is None and "no limit" in str(free)


def test_a_limit_no_gains_can_keep_is_refused_with_the_numbers():
    robot = pp.load_model("inertia_wheel_pendulum")
    with pytest.raises(pp.GainError, match=r"within the limit \|tau\| <= \[0.0001\].*need \|tau\|"):
        pp.tune_gains(robot, np.zeros(2), torque_limits=1e-4, samples=64, maxiter=4)


# ---------------------------------------------------------------------------- nominal run
@pytest.mark.slow
def test_nominal_run_starts_near_q_star_on_a_long_rail():
    """A +-150 m rail: the nominal run starts inside the certified region, half way to its
    boundary, never 15 m along the rail; its peak torque is a small figure."""
    base = pp.load_model("cart_pole")
    xml = base.urdf_xml.replace('lower="-1.0" upper="1.0"', 'lower="-150.0" upper="150.0"')
    assert xml != base.urdf_xml
    robot = pp.Robot.from_urdf(xml, gravity=base.gravity)
    res = pp.tune_gains(robot, np.zeros(2), samples=128, maxiter=10)
    assert res.domain[1][1] == 150.0
    q0 = res.nominal.q0
    assert res.region.contains(q0) and abs(q0[1]) < 15.0, q0
    assert res.nominal.status == "success" and res.nominal.final_error < 1e-3
    assert np.all(res.nominal.peak_torque <= res.peak_torque * (1 + 1e-9)) or np.all(
        res.nominal.peak_torque < 1e3
    )


# ---------------------------------------------------------------------------- centred domains
def test_default_domain_is_centred_on_q_star():
    """A q* past pi by CAD rounding lies in the default box of a continuous joint; a limited
    joint keeps its limits, reaching out to a q* outside them by rounding only."""
    iwp = pp.load_model("inertia_wheel_pendulum")
    q = np.array([3.14159268, 0.5])
    lo, hi = validation.domain(iwp, None, centre=q)
    np.testing.assert_allclose([lo[0], hi[0]], [q[0] - np.pi, q[0] + np.pi], rtol=1e-15)
    assert lo[1] == pytest.approx(0.5 - np.pi) and lo[0] <= q[0] <= hi[0]
    crane = pp.load_model("overhead_crane")
    edge = np.array([np.pi / 2 + 1e-9, 0.0, 0.0, 0.0])
    lo, hi = validation.domain(crane, None, centre=edge)
    assert hi[0] == edge[0] and lo[0] == -np.pi / 2
    far = np.array([np.pi / 2 + 1e-3, 0.0, 0.0, 0.0])
    lo, hi = validation.domain(crane, None, centre=far)
    assert hi[0] == np.pi / 2
    # the message prints full precision: the value and the bound differ visibly
    with pytest.raises(pp.ConfigurationError) as err:
        validation.require_inside(crane, far, (lo, hi))
    assert f"sway1 = {float(far[0])!r} is above the upper bound {np.pi / 2!r}" in str(err.value)


def test_check_gains_and_region_default_to_the_centred_box():
    """The hanging inertia-wheel pendulum at pi + 2.6e-8 (CAD rounding): every default box
    contains it."""
    iwp = pp.load_model("inertia_wheel_pendulum")
    q_star = np.array([np.pi + 2.6e-8, 0.0])
    gains = pp.Gains(ke=1.0, ka=1.0, ku=2.0, KP=1.0, KI=1.0, KD=0.1)
    ctrl = pp.PIDPBC(iwp, gains, q_star, equilibrium_tol=1e-6)
    rep = ctrl.check_gains(samples=32)
    assert rep.domain[0][0] < q_star[0] < rep.domain[1][0]
    roa = pp.region_of_attraction(ctrl, samples=64, refine=False)
    assert roa.domain[0][0] < q_star[0] < roa.domain[1][0]


# ---------------------------------------------------------------------------- CLI
def test_cli_tune_without_domain_prints_it_and_why(capsys):
    code = cli.main(
        ["tune", "cart_pendulum_incline", "--q-star", "0", "0", "--samples", "64", "--maxiter", "4"]
    )
    out = capsys.readouterr().out
    assert code == 0, out
    assert "domain used (found, none given): --domain pendulum=" in out
    assert "pendulum lower" in out and "stops at A" in out
    assert any(x.startswith("--gains ") for x in out.splitlines())
    # the printed domain, passed back, is the same domain
    line = next(x for x in out.splitlines() if x.startswith("domain used"))
    items = line.split("--domain ", 1)[1].split()
    assert cli._parse_domain(items)["pendulum"][0] < 0.0 < cli._parse_domain(items)["pendulum"][1]


# ---------------------------------------------------------------------------- fast paths
@pytest.mark.parametrize("name", ["overhead_crane", "inertia_wheel_pendulum"])
def test_mass_matrices_stack_is_mass_matrix_per_row(name):
    """Robot.mass_matrices (one crba a row, mirrored and reordered once) against
    Robot.mass_matrix row by row: a permuted coordinate order, continuous joints."""
    robot = pp.load_model(name)
    lo, hi = robot.default_domain()
    qs = np.random.default_rng(2).uniform(lo, hi, size=(9, robot.n))
    stack = robot.mass_matrices(qs)
    for q, M in zip(qs, stack, strict=True):
        np.testing.assert_allclose(M, robot.mass_matrix(q), rtol=1e-14, atol=1e-15)


def test_members_at_rest_is_member(paper):
    """The membership at rest of many configurations at once (the region's samples) against
    RegionEstimate.contains one at a time (which also checks the domain and finiteness)."""
    roa = pp.region_of_attraction(paper, {"pendulum": (-0.3, 0.9)}, samples=256)
    lev = roa._member.__self__
    qs = np.random.default_rng(4).uniform([-0.3, -1.0], [0.9, 1.0], size=(120, 2))
    fast = lev.members(qs)
    slow = np.array([roa.contains(q) for q in qs])
    assert fast.any() and not fast.all()
    np.testing.assert_array_equal(fast, slow)


def test_the_one_call_is_deterministic(incline):
    a = pp.tune_gains(incline, np.zeros(2), samples=64, maxiter=4)
    b = pp.tune_gains(incline, np.zeros(2), samples=64, maxiter=4)
    np.testing.assert_array_equal(a.domain[0], b.domain[0])
    np.testing.assert_array_equal(a.domain[1], b.domain[1])
    assert a.gains == b.gains and a.domain_search.probes == b.domain_search.probes
    assert a.domain_reason == b.domain_reason


def test_lqr_region_honours_a_torque_limit(lqr):
    box = {"pendulum": (-0.3, 0.9)}
    free = pp.region_of_attraction(lqr, box, samples=256, torque_limits=None)
    q, v = free.binding_state[:2], free.binding_state[2:]
    tight = 0.5 * float(np.abs(lqr.torque(q, v)).max())
    held = pp.region_of_attraction(lqr, box, samples=256, torque_limits=tight)
    assert held.binding == "torque" and held.level < free.level
    e = held.binding_state - np.concatenate([lqr.q_star, np.zeros(2)])
    assert float(np.abs(lqr.torque(held.binding_state[:2], held.binding_state[2:])).max()) > tight
    assert lqr.lyapunov(held.binding_state[:2], held.binding_state[2:]) == pytest.approx(
        held.level, rel=1e-9
    ), e


def test_nominal_run_computes_its_region_when_none_is_given(lqr):
    """Any controller with a certified region: the LQR's run starts in its ellipsoid."""
    run = pp.nominal_run(lqr, domain={"pendulum": (-0.3, 0.9)}, t_final=20.0)
    region = pp.region_of_attraction(lqr, {"pendulum": (-0.3, 0.9)}, samples=512)
    assert region.contains(run.q0) and np.any(run.q0 != lqr.q_star)
    assert run.status == "success" and run.final_error < 1e-3
    with pytest.raises(pp.ConfigurationError, match="region must be a RegionEstimate"):
        pp.nominal_run(lqr, region="big")


# ---------------------------------------------------------------------------- public-style files
URDF_DIR = Path(__file__).parent / "data" / "urdf"


@pytest.mark.parametrize(
    ("name", "actuated"),
    [
        ("solidworks_reaction_wheel", "wheel_joint"),
        pytest.param("drake_cart_pole", "x", marks=pytest.mark.slow),
    ],
)
def test_one_call_on_a_public_style_file(name, actuated):
    """Upright at pi off by CAD rounding: the nearest q* to pi, then one call; the reaction
    wheel's 1 N m is honoured (runs with torque_limits='urdf'), the Drake cart-pole (no
    effort limit) converges."""
    robot = pp.Robot.from_urdf(URDF_DIR / f"{name}.urdf", actuated=[actuated])
    guess = np.zeros(robot.n)
    guess[0] = np.pi
    probe = pp.PIDPBC(robot, pp.Gains(ke=1.0, ka=1.0, ku=2.0), "nearest", q_star_guess=guess)
    q_star = probe.q_star
    res = pp.tune_gains(robot, q_star)
    lo, hi = res.domain
    assert lo[0] <= q_star[0] <= hi[0], (lo, hi, q_star)
    effort = robot.effort_limits[robot.s :]
    limit = effort if np.all(np.isfinite(effort) & (effort > 0)) else None
    if limit is not None:
        np.testing.assert_array_equal(res.torque_limit, limit)
        assert np.all(res.peak_torque <= limit)
    _converges(res, limit=limit)
