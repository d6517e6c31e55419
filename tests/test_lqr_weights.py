"""LQR weights: Bryson's rule refuses what is not a positive number per coordinate with a
ConfigurationError naming the argument (text too, which NumPy cannot convert)."""

from __future__ import annotations

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin.analysis.lqr import bryson_weights


@pytest.mark.parametrize("bad", ["abc", None, [[1.0, 2.0], [3.0, 4.0]], [1.0, [2.0]], -1.0])
@pytest.mark.parametrize("which", ["q_max", "v_max", "tau_max"])
def test_bryson_weights_name_the_bad_argument(bad, which):
    robot = pp.load_model("cart_pole")
    args = {"q_max": 0.5, "v_max": 1.0, "tau_max": 2.0, which: bad}
    with pytest.raises(pp.ConfigurationError, match=which):
        bryson_weights(robot, **args)


def test_bryson_weights_are_the_inverse_squares():
    robot = pp.load_model("cart_pole")
    Q, R = bryson_weights(robot, [0.5, 2.0], 1.0, 4.0)
    np.testing.assert_array_equal(np.diag(Q), [4.0, 0.25, 1.0, 1.0])
    np.testing.assert_array_equal(R, [[1.0 / 16.0]])
    assert np.count_nonzero(Q - np.diag(np.diag(Q))) == 0
