"""The tables the simulation options and results are read from.

``simulate_many`` accepts exactly the keywords of ``simulate`` (a table beside the groups,
not a look at its signature); the groups hold each field in the form the run computes with,
checked once when the group is made; the settling bands are checked by one function for
``Trajectory.settling_time`` and ``simulate_many(settling=)``; every signal of a
trajectory's tables has its dimensions in one table; ``Trajectory.sample`` holds the set
point in force, right-continuous at a change.
"""

from __future__ import annotations

import inspect

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin.errors import ConfigurationError
from pidpbc_pin.simulation.options import DEPRECATED, KEYWORDS
from pidpbc_pin.simulation.trajectory import TABLE_DIMS

T_FINAL = 1.0


@pytest.fixture(scope="module")
def run(paper: pp.PIDPBC) -> pp.Trajectory:
    """A short run with a set-point change of the cart at t = 0.5 s (q_star jumps)."""
    return pp.simulate(
        paper,
        [0.1, -0.2],
        t_final=T_FINAL,
        setpoints=[(0.5, [0.2])],
        solver=pp.Solver(n_out=11),
    )


def test_simulate_takes_exactly_the_keywords_of_the_table():
    params = inspect.signature(pp.simulate).parameters
    named = [p for p in params if params[p].kind is inspect.Parameter.KEYWORD_ONLY]
    after_v0 = [p for p in params if p not in ("ctrl", "q0", "v0", *named, "deprecated")]
    assert set(KEYWORDS) == {*after_v0, *named}
    assert not set(KEYWORDS) & set(DEPRECATED)


def test_groups_hold_their_fields_as_the_run_uses_them():
    solver = pp.Solver(rtol=1, max_steps=1e6, n_out=5.0, max_step=2)
    assert type(solver.rtol) is float and solver.rtol == 1.0
    assert type(solver.max_steps) is int and solver.max_steps == 1_000_000
    assert type(solver.n_out) is int and solver.n_out == 5
    assert type(solver.max_step) is float
    assert solver == pp.Solver(rtol=1.0, max_steps=1_000_000, n_out=5, max_step=2.0)
    feedback = pp.Feedback(control_period=1)
    assert type(feedback.control_period) is float and feedback.control_period == 1.0
    assert pp.Physics(damping=np.bool_(False)).damping is False


def test_a_period_of_zero_is_refused_not_taken_for_none(paper):
    with pytest.raises(ConfigurationError, match=r"control_period must be in \(0, t_final"):
        pp.simulate(paper, [0.1, -0.2], t_final=T_FINAL, feedback=pp.Feedback(control_period=0))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"band": -1.0}, "band must be finite and > 0, got -1.0"),
        ({"band": "wide"}, "band must be finite and > 0, got 'wide'"),
        ({"reference": "final"}, "reference must be 'initial' or 'peak', got 'final'"),
        ({"absolute": [0.1, 0.0]}, "absolute band must be finite and > 0, got [0.1, 0.0]"),
    ],
)
def test_settling_bands_are_checked_alike_by_trajectory_and_batch(run, paper, kwargs, message):
    with pytest.raises(ConfigurationError) as one:
        run.settling_time(**kwargs)
    assert str(one.value) == message
    with pytest.raises(ConfigurationError) as many:
        pp.simulate_many(paper, [0.1, -0.2], t_final=T_FINAL, n_jobs=1, settling=kwargs)
    assert str(many.value) == "settling " + message


def test_an_absolute_band_needs_no_relative_one(run):
    assert run.settling_time(band=-1.0, absolute=0.05) == run.settling_time(absolute=0.05)


def test_every_table_signal_has_its_dimensions(run):
    df, ds = run.to_pandas("all"), run.to_xarray("all")
    m = run.tau.shape[1]
    for key in run.TABLE_SIGNALS:
        value = getattr(run, key)
        if value is None:
            continue
        dims = TABLE_DIMS.get(key, ("actuated",))
        assert ds[key].dims == ("t", *dims), key
        assert np.shape(value)[1:] == tuple(ds.sizes[d] for d in dims), key
    k = run.K.shape[1]
    assert [c for c in df.columns if c.startswith("K[")] == [
        f"K[{i},{j}]" for i in range(k) for j in range(k)
    ]
    assert [c for c in df.columns if c.startswith("xi[")] == [
        f"xi[{i}]" for i in range(run.xi.shape[1])
    ]
    assert [c for c in df.columns if c.startswith("tau[")] == [
        f"tau[{c}]" for c in run.coordinate_names[-m:]
    ]


def test_sample_holds_the_set_point_in_force(run):
    before, after = run.segments()
    ts = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    got = run.sample(ts).q_star
    np.testing.assert_array_equal(got[:2], np.repeat(before.q_star[:1], 2, axis=0))
    np.testing.assert_array_equal(got[2:], np.repeat(after.q_star[:1], 3, axis=0))
    assert not np.array_equal(before.q_star[0], after.q_star[0])


@pytest.mark.parametrize("noise", [("a", 0.1), (np.ones(3), 0.1), "abc", [0.1, 0.2, 0.3]])
def test_bad_measurement_noise_is_refused_by_name(paper, noise):
    feedback = pp.Feedback(control_period=0.01, measurement_noise=noise)
    with pytest.raises(ConfigurationError, match=r"measurement_noise must be a std >= 0, a \(4,\)"):
        pp.simulate(paper, [0.1, -0.2], t_final=T_FINAL, feedback=feedback, seed=0)


def test_a_coordinate_is_a_name_or_an_index_in_range(run):
    assert run.settling_time(coordinates="cart") == run.settling_time(coordinates=-1)
    for bad in ("x", 2, -3):
        with pytest.raises(ConfigurationError, match=rf"unknown coordinate {bad!r}; .*\[-2, 2\)"):
            run.settling_time(coordinates=bad)
