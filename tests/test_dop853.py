"""The package's DOP853 (:class:`pidpbc_pin.simulation.dop853.Dop853`) checked as a method.

- the tableau against the order conditions on every rooted tree: order 8 of the weights, 5
  and 3 of the embedded solutions behind the error estimators, 7 of the dense output for
  every theta (a mistyped coefficient fails here);
- the order measured: fixed steps of h, h/2, h/4 on nonlinear problems with closed forms
  (global error ratios 2^8), and one step from the exact value (local error of the step's
  end h^9, of the interpolant at mid-step h^8: order 7);
- against closed forms and against scipy's public ``solve_ivp(method="DOP853")`` to stated
  tolerances (harmonic oscillator, Van der Pol with rejected steps, the closed loops of the
  bundled models with their stop events), with the step counts within a few per cent;
- rejected steps, the failure of a finite-time blow-up, events located by Brent's method
  on the interpolant to their tolerance, the solver's interface, and the same bits in
  another process (determinism; the arithmetic is compiled in a fixed order).
"""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.integrate as si
from scipy.optimize import brentq

import pidpbc_pin as pp
from pidpbc_pin.simulation import continuous
from pidpbc_pin.simulation import dop853 as dp
from pidpbc_pin.simulation.dop853 import Dop853, Dop853Interpolant

PAPER_GAINS = pp.Gains(ke=5.0, ka=50.0, ku=-500.0, KP=1.0, KI=2.0, KD=0.1)
CRANE_GAINS = pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07)
Q0 = np.array([math.radians(20.0), -0.6])

#: order conditions: residual of a condition (coefficients are 30-digit decimals rounded
#: to doubles, summed with weights up to ~500)
TOL_CONDITION = 1e-12
#: the same ODE, the same rtol, this code against scipy's: steps whose sizes differ in
#: their last bits give states that differ by the global errors, a few rtol
TOL_VS_SCIPY = 50.0
#: accepted steps, this code against scipy's (the same control, other rounding)
STEPS_VS_SCIPY = 0.03


# ------------------------------------------------------------------ order conditions
def _grow(by_size, found, left, smallest, kids):
    """Add to ``found`` every multiset of subtrees of ``left`` nodes in all, each at least
    ``smallest`` as (size, tree), appended to ``kids``."""
    if left == 0:
        found.add(tuple(sorted(kids)))
        return
    for size in range(1, left + 1):
        for t in by_size[size]:
            if (size, t) >= smallest:
                _grow(by_size, found, left - size, (size, t), [*kids, t])


def _trees(order):
    """All rooted trees with at most ``order`` nodes, as sorted tuples of subtrees."""
    by_size = {1: [()]}
    for n in range(2, order + 1):
        found: set[tuple] = set()
        _grow(by_size, found, n - 1, (0, ()), [])
        by_size[n] = sorted(found)
    return [(n, t) for n in range(1, order + 1) for t in by_size[n]]


def _size(t):
    return 1 + sum(_size(c) for c in t)


def _gamma(t):
    return _size(t) * math.prod(_gamma(c) for c in t)


def _stage_weights(t, A):
    """The stage vector of tree t: prod over its subtrees of A @ (their vectors)."""
    g = np.ones(A.shape[0])
    for c in t:
        g = g * (A @ _stage_weights(c, A))
    return g


def test_there_are_200_trees_up_to_order_8():
    assert [sum(1 for n, _ in _trees(8) if n == k) for k in range(1, 9)] == [
        1, 1, 2, 4, 9, 20, 48, 115,
    ]  # fmt: skip


def test_nodes_are_the_row_sums_of_the_matrix():
    np.testing.assert_allclose(dp.A.sum(axis=1), dp.C, rtol=0, atol=1e-14)
    assert dp.C[11] == dp.C[12] == 1.0


@pytest.mark.parametrize(
    ("name", "order"), [("b, order 8", 8), ("b - E5, order 5", 5), ("bhh, order 3", 3)]
)
def test_the_weights_meet_the_order_conditions(name, order):
    A = dp.A[:12, :12]
    weights = {
        "b, order 8": dp.B,
        "b - E5, order 5": dp.B - dp.E5,
        "bhh, order 3": np.zeros(12),
    }[name]
    if order == 3:
        weights[[0, 8, 11]] = dp.BHH
    worst = max(abs(weights @ _stage_weights(t, A) - 1.0 / _gamma(t)) for _, t in _trees(order))
    assert worst <= TOL_CONDITION, (name, worst)
    if order < 8:  # an estimator of exactly that order: some tree of the next order fails
        nxt = max(abs(weights @ _stage_weights(t, A) - 1.0 / _gamma(t))
                  for n, t in _trees(order + 1) if n == order + 1)  # fmt: skip
        assert nxt > 1e-6, (name, nxt)


def _dense_weights(theta):
    """b(theta) over the 16 stages: y(theta) = y_old + h b(theta) . k (module docstring)."""
    e0, e12 = np.eye(16)[0], np.eye(16)[12]
    b = np.zeros(16)
    b[:12] = dp.B
    F = [b, e0 - b, 2 * b - e0 - e12, *dp.D]
    x, x1 = theta, 1.0 - theta
    acc = F[6]
    for r in range(5, -1, -1):
        acc = F[r] + (x1 if r % 2 == 0 else x) * acc
    return x * acc


@pytest.mark.parametrize("theta", [0.1, 0.37, 0.5, 0.8, 1.0])
def test_the_dense_output_meets_the_conditions_of_order_7(theta):
    bt = _dense_weights(theta)
    worst = max(
        abs(bt @ _stage_weights(t, dp.A) - theta ** _size(t) / _gamma(t)) for _, t in _trees(7)
    )
    assert worst <= TOL_CONDITION, (theta, worst)
    eighth = max(abs(bt @ _stage_weights(t, dp.A) - theta ** _size(t) / _gamma(t))
                 for n, t in _trees(8) if n == 8)  # fmt: skip
    if theta < 1.0:  # order 7, not 8, inside the step
        assert eighth > 1e-8, (theta, eighth)


# ------------------------------------------------------------------ the order, measured
def _fixed_steps(fun, y0, t1, steps):
    """Integrate with ``steps`` equal steps: tolerances so loose that every step is
    accepted, and max_step = first_step = h so that none grows."""
    h = t1 / steps
    s = Dop853(fun, 0.0, np.array(y0), t1, rtol=1e3, atol=1e3, max_step=h, first_step=h)
    count = 0
    while s.status == "running":
        assert s.step() is None
        count += 1
    assert count == steps and s.nfev == 1 + 12 * steps
    return s


def _kepler(t, y):
    """A circular Kepler orbit (nonlinear): y = (cos t, sin t, -sin t, cos t)."""
    r3 = (y[0] ** 2 + y[1] ** 2) ** 1.5
    return np.array([y[2], y[3], -y[0] / r3, -y[1] / r3])


def test_fixed_steps_converge_with_order_8():
    """A circular Kepler orbit over 8 s in 16, 32, 64 equal steps: the error at the end
    falls 2^8-fold a halving (orders measured between 7.5 and 8.5)."""
    t1 = 8.0
    exact = np.array([math.cos(t1), math.sin(t1), -math.sin(t1), math.cos(t1)])
    errors = [
        np.abs(_fixed_steps(_kepler, [1.0, 0.0, 0.0, 1.0], t1, n).y - exact).max()
        for n in (16, 32, 64)
    ]
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    assert all(7.5 <= p <= 8.5 for p in orders), (errors, orders)


def test_one_step_local_errors_give_order_8_at_the_end_and_7_inside():
    """The Kepler orbit from its exact value, one step of h = 0.8, 0.4, 0.2: the end's error
    falls as h^9 (a method of order 8), the interpolant's at mid-step as h^8 (order 7)."""

    def exact(t):
        return np.array([math.cos(t), math.sin(t), -math.sin(t), math.cos(t)])

    end, mid = [], []
    for h in (0.8, 0.4, 0.2):
        s = Dop853(_kepler, 0.0, exact(0.0), h, rtol=1e3, atol=1e3, first_step=h)
        s.step()
        assert s.t == h
        end.append(np.abs(s.y - exact(h)).max())
        mid.append(np.abs(s.dense_output()(0.5 * h) - exact(0.5 * h)).max())
    p_end = [math.log2(end[i] / end[i + 1]) for i in range(2)]
    p_mid = [math.log2(mid[i] / mid[i + 1]) for i in range(2)]
    assert all(8.5 <= p <= 9.5 for p in p_end), (end, p_end)
    assert all(7.5 <= p <= 8.5 for p in p_mid), (mid, p_mid)


# ------------------------------------------------------------------ against closed forms, scipy
def _run(fun, t0, y0, t1, **kw):
    s = Dop853(fun, t0, np.array(y0, dtype=float), t1, **kw)
    steps = 0
    while s.status == "running":
        assert s.step() is None
        steps += 1
    return s, steps


def _oscillator(t, y):
    return np.array([y[1], -y[0]])


@pytest.mark.parametrize("rtol", [1e-6, 1e-9, 1e-12])
def test_harmonic_oscillator_against_its_closed_form_and_scipy(rtol):
    kw = {"rtol": rtol, "atol": rtol * 1e-2}
    s, steps = _run(_oscillator, 0.0, [1.0, 0.0], 20.0, **kw)
    exact = np.array([math.cos(20.0), -math.sin(20.0)])
    ref = si.solve_ivp(_oscillator, (0.0, 20.0), [1.0, 0.0], method="DOP853", **kw)
    err, err_ref = np.abs(s.y - exact).max(), np.abs(ref.y[:, -1] - exact).max()
    assert err <= 5.0 * rtol, (rtol, err)  # the global error tracks rtol
    assert err <= 1.5 * err_ref + 1e-14, (err, err_ref)
    assert abs(steps - (ref.t.size - 1)) <= max(2, STEPS_VS_SCIPY * steps), (steps, ref.t.size)


def _van_der_pol(t, y):
    """Van der Pol, mu = 8: fast phases force rejected steps; returns a list."""
    return [y[1], 8.0 * (1.0 - y[0] ** 2) * y[1] - y[0]]


def test_van_der_pol_against_scipy_with_rejected_steps():
    kw = {"rtol": 1e-8, "atol": np.array([1e-10, 1e-8])}
    s, steps = _run(_van_der_pol, 0.0, [2.0, 0.0], 30.0, **kw)
    ref = si.solve_ivp(_van_der_pol, (0.0, 30.0), [2.0, 0.0], method="DOP853", **kw)
    tight = si.solve_ivp(_van_der_pol, (0.0, 30.0), [2.0, 0.0], method="DOP853", rtol=1e-13,
                         atol=1e-13)  # fmt: skip
    truth = tight.y[:, -1]
    err, err_ref = np.abs(s.y - truth).max(), np.abs(ref.y[:, -1] - truth).max()
    assert err <= TOL_VS_SCIPY * 1e-8 * np.abs(truth).max(), (err, err_ref)
    assert abs(steps - (ref.t.size - 1)) <= STEPS_VS_SCIPY * steps, (steps, ref.t.size)
    # rejected attempts cost 11 evaluations each: f(t0), the starting step's Euler
    # evaluation, 12 an accepted step
    rejected, rest = divmod(s.nfev - 2 - 12 * steps, 11)
    assert rest == 0 and rejected >= 20, (s.nfev, steps)


def test_backward_in_time_with_max_step():
    s, steps = _run(_oscillator, 5.0, [math.cos(5.0), -math.sin(5.0)], -5.0, rtol=1e-10,
                    atol=1e-12, max_step=0.05)  # fmt: skip
    assert steps >= 200 and s.t == -5.0
    np.testing.assert_allclose(s.y, [math.cos(-5.0), -math.sin(-5.0)], atol=1e-9)


def test_a_blow_up_fails_with_too_small_a_step():
    """y' = y^2 from 1 blows up at t = 1: the step shrinks until it is under 10 ulps."""
    s = Dop853(lambda t, y: y * y, 0.0, np.array([1.0]), 2.0, rtol=1e-8, atol=1e-10)
    msg = None
    while s.status == "running":
        msg = s.step()
    assert s.status == "failed" and msg == dp.TOO_SMALL_STEP
    assert abs(s.t - 1.0) < 1e-6, s.t


def test_a_nan_field_rejects_until_the_step_is_too_small():
    s = Dop853(lambda t, y: np.array([math.nan if t > 0.5 else -y[0]]), 0.0, np.array([1.0]),
               2.0, rtol=1e-8, atol=1e-10)  # fmt: skip
    while s.status == "running":
        s.step()
    assert s.status == "failed" and 0.4 < s.t <= 0.5


# ------------------------------------------------------------------ dense output, events
def test_dense_output_shapes_ends_and_refusals():
    s = Dop853(_oscillator, 0.0, np.array([1.0, 0.0]), 2.0, rtol=1e-9)
    s.step()
    sol = s.dense_output()
    assert isinstance(sol, Dop853Interpolant) and sol.t_min == 0.0 and sol.t_max == s.t
    assert sol(0.5 * s.t).shape == (2,) and sol(np.array([0.1, 0.2])).shape == (2, 2)
    np.testing.assert_allclose(sol(s.t), s.y, rtol=0, atol=1e-15)
    np.testing.assert_allclose(sol(s.t_old), s.y_old, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="1-D"):
        sol(np.zeros((2, 2)))


def test_dense_output_is_as_accurate_inside_the_steps_as_at_their_ends():
    s = Dop853(_oscillator, 0.0, np.array([1.0, 0.0]), 20.0, rtol=1e-10, atol=1e-12)
    worst_mid = worst_end = 0.0
    while s.status == "running":
        s.step()
        tm = 0.5 * (s.t_old + s.t)
        worst_mid = max(
            worst_mid, np.abs(s.dense_output()(tm) - [math.cos(tm), -math.sin(tm)]).max()
        )
        worst_end = max(worst_end, np.abs(s.y - [math.cos(s.t), -math.sin(s.t)]).max())
    assert worst_mid <= 2.0 * worst_end + 1e-11, (worst_mid, worst_end)


def test_events_are_located_on_the_interpolant_to_their_tolerance():
    """cos t = 0.5 at t = pi/3 + 2 pi k and 5 pi/3 + 2 pi k: Brent's method on each step's
    interpolant, as the engine does (xtol = rtol = 4 eps), against the closed form and
    against solve_ivp's events."""
    s = Dop853(_oscillator, 0.0, np.array([1.0, 0.0]), 15.0, rtol=1e-10, atol=1e-12)
    roots = []
    g_old = s.y[0] - 0.5
    while s.status == "running":
        s.step()
        g_new = s.y[0] - 0.5
        if g_old * g_new < 0:
            sol = s.dense_output()
            eps = 4 * np.finfo(float).eps
            g = lambda t, sol=sol: sol(t)[0] - 0.5  # noqa: E731
            roots.append(brentq(g, s.t_old, s.t, xtol=eps, rtol=eps))
        g_old = g_new
    exact = sorted(
        r + 2 * math.pi * k for k in range(3) for r in (math.pi / 3, 5 * math.pi / 3)
        if r + 2 * math.pi * k < 15.0
    )  # fmt: skip
    assert len(roots) == len(exact) == 5
    np.testing.assert_allclose(roots, exact, rtol=0, atol=1e-9)
    ref = si.solve_ivp(_oscillator, (0.0, 15.0), [1.0, 0.0], method="DOP853", rtol=1e-10,
                       atol=1e-12, events=lambda t, y: y[0] - 0.5)  # fmt: skip
    np.testing.assert_allclose(roots, ref.t_events[0], rtol=0, atol=1e-9)


# ------------------------------------------------------------------ the solver's interface
def test_solver_class_is_the_package_dop853_and_scipys_for_other_methods():
    assert continuous.solver_class("DOP853") is Dop853
    assert continuous.solver_class("RK45") is si.RK45


def test_scipys_public_class_serves_where_the_module_cannot_be_imported(monkeypatch):
    monkeypatch.setattr(continuous, "_dop853", pp._lazy.LazyModule("pidpbc_pin_no_such"))
    assert continuous.solver_class("DOP853") is si.DOP853


def test_options_scipy_has_and_this_solver_has_not_are_refused():
    with pytest.raises(TypeError, match="vectorized"):
        Dop853(_oscillator, 0.0, np.ones(2), 1.0, vectorized=True)
    with pytest.raises(TypeError):
        Dop853(lambda t, y: 1j * y, 0.0, np.array([1.0 + 1j]), 1.0)


def test_a_scalar_or_list_field_is_made_an_array():
    s, _ = _run(lambda t, y: -0.5 * y[0], 0.0, [1.0], 2.0, rtol=1e-10, atol=1e-12)
    assert s.y.shape == (1,) and s.y[0] == pytest.approx(math.exp(-1.0), rel=1e-9)
    s, _ = _run(_van_der_pol, 0.0, [2.0, 0.0], 1.0, rtol=1e-8)
    assert s.y.shape == (2,)


def test_no_private_scipy_name_is_imported_by_the_package():
    root = Path(pp.__file__).parent
    bad = [
        (p.relative_to(root), line.strip())
        for p in root.rglob("*.py")
        for line in p.read_text().splitlines()
        if ("scipy" in line and "._" in line and ("import" in line or "scipy." in line))
        and "scipy" in line.split("._")[0]
    ]
    assert bad == []


_HASH_RUN = (
    "import hashlib, math, numpy as np\n"
    "from pidpbc_pin.simulation.dop853 import Dop853\n"
    "f = lambda t, y: np.array([y[1], -math.sin(y[0]) - 0.1 * y[1] + math.cos(1.3 * t),\n"
    "                           y[0] * y[1]])\n"
    "s = Dop853(f, 0.0, np.array([1.0, 0.0, 0.5]), 20.0, rtol=1e-9, atol=1e-11)\n"
    "h = hashlib.sha256()\n"
    "while s.status == 'running':\n"
    "    s.step(); h.update(s.y.tobytes())\n"
    "    h.update(s.dense_output()(0.5 * (s.t_old + s.t)).tobytes())\n"
    "print(h.hexdigest(), s.nfev)\n"
)


def test_the_same_run_gives_the_same_bits_in_another_process():
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    out = subprocess.run([sys.executable, "-c", _HASH_RUN], capture_output=True, text=True,
                         env=env, check=True)  # fmt: skip
    here: dict[str, object] = {}
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(_HASH_RUN, here)  # noqa: S102 - the same code in this process
    assert out.stdout.strip() == buf.getvalue().strip()
    assert hashlib.sha256(b"").hexdigest() not in out.stdout


# ------------------------------------------------------------------ closed loops of the engine
@pytest.fixture(scope="module")
def incline():
    return pp.load_model("cart_pendulum_incline")


def _closed_loops(robot):
    crane = pp.load_model("overhead_crane")
    paper = pp.PIDPBC(robot, PAPER_GAINS, np.zeros(2))
    with pytest.warns(pp.GainWarning, match=r"q\* is not stabilised"):
        singular = pp.PIDPBC(robot, PAPER_GAINS.replace(ke=16.0), np.zeros(2))
    with pytest.warns(pp.GainWarning, match=r"q\* is not stabilised"):
        runaway = pp.PIDPBC(robot, PAPER_GAINS.replace(ka=-50.0), np.zeros(2))
    return {
        "sec_6_2_setpoint_jump": (
            paper,
            Q0,
            {"setpoints": [(5.0, [-0.3])], "solver": pp.Solver(n_out=1001)},
        ),
        "crane": (pp.PIDPBC(crane, CRANE_GAINS, np.zeros(4)), np.array([0.3, -0.2, -0.5, 0.4]), {}),
        "lqr": (pp.LQR(robot, np.zeros(2)), np.array([0.2, -0.1]), {"t_final": 3.0}),
        "singular_gain_stop": (singular, Q0, {"t_final": 5.0}),
        "diverged_stop": (runaway, Q0, {"t_final": 20.0, "solver": pp.Solver(max_state_norm=1e3)}),
    }


STATUS = {"singular_gain_stop": "singular_gain", "diverged_stop": "diverged"}


@pytest.mark.parametrize(
    "case", ["sec_6_2_setpoint_jump", "crane", "lqr", "singular_gain_stop", "diverged_stop"]
)
def test_engine_runs_agree_with_scipys_dop853(case, incline, monkeypatch):
    """The same closed loop with scipy's public DOP853 in the engine: the same status, the
    samples to TOL_VS_SCIPY rtol of the state's scale, the stop times to 1e-6 s, and the
    evaluations within a few per cent."""
    ctrl, q0, kw = _closed_loops(incline)[case]
    kw = {"t_final": 10.0, "solver": pp.Solver(n_out=201, rtol=1e-9, atol=1e-11), **kw}
    ours = pp.simulate(ctrl, q0, **kw)
    monkeypatch.setattr(continuous, "solver_class", lambda method: si.DOP853)
    ref = pp.simulate(ctrl, q0, **kw)
    assert ours.status == ref.status == STATUS.get(case, "success"), (case, ours.message)
    assert abs(ours.t[-1] - ref.t[-1]) <= 1e-6, case
    assert abs(ours.nfev - ref.nfev) <= STEPS_VS_SCIPY * ref.nfev, (ours.nfev, ref.nfev)
    k = min(len(ours), len(ref)) - 1  # the samples before the last (a stop's own time)
    for name in ("q", "v", "xi"):
        a, b = getattr(ours, name)[:k], getattr(ref, name)[:k]
        if b.size == 0:  # the LQR has no controller state
            continue
        scale = max(1.0, float(np.abs(b).max()))
        assert np.abs(a - b).max() <= TOL_VS_SCIPY * 1e-9 * scale, (case, name)
