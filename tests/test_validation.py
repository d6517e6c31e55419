"""The shared argument checks of ``pidpbc_pin.validation``: one check of a positive number for
every module (the stepper's ``dt``, the filter constants, ``basin_map``'s ``t_final`` and
``tolerance``, ``nominal_run``'s ``t_final``), its boundary and its messages."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import validation
from pidpbc_pin.errors import ConfigurationError, GainError


@pytest.mark.parametrize(
    "value", [5e-324, 1e-300, 1, 2.5, np.float32(0.1), np.int64(3), 1.7e308, 10**300]
)
def test_positive_accepts_finite_positive_reals(value):
    got = validation.positive("x", value)
    assert type(got) is float and got == float(value) and got > 0


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (0.0, r"x must be finite and > 0 \[s\], got 0\.0"),
        (-0.0, r"x must be finite and > 0 \[s\], got -0\.0"),
        (-5e-324, r"x must be finite and > 0 \[s\], got -5e-324"),
        (math.inf, r"x must be finite and > 0 \[s\], got inf"),
        (math.nan, r"x must be finite and > 0 \[s\], got nan"),
        (True, r"x must be a number > 0 \[s\], got bool True"),
        (np.bool_(True), r"x must be a number > 0 \[s\], got bool (np\.)?True"),
        ("1.0", r"x must be a number > 0 \[s\], got str '1\.0'"),
        (None, r"x must be a number > 0 \[s\], got NoneType None"),
        (1j, r"x must be a number > 0 \[s\], got complex 1j"),
        ([1.0], r"x must be a number > 0 \[s\], got list \[1\.0\]"),
        (10**400, r"x = 1000000000.* overflows a float64"),
    ],
)
def test_positive_refuses_the_rest_naming_argument_value_and_unit(value, message):
    with pytest.raises(ConfigurationError, match=message):
        validation.positive("x", value, unit="[s]")


def test_positive_raises_the_error_class_asked_for_and_names_no_unit_without_one():
    with pytest.raises(GainError, match=r"^a must be finite and > 0, got -1$"):
        validation.positive("a", -1, GainError)
    with pytest.raises(GainError, match=r"^a must be a number > 0, got str 'b'$"):
        validation.positive("a", "b", GainError)


@pytest.fixture(scope="module")
def paper():
    return pp.SEC_6_2.controller()


def test_the_modules_give_the_one_message(paper):
    grid = {"pendulum": [0.0]}
    with pytest.raises(ConfigurationError, match=r"^t_final must be finite and > 0 \[s\], got 0$"):
        pp.basin_map(paper, grid, 0)
    with pytest.raises(
        ConfigurationError, match=r"^tolerance must be a number > 0 \[rad\]/\[m\], got str"
    ):
        pp.basin_map(paper, grid, 1.0, tolerance="small")
    with pytest.raises(ConfigurationError, match=r"^t_final must be finite and > 0 \[s\], got -1"):
        pp.nominal_run(paper, t_final=-1.0)
    with pytest.raises(ConfigurationError, match=r"^dt must be finite and > 0 \[s\], got 0\.0"):
        paper.discrete(0.0)
    with pytest.raises(GainError, match=r"^derivative_filter b must be finite and > 0, got inf"):
        pp.PIDPBC(paper.robot, paper.gains, paper.q_star, derivative_filter=(1.0, math.inf))
