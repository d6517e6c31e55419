"""Reproduction of Romero, Donaire, Ortega (2018) in closed-loop simulations.

* Sec. 6.2: the inclined cart-pendulum with the paper's gains, q(0) = (20 deg, -0.6 m),
  q_a* = 0 on (0, 5) s and -0.3 m on (5, 10) s, with and without cancellation of V_a, and
  the three gain sweeps of Figs. 3-11 (k_a, k_u, k_e varied one at a time; k_u = -450 is
  the gain of Fig. 12).
* eq. dotu in integrated form along closed-loop trajectories, U = H_d (eq. uequhd) when
  z1(0) is set by eq. z10, and the integrator and static forms of the PID (eq. z11).
* Prop. 5 (convergence without A7), the overhead crane and the inertia-wheel pendulum.
* The remark of Sec. 3.1 that the approximate differentiator (eq. appdif) is not adequate
  for the pendular system.

Gain conditions are checked on the **operating domain** of a run: the bounding box of the
configurations it visits (a numerical check on samples, not a proof).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import pidpbc_pin as pp

PAPER_GAINS = pp.SEC_6_2.gains  # Sec. 6.2
Q0 = np.array(pp.SEC_6_2.q0)  # (pendulum [rad], cart [m]) = (20 deg, -0.6 m)

#: |q(10 s) - q*| for the paper's gains [rad], [m] (the decay is exponential; measured ~7e-6).
TOL_FINAL_NOMINAL = 1e-4
#: |q(10 s) - q*| in the gain sweeps, whose slowest member decays to ~2e-4.
TOL_FINAL_SWEEP = 1e-3
#: relative error of U(t) - U(0) = -int |y_d|^2_KP dt (eq. dotu), integration at rtol 1e-9.
TOL_DOTU = 1e-6
#: |U - H_d| relative to max |H_d| (eq. uequhd, exact up to the integrator's drift of z1).
TOL_U_HD = 1e-8


def _operating_domain(traj):
    """Bounding box of the configurations a run visits."""
    return traj.q.min(axis=0), traj.q.max(axis=0)


def _sec62(robot, gains=PAPER_GAINS, cancel=True, **kw):
    ctrl = pp.SEC_6_2.controller(robot, gains, cancel_potential=cancel)
    solver = kw.pop("solver", pp.Solver())
    return pp.SEC_6_2.simulate(ctrl, solver=dataclasses.replace(solver, n_out=201), **kw)


@pytest.fixture(scope="module")
def runs(robot):
    """The Sec. 6.2 scenario in both variants, with the dissipation integrated."""
    return {
        cancel: _sec62(robot, cancel=cancel, solver=pp.Solver(record_dissipation=True))
        for cancel in (True, False)
    }


# ---------------------------------------------------------------------------- Sec. 6.2
@pytest.mark.parametrize("cancel", [True, False])
def test_sec62_regulates_both_set_points(runs, cancel):
    tr = runs[cancel]
    assert tr.success, tr.message
    first, second = tr.segments()
    # q_a* = 0 reached before the change at 5 s, q_a* = -0.3 m before the end at 10 s
    for seg, target in ((first, (0.0, 0.0)), (second, (0.0, -0.3))):
        np.testing.assert_array_equal(seg.q_star[-1], target)
        assert np.abs(seg.final_error()).max() <= 2e-3, (cancel, seg.final_error())
        ts = seg.settling_time(band=0.02, reference="peak")
        assert ts < 4.0, (cancel, ts)
    assert np.abs(tr.final_error()).max() <= TOL_FINAL_NOMINAL, tr.final_error()
    # K(q_u) of eq. bark0 keeps its sign and stays away from 0 along the motion (A5)
    assert np.all(tr.det_K < 0) and np.abs(tr.det_K).min() >= 0.1 * abs(tr.det_K[0])


def test_sec62_variants_are_the_same_closed_loop(runs):
    """Under A8 (grad V_a = s_a constant) the Prop. 4 law with z1 shifted by -k_e K_I^-1 s_a
    gives tau = u + s_a exactly: both variants produce one trajectory."""
    a, b = runs[True], runs[False]
    np.testing.assert_array_equal(a.t, b.t)
    assert np.abs(a.q - b.q).max() <= 1e-8
    np.testing.assert_allclose(a.tau, b.tau, rtol=0, atol=1e-6)
    offset = np.broadcast_to(b.controller.z1_equilibrium, b.z1.shape)
    np.testing.assert_allclose(b.z1 - a.z1, offset, rtol=0, atol=1e-7)


def test_sec62_records_the_signals_of_figs_3_to_11(runs):
    tr = runs[True]
    for name in ("q", "v", "u", "K"):
        arr = getattr(tr, name)
        assert arr.shape[0] == len(tr) and np.all(np.isfinite(arr)), name
    # u = tau - grad V_a (eq. utau): grad V_a = -(M_c + m) g sin(psi) on the incline
    p = pp.models.CartPendulumInclineParams()
    grad_Va = -(p.cart_mass + p.pendulum_mass) * p.gravity * math.sin(p.incline)
    np.testing.assert_allclose(tr.u[:, 0], tr.tau[:, 0] - grad_Va, rtol=0, atol=1e-9)
    # K(q_u) against the closed form of Sec. 6.2 with the sign of its k_u term corrected
    # (eq. bark0 gives +k_u; the printed -k_u is a typo, see docs/paper-notes.md)
    m, M = p.pendulum_mass, p.cart_mass
    ke, ka, ku, KD = (getattr(PAPER_GAINS, k) for k in ("ke", "ka", "ku", "KD"))
    d = tr.q[:, 0] - p.incline
    K_closed = (
        ku * KD * m * np.cos(d) ** 2 / ((M + m) * (M + m * np.sin(d) ** 2)) + ke + ka * KD / (M + m)
    )
    np.testing.assert_allclose(tr.K[:, 0, 0], K_closed, rtol=1e-10)


SWEEPS = [
    ("ka", 40.0),
    ("ka", 60.0),
    ("ku", -400.0),
    ("ku", -450.0),
    ("ku", -550.0),
    ("ke", 4.0),
    ("ke", 6.0),
    ("ke", 8.0),
]


@pytest.mark.slow
@pytest.mark.parametrize(("gain", "value"), SWEEPS)
def test_sec62_gain_sweeps_converge(robot, gain, value):
    """Figs. 3-11: one of k_a, k_u, k_e varied around (50, -500, 5), the others nominal;
    every run regulates both set points and satisfies A5 and A7 where it moves."""
    gains = PAPER_GAINS.replace(**{gain: value})
    tr = _sec62(robot, gains)
    assert tr.success, (gain, value, tr.message)
    assert np.abs(tr.final_error()).max() <= TOL_FINAL_SWEEP, (gain, value, tr.final_error())
    for seg in tr.segments():
        ts = seg.settling_time(band=0.02, reference="peak")
        assert ts < 5.0, (gain, value, ts)
    report = tr.controller.check_gains(samples=64, domain=_operating_domain(tr))
    assert report["A5"].holds and report["A7"].holds, (gain, value, str(report))


# ---------------------------------------------------------------------------- eq. dotu, eq. uequhd
@pytest.mark.parametrize("cancel", [True, False])
def test_storage_decreases_as_eq_dotu_along_each_segment(runs, cancel):
    """U(t) - U(t_0) = -int_{t_0}^t |y_d|^2_{K_P} ds on each constant-set-point segment."""
    tr = runs[cancel]
    assert tr.dissipation is not None
    for seg in tr.segments():
        dU = seg.U - seg.U[0]
        W = seg.dissipation - seg.dissipation[0]
        rel = np.abs(dU + W).max() / np.abs(W).max()
        assert rel <= TOL_DOTU, (cancel, seg.t[0], rel)
        assert np.all(np.diff(seg.U) <= 1e-9 * np.abs(seg.U).max())


@pytest.mark.parametrize("cancel", [True, False])
def test_storage_equals_lyapunov_function_with_z10(runs, cancel):
    """With z1(0) of eq. z10 (and the jumps at set-point changes) U = H_d (eq. uequhd);
    without cancellation the storage functions of Prop. 4 differ by a constant."""
    tr = runs[cancel]
    scale = np.abs(tr.H_d).max()
    for seg in tr.segments():
        diff = seg.U - seg.H_d
        if cancel:
            assert np.abs(diff).max() <= TOL_U_HD * scale, np.abs(diff).max()
        else:
            assert np.ptp(diff) <= TOL_U_HD * scale, np.ptp(diff)
        assert np.all(np.diff(seg.H_d) <= 1e-9 * scale)  # H_d is a Lyapunov function


@pytest.mark.slow
def test_integrator_and_static_forms_agree_without_cancellation(robot, runs):
    static = _sec62(robot, cancel=False, feedback=pp.Feedback(form="static"))
    assert static.success
    assert np.abs(static.q - runs[False].q).max() <= 1e-8
    np.testing.assert_allclose(static.z1, runs[False].z1, rtol=0, atol=1e-7)


# ---------------------------------------------------------------------------- A7 and Prop. 5
@pytest.mark.parametrize("name", ["cart_pendulum_incline", "overhead_crane"])
def test_det_M_d_is_a_positive_multiple_of_det_K(name):
    """det M_d = (k_e k_u)^s k_a^m det m^s_uu det m_aa det K (from eq. mdph, bark0): M_d can
    lose definiteness only where K(q_u) is singular, so on a connected domain where A5
    holds, A7's M_d > 0 is decided at one configuration."""
    robot = pp.load_model(name)
    gains = (
        PAPER_GAINS
        if name == "cart_pendulum_incline"
        else pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07)
    )
    c = pp.PIDPBC(robot, gains, np.zeros(robot.n))
    g, s, m = gains, robot.s, robot.m
    lo, hi = robot.default_domain()
    for q in np.random.default_rng(7).uniform(lo, hi, size=(32, robot.n)):
        m_uu, m_au, m_aa = robot.mass_blocks(q)
        mus = m_uu - m_au.T @ np.linalg.solve(m_aa, m_au)
        expected = (
            (g.ke * g.ku) ** s * g.ka**m * np.linalg.det(mus) * np.linalg.det(m_aa) * c.det_gain(q)
        )
        got = np.linalg.det(c.desired_inertia(q))
        assert abs(got - expected) <= 1e-9 * abs(expected), (name, q, got, expected)


@pytest.mark.slow
def test_prop5_converges_where_A7_fails(robot):
    """Fig. 12 gains (k_u = -450), q* = 0 from q(0) = (20 deg, -0.6 m): A7 fails on the
    pendulum's whole circle (M_d indefinite for q_u outside about (-18, 58) deg), while A5
    and A9 hold where the trajectory moves, and the bounded trajectory converges to q*
    (Prop. 5, which does not ask for A7).

    A7 cannot fail *inside* a connected domain where A5 holds unless M_d(q*) itself is
    indefinite (test_det_M_d_is_a_positive_multiple_of_det_K), and then U = H_d, which never
    increases, is below H_d(q*, 0) arbitrarily near the equilibrium: no neighbourhood
    converges. So a Prop. 5 run that converges can only leave A7 where it does not go."""
    gains = PAPER_GAINS.replace(ku=-450.0)
    c = pp.PIDPBC(robot, gains, np.zeros(2))
    tr = pp.simulate(c, Q0, t_final=10.0, solver=pp.Solver(n_out=201))
    assert tr.success, tr.message
    assert np.abs(tr.q).max() <= 1.0 and np.abs(tr.v).max() <= 10.0  # bounded
    assert np.abs(tr.final_error()).max() <= 1e-6, tr.final_error()
    full = c.check_gains(samples=256)
    assert not full["A7"].holds, str(full)
    box = _operating_domain(tr)
    assert c.check_gains(samples=128, domain=box)["A5"].holds
    assert pp.check_assumptions(robot, samples=128, seed=0, domain=box)["A9"].holds


# ---------------------------------------------------------------------------- other robots
CRANE_GAINS = pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07)
IWP_GAINS = pp.Gains(ke=0.5, ka=0.5, ku=-20.0, KP=0.4, KI=2.0, KD=0.02)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "gains", "q0", "tol"),
    [
        ("overhead_crane", CRANE_GAINS, [0.3, -0.2, -0.5, 0.4], 2e-4),
        ("inertia_wheel_pendulum", IWP_GAINS, [0.3, 0.0], 1e-9),
    ],
)
def test_other_benchmarks_regulated_with_checked_gains(name, gains, q0, tol):
    robot = pp.load_model(name)
    c = pp.PIDPBC(robot, gains, np.zeros(robot.n))
    report = c.check_gains(samples=256)
    assert report.lyapunov_stable, str(report)  # A5 and A7 on the default domain
    tr = pp.simulate(c, np.array(q0), t_final=20.0, solver=pp.Solver(n_out=201))
    assert tr.success, tr.message
    assert np.abs(tr.final_error()).max() <= tol, (name, tr.final_error())
    scale = np.abs(tr.H_d).max()
    assert np.all(np.diff(tr.H_d) <= 1e-9 * scale), name
    assert np.abs(tr.U - tr.H_d).max() <= TOL_U_HD * scale, name


# ---------------------------------------------------------------------------- Sec. 3.1 remark
@pytest.mark.parametrize("bandwidth", [1e2, 1e3, 1e4])
def test_approximate_differentiator_is_not_adequate_for_the_pendulum(robot, bandwidth):
    """With the paper's gains sign K(q_u) = -sign k_e where the motion happens, and the fast
    mode of the filter in eq. appdif, e' = -(a (K - k_e) / k_e + b) e, is unstable for every
    a = b: the filtered PID diverges, the sooner the wider its bandwidth (within some 20
    e-folding times 1/rate of that mode, about 4/a s)."""
    with pytest.warns(pp.GainWarning, match=r"pole at \+"):  # the unstable fast mode
        c = pp.PIDPBC(
            robot,
            PAPER_GAINS,
            np.zeros(2),
            derivative="filtered",
            derivative_filter=(bandwidth, bandwidth),
        )
    K0 = c.nonlinear_gain(Q0)[0, 0]
    rate = -(bandwidth * (K0 - PAPER_GAINS.ke) / PAPER_GAINS.ke + bandwidth)
    assert rate > 0
    tr = pp.simulate(c, Q0, t_final=1.0, solver=pp.Solver(n_out=101, max_state_norm=1e3))
    assert tr.status == "diverged", tr.message
    assert tr.t_end <= 20.0 / rate, (bandwidth, tr.t_end, rate)
