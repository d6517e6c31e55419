"""K(q_u) over a stack of configurations (:func:`pidpbc_pin.law.gain_many`, the sample banks
of the region and the tuner) against the closed form of eq. (15) [bark0] written with the
block inverse of M (``tests/law_oracle.py``), on every bundled model.

Tolerance: ``|a - b|_inf <= RTOL * max(|b|_inf, 1)``; both are backward-stable solves of
systems with condition numbers below 1e3 on these samples (measured: below 2e-15).
"""

from __future__ import annotations

import types

import law_oracle as oracle
import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import law, models
from pidpbc_pin.analysis.region import _Bank

RTOL = 1e-12
BUNDLED = sorted(models.MODELS)


def _close(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.abs(a - b).max(initial=0.0)) <= RTOL * max(float(np.abs(b).max()), 1.0)


@pytest.mark.parametrize("name", BUNDLED)
def test_bank_gain_is_the_closed_form_of_eq_bark0(name):
    robot = pp.load_model(name)
    rng = np.random.default_rng(7)
    qs = rng.uniform(-1.0, 1.0, (12, robot.n))
    bank = _Bank(robot, qs)
    for ke, ka, ku in ((1.0, 1.0, -10.0), (0.7, -1.3, 4.0)):
        B = rng.normal(0.0, 0.5, (robot.m, robot.m))
        KD = B @ B.T
        K, det = bank.gain(pp.Gains(ke=ke, ka=ka, ku=ku, KD=KD), KD)
        assert K.shape == (12, robot.m, robot.m) and det.shape == (12,)
        for k, q in enumerate(qs):
            want = oracle.gain_closed_form(robot, ke, ka, ku, KD, q)
            assert _close(K[k], want), (name, k, K[k] - want)
            assert _close(det[k], np.linalg.det(want)), (name, k, det[k])


def test_gain_many_names_a_singular_gain_by_a_zero_determinant():
    """k_e = 0 and K_D = 0: K = 0, det K = 0 exactly (the pivot is 0)."""
    robot = pp.load_model("cart_pole")
    bank = _Bank(robot, np.zeros((3, robot.n)))
    g = types.SimpleNamespace(ke=0.0, ka=1.0, ku=2.0)  # not valid Gains: k_e must be nonzero
    K, det = bank.gain(g, np.zeros((robot.m, robot.m)))
    assert np.all(K == 0.0) and np.all(det == 0.0)


def test_gain_many_on_an_empty_stack():
    robot = pp.load_model("overhead_crane")
    law.load()
    K, det = _Bank(robot, np.zeros((0, robot.n))).gain(
        pp.Gains(ke=1.0, ka=1.0, ku=2.0), np.eye(robot.m)
    )
    assert K.shape == (0, robot.m, robot.m) and det.shape == (0,)
