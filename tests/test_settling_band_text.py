"""A settling band that is not numbers is refused by name, as a band <= 0 is.

``Trajectory.settling_time(absolute=...)`` and ``simulate_many(settling=...)`` share
:func:`~pidpbc_pin.simulation.trajectory.check_settling`: text (or a list holding text)
gives the ConfigurationError of any other bad band, not NumPy's ValueError.
"""

from __future__ import annotations

import pytest

from pidpbc_pin.errors import ConfigurationError
from pidpbc_pin.simulation.trajectory import check_settling


@pytest.mark.parametrize("absolute", ["x", [0.1, "a"], {"q": 0.1}])
def test_an_absolute_band_of_text_is_refused_by_name(absolute):
    with pytest.raises(ConfigurationError) as err:
        check_settling(0.02, absolute, "initial", "settling ")
    assert str(err.value) == f"settling absolute band must be finite and > 0, got {absolute!r}"


def test_numbers_still_pass():
    check_settling(0.02, [0.1, 0.2], "initial")
    check_settling(0.02, None, "peak")
