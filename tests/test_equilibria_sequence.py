"""An EquilibriumTable is a collections.abc.Sequence of its entries; find_actuations and
tune_gains name a bad max_actuated or det_margin through the shared validators."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

import pidpbc_pin as pp


def test_equilibrium_table_is_a_sequence_of_its_entries():
    table = pp.equilibria(pp.load_model("inertia_wheel_pendulum"))
    assert isinstance(table, Sequence) and len(table) == 2
    assert list(table) == list(table.entries)
    assert list(reversed(table)) == list(table.entries[::-1])
    assert table.index(table[1]) == 1 and table[0] in table and table.count(table[0]) == 1
    assert table[:1] == table.entries[:1]


@pytest.mark.parametrize("value", [1.5, "1", True])
def test_max_actuated_must_be_an_integer(value):
    with pytest.raises(pp.ConfigurationError, match="max_actuated must be an integer, got"):
        pp.find_actuations("cart_pole", max_actuated=value, samples=8)


@pytest.mark.parametrize("value", [0.0, 1.0, -0.5, "0.1", True])
def test_det_margin_outside_0_1_is_refused_before_any_search(incline, value):
    with pytest.raises(pp.ConfigurationError, match="det_margin must be a relative tolerance"):
        pp.tune_gains(incline, np.zeros(2), det_margin=value)
