"""Certified regions of attraction (pp.region_of_attraction): the vectorised conditions
against the controller's own, the level against its definition, membership at the
threshold, and the certificate against closed-loop runs (it must not lie)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import pidpbc_pin as pp
from pidpbc_pin.analysis.region import SEGMENT_POINTS, _Bank, _segment_potential

PAPER_GAINS = pp.SEC_6_2.gains  # Sec. 6.2
CRANE_GAINS = pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07)

#: |q(t_final) - q*| [rad], [m] for runs started inside a certified region.
TOL_CONVERGED = 1e-5
#: agreement of the vectorised K, M_d, V_d with the controller's methods (relative).
TOL_BANK = 1e-10


@pytest.fixture(scope="module")
def crane_ctrl(crane):
    return pp.PIDPBC(crane, CRANE_GAINS, np.array([0.0, 0.0, 0.2, -0.1]))


@pytest.fixture(scope="module")
def paper_region(paper):
    return pp.region_of_attraction(paper, samples=512, seed=0)


@pytest.fixture(scope="module")
def crane_region(crane_ctrl):
    return pp.region_of_attraction(crane_ctrl, samples=512, seed=0)


# ---------------------------------------------------------------------------- the pieces
@pytest.mark.parametrize("which", ["paper", "crane_ctrl"])
def test_vectorised_conditions_equal_the_controllers(which, request):
    ctrl = request.getfixturevalue(which)
    robot, g = ctrl.robot, ctrl.gains
    qs = np.random.default_rng(3).uniform(*robot.default_domain(), size=(24, robot.n))
    bank = _Bank(robot, qs, ctrl.q_star)
    det = bank.gain(g, ctrl.KD)[1]
    ratio = bank.inertia_ratio(g, ctrl.KD)
    Vd = bank.potential(g, ctrl.KI)
    for k, q in enumerate(qs):
        assert abs(det[k] - ctrl.det_gain(q)) <= TOL_BANK * abs(ctrl.det_gain(q)), (which, q)
        w = np.linalg.eigvalsh(ctrl.desired_inertia(q))
        assert abs(ratio[k] - w[0] / abs(w).max()) <= TOL_BANK, (which, q)
        ref = ctrl.desired_potential(q)
        assert abs(Vd[k] - ref) <= TOL_BANK * max(1.0, abs(ref)), (which, q)


@pytest.mark.parametrize("which", ["paper", "crane_ctrl"])
def test_potential_along_a_segment_equals_the_quadrature_from_zero(which, request):
    """V_d along the segment q* -> q by cumulative Gauss-Legendre from q_u* (A6: V_N is
    path independent) against ctrl.desired_potential, whose V_N integrates from 0."""
    ctrl = request.getfixturevalue(which)
    q = ctrl.q_star + np.random.default_rng(5).uniform(-0.8, 0.8, ctrl.robot.n)
    points, values = _segment_potential(ctrl, q[None], SEGMENT_POINTS)
    points, values = points[0], values[0]
    assert points.shape == (SEGMENT_POINTS - 1, ctrl.robot.n)
    ref = np.array([ctrl.desired_potential(p) for p in points])
    np.testing.assert_allclose(values, ref, rtol=1e-10, atol=1e-12)


# ---------------------------------------------------------------------------- the level
def test_level_is_the_smallest_failing_value_and_binds_where_it_says(paper, paper_region):
    """On the paper's gains over the whole circle the region is bound by A5: at binding_q
    det K / det K* has fallen to the margin (the SLSQP refinement ends on that boundary)
    and V_d equals the level; no sample where A5 or A7 fails lies below it."""
    roa = paper_region
    assert roa.binding == "A5" and not roa.empty
    qb = roa.binding_q
    ratio = paper.det_gain(qb) / paper.det_gain(paper.q_star)
    assert ratio == pytest.approx(0.05, abs=1e-6)
    assert paper.desired_potential(qb) == pytest.approx(roa.level, rel=1e-12)
    qs = np.random.default_rng(11).uniform(*paper.robot.default_domain(), size=(400, 2))
    for q in qs:
        bad = paper.det_gain(q) / paper.det_gain(paper.q_star) <= 0.05
        if bad:
            assert paper.desired_potential(q) >= roa.level * (1 - 1e-9), q


def test_a_small_domain_binds_at_its_boundary(paper):
    """Inside |pendulum| <= 0.1 A5 and A7 hold: the boundary binds, at a point on it, and
    the level is the smallest V_d found on the faces (checked on a fine grid of them)."""
    roa = pp.region_of_attraction(
        paper, domain={"pendulum": (-0.1, 0.1), "cart": (-0.2, 0.2)}, samples=256, seed=1
    )
    assert roa.binding == "domain", str(roa)
    lo, hi = roa.domain
    qb = roa.binding_q
    assert np.any(np.isclose(qb, lo) | np.isclose(qb, hi)), qb
    grid = []
    for x in np.linspace(-0.2, 0.2, 81):
        grid += [(-0.1, x), (0.1, x)]
    for x in np.linspace(-0.1, 0.1, 41):
        grid += [(x, -0.2), (x, 0.2)]
    face_min = min(paper.desired_potential(np.array(p)) for p in grid)
    assert roa.level <= face_min * (1 + 1e-9)
    assert roa.level >= 0.95 * face_min  # the refinement found the face's minimum


def test_membership_at_the_threshold(paper, paper_region):
    """Just inside and just outside the level: at q* with a velocity of kinetic energy
    0.99 / 1.01 times the level (M_d > 0 there)."""
    roa = paper_region
    q = paper.q_star
    assert roa.contains(q) and roa.contains(q, np.zeros(2))
    d = np.array([1.0, -0.4])
    ke = 0.5 * d @ paper.desired_inertia(q) @ d
    for factor, inside in ((0.99, True), (1.01, False)):
        v = d * math.sqrt(factor * (roa.level - roa.minimum) / ke)
        assert roa.contains(q, v) is inside, factor
    beyond = paper.q_star + 1.02 * (roa.binding_q - paper.q_star)  # past where A5 binds
    assert paper.det_gain(beyond) / paper.det_gain(paper.q_star) < 0.05
    assert not roa.contains(beyond)
    assert not roa.contains([math.pi, 0.0])  # hanging down: V_d is far above the level


def test_seeded_and_deterministic(paper):
    a = pp.region_of_attraction(paper, samples=256, seed=4)
    b = pp.region_of_attraction(paper, samples=256, seed=4)
    assert a.level == b.level and a.fraction == b.fraction
    np.testing.assert_array_equal(a.binding_q, b.binding_q)
    np.testing.assert_array_equal(a.sample(3, seed=2)[1], b.sample(3, seed=2)[1])


# ---------------------------------------------------------------------------- the certificate
@pytest.mark.parametrize(
    ("which", "region", "t_final"),
    [("paper", "paper_region", 20.0), ("crane_ctrl", "crane_region", 40.0)],
)
def test_certificate_does_not_lie(which, region, t_final, request):
    """Seeded initial states drawn inside the certified region (velocities included) all
    converge to q* under pp.simulate; H_d never exceeds the level on the way and det K keeps
    its sign (the region is invariant)."""
    ctrl, roa = request.getfixturevalue(which), request.getfixturevalue(region)
    Q0, V0 = roa.sample(6, seed=7)
    for q0, v0 in zip(Q0, V0, strict=True):
        assert roa.contains(q0, v0)
        tr = pp.simulate(ctrl, q0, v0, t_final=t_final, solver=pp.Solver(n_out=201))
        assert tr.success, (which, q0, v0, tr.message)
        err = np.abs(tr.final_error()).max()
        assert err <= TOL_CONVERGED, (which, q0, v0, err)
        assert tr.H_d.max() <= roa.level * (1 + 1e-9), (which, q0, tr.H_d.max(), roa.level)
        assert np.all(np.sign(tr.det_K) == np.sign(ctrl.det_gain(ctrl.q_star)))


def test_paper_initial_state_is_outside_the_whole_circle_certificate(paper, paper_region):
    """The Sec. 6.2 run starts at (20 deg, -0.6 m), outside the certified region: its V_d
    is above the level where A5 binds (it converges all the same, as test_paper shows)."""
    q0 = np.array([math.radians(20.0), -0.6])
    assert paper.desired_potential(q0) > paper_region.level
    assert not paper_region.contains(q0)


def test_empty_when_A7_fails_at_the_equilibrium(incline):
    """k_e k_u > 0 on the upright pendulum: V_d has a saddle at q*, nothing is certified."""
    with pytest.warns(pp.GainWarning, match="fail A7 at q"):
        ctrl = pp.PIDPBC(
            incline, pp.Gains(ke=1.0, ka=1.0, ku=2.0, KP=1.0, KI=1.0, KD=0.1), np.zeros(2)
        )
    roa = pp.region_of_attraction(ctrl, samples=64)
    assert roa.empty and roa.binding == "equilibrium"
    assert not roa.contains(np.zeros(2))
    assert "EMPTY" in str(roa)
    with pytest.raises(pp.ConfigurationError, match="empty"):
        roa.sample(1)


# ---------------------------------------------------------------------------- the LQR
def test_lqr_region_is_the_ellipsoid_in_the_domain(lqr):
    roa = pp.region_of_attraction(lqr, samples=512, seed=0)
    assert roa.lyapunov.startswith("x^T P x") and not roa.empty
    P = lqr.P
    # closed form of the face minimum: (b - q_i*)^2 / (P^-1)_ii, attained at binding_state
    if roa.binding == "domain":
        e = roa.binding_state - np.concatenate([lqr.q_star, np.zeros(2)])
        assert e @ P @ e == pytest.approx(roa.level, rel=1e-12)
    # every seeded state of the ellipsoid has dV/dt < 0 of the nonlinear closed loop
    Q0, V0 = roa.sample(200, seed=3)
    assert max(lqr.lyapunov_rate(q, v) for q, v in zip(Q0, V0, strict=True)) < 0.0


def test_lqr_binding_rate_is_where_dV_dt_stops_being_negative():
    robot = pp.load_model("inertia_wheel_pendulum")
    lqr = pp.LQR(robot, np.zeros(2))
    roa = pp.region_of_attraction(lqr, samples=512, seed=0)
    assert roa.binding == "dV/dt", str(roa)
    x = roa.binding_state
    assert lqr.lyapunov_rate(x[:2], x[2:]) >= 0.0
    assert lqr.lyapunov(x[:2], x[2:]) == pytest.approx(roa.level, rel=1e-12)


def test_lqr_certificate_does_not_lie(lqr, incline):
    """States inside the LQR's certified ellipsoid converge on the nonlinear plant
    (solve_ivp on Pinocchio's ABA) and V decreases along each run."""
    roa = pp.region_of_attraction(lqr, samples=512, seed=0)
    n = incline.n

    def rhs(t, x):
        q, v = x[:n], x[n:]
        return np.concatenate([v, incline.forward_dynamics(q, v, lqr.torque(q, v))])

    Q0, V0 = roa.sample(5, seed=9)
    for q0, v0 in zip(Q0, V0, strict=True):
        sol = solve_ivp(
            rhs,
            (0.0, 30.0),
            np.concatenate([q0, v0]),
            method="DOP853",
            rtol=1e-9,
            atol=1e-11,
            t_eval=np.linspace(0.0, 30.0, 121),
        )
        assert sol.success
        V = np.array([lqr.lyapunov(x[:n], x[n:]) for x in sol.y.T])
        assert np.all(np.diff(V) <= 1e-12 * V[0]), q0
        assert np.abs(sol.y[:, -1]).max() <= TOL_CONVERGED, (q0, v0)


# ---------------------------------------------------------------------------- surface
def test_text_html_and_dict(paper_region):
    roa = paper_region
    text = str(roa)
    assert "bound by A5" in text and "not a proof" in text and "512 seeded samples" in text
    assert "pidpbc-region" in roa._repr_html_()
    d = json.loads(json.dumps(roa.to_dict()))
    assert d["binding"] == "A5" and d["level"] == roa.level and d["samples"] == 512
    assert "RegionEstimate(" in repr(roa)


def test_bad_input_is_named(paper, incline):
    with pytest.raises(pp.ConfigurationError, match="contain the equilibrium"):
        pp.region_of_attraction(paper, domain={"pendulum": (0.1, 0.5)})
    with pytest.raises(pp.ConfigurationError, match="det_margin"):
        pp.region_of_attraction(paper, det_margin=1.5)
    with pytest.raises(pp.ConfigurationError, match="samples"):
        pp.region_of_attraction(paper, samples=0)
    # the paper's gains with a = b filtering: the fast mode of eq. (17) grows
    with pytest.warns(pp.GainWarning, match=r"pole at \+\d"):
        filtered = pp.PIDPBC(incline, PAPER_GAINS, np.zeros(2), derivative="filtered")
    with pytest.raises(pp.ConfigurationError, match="exact derivative"):
        pp.region_of_attraction(filtered)
    with pytest.raises(pp.ConfigurationError, match="PIDPBC or LQR"):
        pp.region_of_attraction(object())
    roa = pp.region_of_attraction(paper, samples=16)
    with pytest.raises(pp.ConfigurationError, match=r"shape \(2,\)"):
        roa.contains([0.0, 0.0, 0.0])
