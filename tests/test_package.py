"""The package surface: exports, lazy imports, doctests."""

from __future__ import annotations

import doctest
import importlib
import os
import subprocess
import sys

import numpy as np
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


def _fresh(code: str, **env: str) -> str:
    """stdout of ``code`` run by a fresh interpreter (nothing imported yet)."""
    environ = {**os.environ, **env}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=environ, check=False
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def _loaded(names) -> str:
    return f"print([m for m in {tuple(names)!r} if m in sys.modules])"


# Heavy imports that ``import pidpbc_pin`` must not pay for (benchmarks/bench_import.py
# measures the time; this checks the structure, which timing on a shared machine cannot).
HEAVY = ("scipy.integrate", "yourdfpy", "trimesh", "matplotlib", "meshcat", "numba")


def test_import_is_light():
    """``import pidpbc_pin`` imports Pinocchio and NumPy, none of the heavy modules."""
    assert _fresh("import sys, pidpbc_pin; " + _loaded(HEAVY)) == "[]"


def test_loading_a_bundled_model_and_building_a_controller_stays_light():
    """A bundled URDF is read, not generated (no yourdfpy), and loading it does not import
    Numba; the controller's construction evaluates K(q_u*) (A5) with the compiled law, which
    loads it (pidpbc_pin.law.load)."""
    code = (
        "import sys, numpy as np, pidpbc_pin as pp; "
        "robot = pp.load_model('cart_pendulum_incline'); "
        + _loaded(("yourdfpy", "trimesh", "numba", "matplotlib", "meshcat"))
        + "; ctrl = pp.PIDPBC(robot, pp.Gains(ke=5.0, ka=50.0, ku=-500.0), np.zeros(2)); "
        + _loaded(("yourdfpy", "trimesh", "matplotlib", "meshcat"))
        + "; from pidpbc_pin import law; print(law._state['loaded'], 'numba' in sys.modules)"
    )
    assert _fresh(code).splitlines() == ["[]", "[]", "True True"]


@pytest.mark.parametrize(
    "first",
    [
        "import pidpbc_pin.simulation",
        "from pidpbc_pin.simulation import Trajectory",
        "import pidpbc_pin.simulation as sim",
        "from pidpbc_pin import simulate",
    ],
)
def test_simulate_is_the_function_whichever_import_comes_first(first):
    code = (
        f"{first}\nimport pidpbc_pin as pp\n"
        "print(type(pp.simulate).__name__, pp.simulate.__name__, pp.Trajectory.__name__)"
    )
    assert _fresh(code) == "function simulate Trajectory"


def test_lazy_module_imports_on_first_attribute_and_names_what_failed():
    from pidpbc_pin._lazy import LazyModule

    code = (
        "import sys; from pidpbc_pin._lazy import LazyModule; m = LazyModule('wave'); "
        "print('wave' in sys.modules, repr(m)); print(m.WAVE_FORMAT_PCM, 'wave' in sys.modules, "
        "repr(m))"
    )
    assert _fresh(code).splitlines() == [
        "False <LazyModule 'wave' (not imported yet)>",
        "1 True <LazyModule 'wave' (imported)>",
    ]
    missing = LazyModule("pidpbc_pin_no_such_module", hint="pip install it")
    with pytest.raises(
        ImportError, match="pidpbc_pin_no_such_module could not be imported.*pip install it"
    ):
        missing.anything  # noqa: B018
    with pytest.raises(AttributeError, match="read-only"):
        missing.x = 1


# ---------------------------------------------------------------------------- Numba
_FIRST_TORQUE = (
    "import numpy as np, pidpbc_pin as pp\n"
    "from pidpbc_pin import law\n"
    "robot = pp.load_model('cart_pendulum_incline')\n"
    "ctrl = pp.PIDPBC(robot, pp.SEC_6_2.gains, np.zeros(2))\n"
    "tau = ctrl.torque([0.3, -0.6], [0.1, 0.2], [0.05])\n"
)


def test_numba_is_a_dependency_and_the_kernel_is_compiled():
    from pidpbc_pin import law

    law.load()
    assert law._state["loaded"] and hasattr(law.torque, "stats")  # a Numba dispatcher


@pytest.mark.slow
def test_numba_cache_is_written_once_and_reused_by_the_next_process(tmp_path):
    """The first process compiles the kernel and writes Numba's cache; the second loads it
    (counted by the dispatcher: a cache hit, no miss), compiling nothing."""
    code = _FIRST_TORQUE + (
        "st = law.torque.stats\nprint(sum(st.cache_hits.values()), sum(st.cache_misses.values()))"
    )
    cache = str(tmp_path / "numba-cache")
    assert _fresh(code, NUMBA_CACHE_DIR=cache) == "0 1"
    written = sorted(p.suffix for p in (tmp_path / "numba-cache").rglob("*law*"))
    assert ".nbi" in written and ".nbc" in written, written
    assert _fresh(code, NUMBA_CACHE_DIR=cache) == "1 0"


def test_without_a_writable_cache_the_kernel_is_compiled_anyway_with_a_warning():
    """A read-only install with no writable home: Numba finds no place for its cache (here
    forced by allowing only the NUMBA_CACHE_DIR locator, with that variable unset). The
    kernel is compiled per process rather than failing, and the warning names the fix."""
    numba = pytest.importorskip("numba")
    if not hasattr(numba.config, "CACHE_LOCATOR_CLASSES"):
        pytest.skip(f"numba {numba.__version__} has no NUMBA_CACHE_LOCATOR_CLASSES")
    code = (
        "import warnings\nwarnings.simplefilter('always')\n"
        "with warnings.catch_warnings(record=True) as caught:\n"
        + "".join(f"    {line}\n" for line in _FIRST_TORQUE.splitlines())
        + "print(len(caught), 'NUMBA_CACHE_DIR' in str(caught[0].message))\n"
        "print(law._state['loaded'], law.torque.stats.cache_path, "
        "repr(float(tau[0])))"
    )
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["NUMBA_CACHE_LOCATOR_CLASSES"] = "UserProvidedCacheLocator"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=False
    )
    assert out.returncode == 0, out.stderr
    warned, result = out.stdout.strip().splitlines()
    assert warned == "1 True"
    have, cache_path, tau0 = result.split()
    assert (have, cache_path) == ("True", "None")
    robot = pp.load_model("cart_pendulum_incline")
    ctrl = pp.PIDPBC(robot, pp.SEC_6_2.gains, np.zeros(2))
    assert float(tau0) == float(ctrl.torque([0.3, -0.6], [0.1, 0.2], [0.05])[0])


def test_without_numba_the_first_torque_names_the_missing_dependency():
    """Numba is a dependency (no NumPy path): where it cannot be imported, the first torque
    raises an ImportError that names numba and the fix; importing the package and building
    the controller still work."""
    code = (
        "import sys\nsys.modules['numba'] = None\n"  # makes `import numba` fail
        "try:\n"
        + "".join(f"    {line}\n" for line in _FIRST_TORQUE.splitlines())
        + "except ImportError as e:\n    print('raised:', 'reinstall numba' in str(e))\n"
    )
    assert _fresh(code) == "raised: True"


@pytest.mark.parametrize(
    "module",
    [
        "pidpbc_pin",
        "pidpbc_pin.assumptions",
        "pidpbc_pin.models",
        "pidpbc_pin.protocols",
        "pidpbc_pin.scenarios",
    ],
)
def test_docstring_examples_run(module):
    mod = importlib.import_module(module)
    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0, result
