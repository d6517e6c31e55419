"""tune_gains' options: lemma1 as NumPy's bool means what Python's does, the sign patterns
it asks for, and gains_text on a scalar multiple of the identity."""

from __future__ import annotations

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin.analysis.tuning import _patterns, gains_text


@pytest.mark.parametrize("required", [True, np.True_])
def test_lemma1_required_at_a_maximum_of_vu_is_refused(incline, required):
    """The upright pendulum on the incline (a maximum of V_u): Lemma 1 cannot hold with A7,
    and NumPy's True asks for it as Python's does (refused before any search)."""
    with pytest.raises(pp.GainError, match="Lemma 1's sign condition and A7 cannot both"):
        pp.tune_gains(incline, np.zeros(2), domain={"pendulum": (-0.3, 0.9)}, lemma1=required)


@pytest.mark.parametrize("flag", [False, np.False_])
def test_lemma1_false_searches_both_signs_of_ka_at_a_minimum(flag):
    patterns, holds, notes = _patterns(1.0, flag)
    assert patterns == [(1.0, 1.0), (-1.0, 1.0)] and holds is False and notes == []


@pytest.mark.parametrize("flag", ["auto", True, np.True_])
def test_lemma1_auto_or_true_keeps_its_signs_at_a_minimum(flag):
    assert _patterns(1.0, flag) == ([(1.0, 1.0)], True, [])


@pytest.mark.parametrize("flag", ["auto", False, np.False_])
def test_at_a_maximum_lemma1_is_given_up_with_a_note(flag):
    patterns, holds, notes = _patterns(-1.0, flag)
    assert patterns == [(1.0, -1.0), (-1.0, -1.0)] and holds is False
    assert len(notes) == 1 and "remark R2" in notes[0]


def test_gains_text_of_identity_multiples_and_refusal_of_other_matrices():
    g = pp.Gains(ke=1.0, ka=1.0, ku=-10.0, KP=3.0 * np.eye(2), KI=2.0, KD=0.5 * np.eye(2))
    assert gains_text(g) == "ke=1.0,ka=1.0,ku=-10.0,KP=3.0,KI=2.0,KD=0.5"
    with pytest.raises(pp.ConfigurationError, match="gain KP is a matrix"):
        gains_text(g.replace(KP=np.diag([3.0, 4.0])))
    with pytest.raises(pp.ConfigurationError, match="gain KD is a matrix"):
        gains_text(g.replace(KD=np.array([[1.0, 0.1], [0.1, 1.0]])))
