"""The recording of the states at the output times, checked against the step's interpolant
and against scipy's own sampling.

The continuous engine writes the state at each output time straight into the records, from
the 7th-order interpolant of the DOP853 step covering it (:meth:`Dop853.sample_later`: the
step's three extra evaluations at once, the rows of the steps held written in one pass at
the flush; :meth:`Dop853.sample_into` at once); the values must be those of
``dense_output()(t)`` to 1e-13, with the same three extra evaluations a step, on every way
out of a run, and a run's samples those of ``scipy.integrate.solve_ivp(..., t_eval=...)``
on the same vector field to the accuracy both integrators promise. :class:`Records` keeps
rows in arrays grown by doubling.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.integrate as si

import pidpbc_pin as pp
from pidpbc_pin.simulation import continuous
from pidpbc_pin.simulation.closed_loop import Records
from pidpbc_pin.simulation.dop853 import Dop853

PAPER_GAINS = pp.Gains(ke=5.0, ka=50.0, ku=-500.0, KP=1.0, KI=2.0, KD=0.1)
Q0 = np.array([math.radians(20.0), -0.6])
#: a sample against the interpolant evaluated at it: the same arithmetic, another pass
TOL_SAMPLE = 1e-13
#: the engine's samples against solve_ivp's (rtol 1e-9, atol 1e-11): two DOP853 codes whose
#: step sizes differ in the last bits (sums in another order) differ by their global errors
TOL_SCIPY = 1e-7


def _close(got, ref, tol=TOL_SAMPLE):
    np.testing.assert_allclose(got, ref, rtol=tol, atol=tol)


def _forced_pendulum(t, y):
    """A damped, forced pendulum with a passive third state (nonlinear, time-varying)."""
    return np.array([y[1], -math.sin(y[0]) - 0.1 * y[1] + math.cos(1.3 * t), y[0] * y[1]])


def _sample_grid(t0, t1, count, seed):
    """Increasing sample times inside (t0, t1]: random ones plus t1 itself."""
    rng = np.random.default_rng(seed)
    return np.unique(np.concatenate([rng.uniform(t0, t1, count), [t1]]))


@pytest.mark.parametrize(
    ("count", "kw"),
    [
        (400, {"rtol": 1e-9, "atol": 1e-11}),  # a few samples a step
        (5, {"rtol": 1e-9, "atol": 1e-11}),  # most steps hold none
        (3000, {"rtol": 1e-6, "atol": 1e-9, "max_step": 0.3}),  # tens of samples a step
    ],
)
def test_sample_into_is_the_dense_output(count, kw):
    """Two solvers in lockstep, one sampled by dense_output(), one by sample_into: the same
    rows, the same returned indices (searchsorted's), the same nfev and the same steps."""
    t_out = _sample_grid(0.0, 12.0, count, seed=count)
    a = Dop853(_forced_pendulum, 0.0, np.array([1.0, 0.0, 0.5]), 12.0, **kw)
    b = Dop853(_forced_pendulum, 0.0, np.array([1.0, 0.0, 0.5]), 12.0, **kw)
    ref = np.full((t_out.size, 3), np.nan)
    got = np.full((t_out.size, 3), np.nan)
    k = 0
    while a.status == "running":
        a.step()
        b.step()
        assert a.t == b.t and np.array_equal(a.y, b.y)
        k_end = int(np.searchsorted(t_out, a.t, side="right"))
        if k_end > k:
            ref[k:k_end] = a.dense_output()(t_out[k:k_end]).T
            assert b.sample_into(t_out, k, b.t, got) == k_end
        assert a.nfev == b.nfev
        k = k_end
    assert k == t_out.size and a.nfev == b.nfev
    _close(got, ref)


def test_sample_into_stops_at_t_hi_and_writes_nothing_else():
    """Only the rows with t_out[j] <= t_hi are written; the others stay untouched."""
    s = Dop853(_forced_pendulum, 0.0, np.array([1.0, 0.0, 0.5]), 5.0, rtol=1e-9, atol=1e-11)
    s.step()
    s.step()
    t_old, t_new = s.t_old, s.t
    t_out = np.array([0.0, *(t_old + np.array([0.2, 0.5, 0.9]) * (t_new - t_old)), t_new, 4.0])
    out = np.full((t_out.size, 3), -7.0)
    t_hi = float(t_out[3])
    assert s.sample_into(t_out, 1, t_hi, out) == 4
    _close(out[1:4], s.dense_output()(t_out[1:4]).T)
    assert np.all(out[[0, 4, 5]] == -7.0)


def _linear(n):
    """x' = A x + sin(t) with a fixed random stable A (n states): any size of the state."""
    rng = np.random.default_rng(n)
    A = rng.normal(size=(n, n)) - 2.0 * np.eye(n)
    return lambda t, y: A @ y + math.sin(t)


def _with_many(fun, sizes):
    """``fun`` with ``fun.many(ts, Y)``, the same function at the rows of Y (the sizes of
    the calls appended to ``sizes``)."""

    def f(t, y):
        return fun(t, y)

    def many(ts, Y):
        sizes.append(len(Y))
        return np.array([fun(float(t), y) for t, y in zip(ts, Y, strict=True)])

    f.many = many
    return f


@pytest.mark.parametrize("n", [1, 2, 12])
@pytest.mark.parametrize("together", [False, True])
def test_sample_later_writes_the_dense_output_at_the_flush(n, together, monkeypatch):
    """Steps held by sample_later beyond the buffer's capacity (flushed as it fills) and at
    the end: the rows of dense_output() (to 1e-13), the same nfev as a lockstep solver
    sampled by dense_output(), nothing written for a step without samples; with a field
    that has ``many``, the extra stages of the steps held made together at each flush."""
    monkeypatch.setattr(Dop853, "CAPACITY", 16)  # several flushes on the way
    sizes: list[int] = []
    fun = _with_many(_linear(n), sizes) if together else _linear(n)
    kw = {"rtol": 1e-9, "atol": 1e-11}
    y0 = np.linspace(1.0, -1.0, n)
    a = Dop853(_linear(n), 0.0, y0, 30.0, **kw)
    b = Dop853(fun, 0.0, y0, 30.0, **kw)
    t_out = _sample_grid(0.0, 30.0, 900, seed=n)
    ref = np.full((t_out.size, n), np.nan)
    got = np.full((t_out.size, n), np.nan)
    k = steps = steps_held = 0
    while a.status == "running":
        a.step()
        b.step()
        k_end = int(np.searchsorted(t_out, a.t, side="right"))
        if k_end > k:
            ref[k:k_end] = a.dense_output()(t_out[k:k_end]).T
            steps_held += 1
        assert b.sample_later(t_out, k, b.t, got) == k_end
        assert a.nfev == b.nfev and a.t == b.t
        k, steps = k_end, steps + 1
    assert steps_held > 2 * b.CAPACITY  # several flushes on the way
    assert k == t_out.size
    assert np.isnan(got[-1]).all()  # the last steps wait for the flush
    b.flush_samples()
    _close(got, ref)
    if together:  # three stages a flush, each over the steps held (16, the rest at the end)
        assert len(sizes) % 3 == 0 and sizes[:3] == [16, 16, 16], sizes
        assert sum(sizes) == 3 * steps_held, (sum(sizes), steps_held)
    else:
        assert not sizes


def test_sample_later_into_other_arrays_flushes_the_steps_held():
    """A sample into another output array writes the rows held for the first one before."""
    kw = {"rtol": 1e-9, "atol": 1e-11}
    s = Dop853(_forced_pendulum, 0.0, np.array([1.0, 0.0, 0.5]), 5.0, **kw)
    ref = Dop853(_forced_pendulum, 0.0, np.array([1.0, 0.0, 0.5]), 5.0, **kw)
    s.step()
    ref.step()
    first = np.array([0.5 * (s.t_old + s.t), s.t])
    expected1 = ref.dense_output()(first).T  # the first step's interpolant
    out1 = np.full((2, 3), np.nan)
    assert s.sample_later(first, 0, s.t, out1) == 2
    assert np.isnan(out1).all()  # held
    s.step()
    ref.step()
    second = np.array([s.t])
    out2 = np.full((1, 3), np.nan)
    assert s.sample_later(second, 0, s.t, out2) == 1
    _close(out1, expected1)  # written before the new destination
    assert np.isnan(out2).all()
    s.flush_samples()
    _close(out2[0], ref.dense_output()(s.t))


def test_a_step_without_samples_makes_no_evaluations():
    """No sample time in the step: nothing written, no extra stages (nfev unchanged)."""
    s = Dop853(_forced_pendulum, 0.0, np.array([1.0, 0.0, 0.5]), 5.0, rtol=1e-9, atol=1e-11)
    s.step()
    t_out = np.array([s.t + 1.0, s.t + 2.0])  # after the step
    out = np.full((2, 3), -7.0)
    nfev = s.nfev
    assert s.sample_later(t_out, 0, s.t, out) == 0
    assert s.sample_into(t_out, 0, s.t, out) == 0
    s.flush_samples()
    assert s.nfev == nfev and np.all(out == -7.0)


# ------------------------------------------------------------------ the engine's records
@pytest.fixture(scope="module")
def incline():
    return pp.load_model("cart_pendulum_incline")


def _captured_segments(monkeypatch, ctrl, with_reference=True, **kw):
    """Run simulate and keep, segment by segment, what integrate received and wrote, and the
    samples of solve_ivp(DOP853, t_eval) on the same vector field from the same state, taken
    just before (the vector field reads the controller of the segment in force)."""
    seen = []
    original = continuous.integrate

    def spy(fun, t0, x0, t1, t_out, out, events, opts, first_step, *rest):
        ref = None
        if with_reference:
            ref = si.solve_ivp(
                fun,
                (t0, t1),
                np.array(x0),
                method="DOP853",
                t_eval=t_out,
                rtol=opts.rtol,
                atol=opts.atol,
                max_step=opts.max_step,
                first_step=None if first_step is None else min(first_step, t1 - t0),
            )  # the step size of the previous segment carried over, as integrate does
        res = original(fun, t0, x0, t1, t_out, out, events, opts, first_step, *rest)
        seen.append((t0, t1, t_out.copy(), out[: res[4]].copy(), ref))
        return res

    monkeypatch.setattr(continuous, "integrate", spy)
    tr = pp.simulate(ctrl, Q0, **kw)
    return tr, seen


@pytest.mark.parametrize("n_out", [1001, 20001])
def test_engine_samples_are_solve_ivps_t_eval_samples(incline, monkeypatch, n_out):
    """Each segment's samples equal solve_ivp(DOP853, t_eval) on the same vector field from
    the same state, to :data:`TOL_SCIPY`: scipy's own driver choosing the samples of each
    step."""
    ctrl = pp.PIDPBC(incline, PAPER_GAINS, np.zeros(2))
    tr, seen = _captured_segments(
        monkeypatch,
        ctrl,
        t_final=10.0,
        setpoints=[(5.0, [-0.3])],
        solver=pp.Solver(n_out=n_out, rtol=1e-9, atol=1e-11),
    )
    assert tr.success and len(seen) == 2
    n = incline.n
    for t0, t1, t_out, rows, ref in seen:
        assert ref.status == 0 and rows.shape == (t_out.size, 2 * n + incline.m)
        _close(rows, ref.y.T, TOL_SCIPY)
        inside = np.flatnonzero((tr.t > t0) & (tr.t < t1))
        np.testing.assert_array_equal(tr.t[inside], t_out)
        np.testing.assert_array_equal(tr.q[inside], rows[:, :n])
        np.testing.assert_array_equal(tr.v[inside], rows[:, n : 2 * n])
        np.testing.assert_array_equal(tr.xi[inside], rows[:, 2 * n :])


def test_a_stopped_run_keeps_the_samples_up_to_the_stop(incline, monkeypatch):
    """A stop event inside a step: the samples before it are kept (from the step's
    interpolant), none after it, and the last sample is the stop itself."""
    # k_a = -50 spins the pendulum up
    with pytest.warns(pp.GainWarning, match=r"q\* is not stabilised"):
        ctrl = pp.PIDPBC(incline, PAPER_GAINS.replace(ka=-50.0), np.zeros(2))
    tr, seen = _captured_segments(
        monkeypatch, ctrl, False, t_final=20.0, solver=pp.Solver(n_out=4001, max_state_norm=1e3)
    )
    assert tr.status == "diverged", tr.message
    ((t0, t1, t_out, rows, ref),) = seen
    t_stop = tr.t[-1]
    kept = t_out[t_out <= t_stop]
    assert 0 < kept.size < t_out.size and rows.shape[0] == kept.size
    np.testing.assert_array_equal(tr.t[1:-1], kept[kept < t_stop])
    assert np.abs(tr.q[-1]).max() == pytest.approx(1e3, rel=1e-9) or np.abs(tr.v[-1]).max() == (
        pytest.approx(1e3, rel=1e-9)
    )


def test_a_run_out_of_steps_keeps_the_samples_of_its_held_steps(incline):
    """The step budget ends the run between two flushes: the samples of the steps held
    until then are written, the same as those of the run that goes on."""
    ctrl = pp.PIDPBC(incline, PAPER_GAINS, np.zeros(2))
    solver = pp.Solver(n_out=4001, rtol=1e-9, atol=1e-11)
    full = pp.simulate(ctrl, Q0, t_final=10.0, solver=solver)
    # more steps than one buffer holds
    short = pp.simulate(ctrl, Q0, t_final=10.0, solver=dataclasses.replace(solver, max_steps=70))
    assert full.success and short.status == "integration_failed", short.message
    inner = slice(1, len(short) - 1)  # the samples strictly inside, before the last one
    assert len(short) > 100
    np.testing.assert_array_equal(short.t[inner], full.t[inner])
    np.testing.assert_array_equal(short.q[inner], full.q[inner])
    np.testing.assert_array_equal(short.v[inner], full.v[inner])
    np.testing.assert_array_equal(short.xi[inner], full.xi[inner])


def test_records_grow_and_keep_their_rows_in_order():
    """append / reserve + commit: every row kept, in order."""
    r = Records(dim=3, k=2, m=1, sampled=False)
    rng = np.random.default_rng(0)
    states, times = [], []
    for j in range(6):
        x = rng.normal(size=5)  # longer than dim: the first 3 entries are kept
        r.append(0.1 * j, x, seg=0)
        states.append(x[:3])
        times.append(0.1 * j)
    rows = r.reserve(9)
    block = rng.normal(size=(9, 3))
    rows[:] = block
    ts = 1.0 + 0.01 * np.arange(7)
    r.commit(ts, seg=1)  # 7 of the 9 rows reserved were filled
    states.extend(block[:7])
    times.extend(ts)
    r.append(2.0, np.arange(3.0), seg=1)
    states.append(np.arange(3.0))
    times.append(2.0)
    t, X, seg, xi, tau = r.arrays()
    assert r.size == 14 and r.t == times
    np.testing.assert_array_equal(t, times)
    np.testing.assert_array_equal(X, np.array(states))
    np.testing.assert_array_equal(seg, [0] * 6 + [1] * 8)
    assert xi.shape == (14, 0) and tau.shape == (14, 0)


def test_records_of_sampled_data_keep_the_held_state_and_torque():
    r = Records(dim=4, k=2, m=1, sampled=True)
    assert r.t == [] and r.size == 0
    for j in range(5):
        r.append(float(j), np.full(4, j), seg=j // 3, held=np.array([j, -j, 2 * j]))
    t, X, seg, xi, tau = r.arrays()
    np.testing.assert_array_equal(t, np.arange(5.0))
    np.testing.assert_array_equal(X[:, 0], np.arange(5.0))
    np.testing.assert_array_equal(xi, np.stack([np.arange(5), -np.arange(5)], axis=1))
    np.testing.assert_array_equal(tau[:, 0], 2 * np.arange(5))
    np.testing.assert_array_equal(seg, [0, 0, 0, 1, 1])
