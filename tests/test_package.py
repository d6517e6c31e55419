"""The package surface: exports, lazy imports, doctests."""

from __future__ import annotations

import doctest
import importlib
import subprocess
import sys

import pytest

import pidpbc_pin as pp


def test_all_is_sorted_and_every_name_resolves():
    assert pp.__all__ == sorted(pp.__all__)
    assert set(pp._LAZY) <= set(pp.__all__)
    for name in pp.__all__:
        assert getattr(pp, name) is not None, name


def test_simulate_stays_the_function_after_importing_the_engine():
    """The engine lives in ``pidpbc_pin.simulation``: no submodule shadows the function."""
    importlib.import_module("pidpbc_pin.simulation")
    from pidpbc_pin.simulation import Trajectory

    assert callable(pp.simulate) and pp.simulate.__name__ == "simulate"
    assert pp.Trajectory is Trajectory
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("pidpbc_pin.simulate")


def test_import_does_not_load_scipy_integrate():
    code = "import sys, pidpbc_pin; print('scipy.integrate' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_import_is_light():
    """``import pidpbc_pin`` loads neither meshcat nor matplotlib (they come with viz)."""
    code = (
        "import sys, pidpbc_pin; "
        "print(','.join(m for m in ('meshcat', 'matplotlib') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


@pytest.mark.parametrize("module", ["pidpbc_pin", "pidpbc_pin.assumptions", "pidpbc_pin.models"])
def test_docstring_examples_run(module):
    mod = importlib.import_module(module)
    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0, result
