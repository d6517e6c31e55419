"""Seeds as SPEC 7 asks: every ``seed=`` takes an int, a ``numpy.random.Generator`` or a
``numpy.random.SeedSequence``, with one documented rule (``pidpbc_pin.validation.seed``):

* an int is itself, and ``SeedSequence(k)`` (no spawn key) is the int k;
* a spawned ``SeedSequence`` is a pure function of the sequence (same sequence, same result);
* a ``Generator`` is drawn from once per call: a fresh ``default_rng(k)`` gives the same
  result every time, the same generator object twice gives two results;
* results record the int used, which replays them and serialises as JSON.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import validation
from pidpbc_pin.errors import ConfigurationError

DOMAIN = {"pendulum": (-0.5, 0.5), "cart": (-1.0, 1.0)}
#: A sampled-data run with sensor noise: what ``seed`` drives in ``simulate``.
NOISY = {
    "t_final": 0.3,
    "solver": pp.Solver(n_out=7),
    "feedback": pp.Feedback(control_period=0.01, measurement_noise=1e-3),
}


@pytest.fixture(scope="module")
def robot():
    return pp.load_model("cart_pendulum_incline")


@pytest.fixture(scope="module")
def ctrl(robot):
    return pp.PIDPBC(robot, pp.SEC_6_2.gains, [0.0, 0.0], cancel_potential=False)


# ---------------------------------------------------------------------------- the rule
def test_an_int_is_itself_and_a_plain_seed_sequence_is_its_entropy():
    assert validation.seed(5) == 5 and validation.seed(np.int64(5)) == 5
    assert validation.seed(np.random.SeedSequence(5)) == 5
    # default_rng(5) builds exactly that SeedSequence: the same stream
    a = np.random.default_rng(validation.seed(np.random.SeedSequence(5))).random(3)
    assert np.array_equal(a, np.random.default_rng(np.random.SeedSequence(5)).random(3))


def test_a_spawned_seed_sequence_is_a_pure_function_of_the_sequence():
    children = np.random.SeedSequence(5).spawn(3)
    seeds = [validation.seed(c) for c in children]
    assert len(set(seeds)) == 3 and 5 not in seeds
    again = [validation.seed(c) for c in np.random.SeedSequence(5).spawn(3)]
    assert seeds == again
    assert validation.seed(children[0]) == seeds[0]  # not changed by being read
    assert all(0 <= s < validation.SEED_BOUND for s in seeds)


def test_a_generator_is_drawn_from_once_per_call():
    g = np.random.default_rng(0)
    first, second = validation.seed(g), validation.seed(g)
    assert first != second
    assert validation.seed(np.random.default_rng(0)) == first
    assert first == int(np.random.default_rng(0).integers(0, validation.SEED_BOUND))


def test_none_is_a_fresh_seed_that_legacy_consumers_take():
    s = validation.seed(None)
    assert isinstance(s, int) and 0 <= s < validation.SEED_BOUND
    np.random.RandomState(s)  # SciPy's seed= path; refuses 2**32 and beyond


@pytest.mark.parametrize(
    "bad", [-1, 1.5, "0", True, np.random.RandomState(0), np.random.PCG64(0)], ids=repr
)
def test_anything_else_is_refused_by_name(bad):
    with pytest.raises(ConfigurationError, match=r"seed must be an integer >= 0, a numpy\.random"):
        validation.seed(bad)


# ---------------------------------------------------------------------------- checker
def test_check_assumptions_takes_a_generator_and_a_seed_sequence(robot):
    by_int = pp.check_assumptions(robot, samples=16, seed=7)
    by_sequence = pp.check_assumptions(robot, samples=16, seed=np.random.SeedSequence(7))
    assert by_sequence.seed == 7
    assert np.array_equal(by_sequence["A2"].worst_q, by_int["A2"].worst_q)

    g = np.random.default_rng(1)
    a = pp.check_assumptions(robot, samples=16, seed=g)
    b = pp.check_assumptions(robot, samples=16, seed=g)  # the same object: advanced
    fresh = pp.check_assumptions(robot, samples=16, seed=np.random.default_rng(1))
    assert a.seed != b.seed and fresh.seed == a.seed
    assert np.array_equal(fresh["A2"].worst_q, a["A2"].worst_q)
    replay = pp.check_assumptions(robot, samples=16, seed=a.seed)  # the recorded int
    assert np.array_equal(replay["A2"].worst_q, a["A2"].worst_q)
    assert json.loads(json.dumps(a.to_dict()))["seed"] == a.seed


def test_check_gains_takes_a_generator(ctrl):
    a = ctrl.check_gains(samples=16, domain=DOMAIN, seed=np.random.default_rng(4))
    b = ctrl.check_gains(samples=16, domain=DOMAIN, seed=a.seed)
    assert a.seed == b.seed and a.summary() == b.summary()


# ---------------------------------------------------------------------------- analysis
def test_tune_gains_takes_a_generator_and_records_the_int(robot):
    kw = dict(domain=DOMAIN, samples=32, maxiter=2, popsize=4, region_samples=64)
    a = pp.tune_gains(robot, [0.0, 0.0], seed=np.random.default_rng(1), **kw)
    b = pp.tune_gains(robot, [0.0, 0.0], seed=np.random.default_rng(1), **kw)
    assert a.seed == b.seed and a.gains == b.gains
    replay = pp.tune_gains(robot, [0.0, 0.0], seed=a.seed, **kw)
    assert replay.gains == a.gains
    assert json.loads(json.dumps(a.to_dict()))["seed"] == a.seed


def test_region_of_attraction_takes_a_seed_sequence_and_a_generator(ctrl):
    child = np.random.SeedSequence(3).spawn(1)[0]
    a = pp.region_of_attraction(ctrl, DOMAIN, samples=128, seed=child)
    b = pp.region_of_attraction(ctrl, DOMAIN, samples=128, seed=child)
    assert a.seed == b.seed == validation.seed(child) and a.level == b.level
    c = pp.region_of_attraction(ctrl, DOMAIN, samples=128, seed=np.random.default_rng(2))
    d = pp.region_of_attraction(ctrl, DOMAIN, samples=128, seed=c.seed)
    assert c.level == d.level and c.fraction == d.fraction
    assert json.loads(json.dumps(c.to_dict()))["seed"] == c.seed
    q, v = c.sample(4, seed=np.random.default_rng(5))
    q2, v2 = c.sample(4, seed=np.random.default_rng(5))
    assert np.array_equal(q, q2) and np.array_equal(v, v2)


# ---------------------------------------------------------------------------- runs
def test_simulate_noise_takes_a_generator_drawn_once(ctrl):
    q0 = [0.2, -0.3]
    a = pp.simulate(ctrl, q0, seed=np.random.default_rng(3), **NOISY)
    b = pp.simulate(ctrl, q0, seed=np.random.default_rng(3), **NOISY)
    drawn = int(np.random.default_rng(3).integers(0, validation.SEED_BOUND))
    c = pp.simulate(ctrl, q0, seed=drawn, **NOISY)
    other = pp.simulate(ctrl, q0, seed=np.random.default_rng(4), **NOISY)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.q, c.q)
    assert not np.array_equal(a.q, other.q)  # the noise is seeded: another seed, another run
    seq = pp.simulate(ctrl, q0, seed=np.random.SeedSequence(drawn), **NOISY)
    assert np.array_equal(seq.q, a.q)


def test_simulate_many_takes_one_generator_or_one_per_run(ctrl):
    q0s = [[0.2, -0.3], [0.1, 0.2], [-0.1, 0.0]]
    common = dict(n_jobs=1, **NOISY)
    a = pp.simulate_many(ctrl, q0s, seeds=np.random.default_rng(8), **common)
    b = pp.simulate_many(ctrl, q0s, seeds=np.random.default_rng(8), **common)
    drawn = int(np.random.default_rng(8).integers(0, validation.SEED_BOUND))
    c = pp.simulate_many(ctrl, q0s, seeds=drawn, **common)
    assert np.array_equal(a.final_error, b.final_error)
    assert np.array_equal(a.final_error, c.final_error)
    # one generator named by every run: drawn from once per run, in input order
    g = np.random.default_rng(9)
    per_run = pp.simulate_many(ctrl, [q0s[0]] * 3, seeds=[g, g, g], **common)
    assert len({tuple(row) for row in per_run.final_error}) == 3
    g = np.random.default_rng(9)
    direct = [pp.simulate(ctrl, q0s[0], seed=g, **NOISY) for _ in range(3)]
    for i, traj in enumerate(direct):
        assert np.array_equal(per_run.final_error[i], traj.q[-1] - ctrl.q_star)
    # a seed common to all runs, as a Generator: drawn once for the batch
    same = pp.simulate_many(ctrl, [q0s[0]] * 2, seed=np.random.default_rng(10), **common)
    assert np.array_equal(same.final_error[0], same.final_error[1])
    with pytest.raises(ConfigurationError, match="the seed of run 1 must be an integer >= 0"):
        pp.simulate_many(ctrl, q0s[:2], seeds=[1, -1], **common)


def test_basin_map_passes_a_generator_seed_to_every_run(ctrl):
    grid = {"pendulum": [0.1, 0.2]}
    a = pp.basin_map(ctrl, grid, 0.3, n_jobs=1, seed=np.random.default_rng(6), **_noise())
    b = pp.basin_map(ctrl, grid, 0.3, n_jobs=1, seed=np.random.default_rng(6), **_noise())
    c = pp.basin_map(ctrl, grid, 0.3, n_jobs=1, seed=np.random.default_rng(7), **_noise())
    assert np.array_equal(a.error, b.error)
    assert not np.array_equal(a.error, c.error)  # the seed reaches the runs' noise


def _noise() -> dict:
    return {"feedback": pp.Feedback(control_period=0.01, measurement_noise=1e-3)}


def test_scenarios_store_the_int_a_generator_stands_for():
    sc = pp.Scenarios(q0=[0.1, 0.0], seed=np.random.default_rng(11))
    assert type(sc.seed) is int
    assert sc.seed == int(np.random.default_rng(11).integers(0, validation.SEED_BOUND))
    assert pp.Scenarios(q0=[0.1, 0.0], seed=np.random.SeedSequence(4)).seed == 4
