"""The annotations of the public API resolve at run time.

``typing.get_type_hints`` (what IDEs, pydantic, Sphinx and other introspection tools call)
must work on every public function and class of the package, and on the public methods,
properties, class and static methods of the public classes; the static side (what mypy
sees) is in ``tests/test_typing.py``.

The public API is every name of ``pidpbc_pin.__all__`` and of the ``__all__`` of each public
module (no part of its dotted name starts with ``_``) that the package defines.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import pkgutil
import subprocess
import sys
import typing
from collections.abc import Callable, Iterator
from types import ModuleType

import pytest

import pidpbc_pin as pp

#: Dunder methods a user's tools read the signature of (the others are the data model's).
SIGNATURE_DUNDERS = ("__init__", "__call__")


def _public_modules() -> list[ModuleType]:
    modules = [pp]
    for info in pkgutil.walk_packages(pp.__path__, prefix="pidpbc_pin."):
        parts = info.name.split(".")
        if any(p.startswith("_") for p in parts):  # private modules, __main__
            continue
        modules.append(importlib.import_module(info.name))
    return modules


def _ours(obj: object) -> bool:
    return str(getattr(obj, "__module__", "")).startswith("pidpbc_pin")


def _functions_of(raw: object) -> Iterator[tuple[str, Callable[..., object]]]:
    """The functions behind a class attribute (as ``inspect.getattr_static`` gives it)."""
    if isinstance(raw, (staticmethod, classmethod)):
        raw = raw.__func__
    if isinstance(raw, property):
        for part in ("fget", "fset"):
            if (fn := getattr(raw, part)) is not None:
                yield f".{part}", fn
    elif isinstance(raw, functools.cached_property):
        yield "", raw.func
    elif inspect.isfunction(raw):
        yield "", raw


def _members(cls: type) -> Iterator[tuple[str, Callable[..., object]]]:
    """The public methods, properties, class and static methods of ``cls`` that the package
    defines (inherited ones included), and its ``__init__``/``__call__``."""
    for name in sorted(dir(cls)):
        if name.startswith("_") and name not in SIGNATURE_DUNDERS:
            continue
        try:
            raw = inspect.getattr_static(cls, name)
        except AttributeError:
            continue
        for suffix, fn in _functions_of(raw):
            if _ours(fn):
                yield f"{name}{suffix}", fn


def _public_api() -> dict[str, object]:
    """qualified name -> object, for every public function, class and class member."""
    found: dict[str, object] = {}
    seen: set[int] = set()
    for module in _public_modules():
        for name in getattr(module, "__all__", ()):
            obj = getattr(module, name)
            if not (inspect.isclass(obj) or inspect.isfunction(obj)) or not _ours(obj):
                continue
            if id(obj) in seen:
                continue
            seen.add(id(obj))
            qualname = f"{obj.__module__}.{obj.__qualname__}"
            found[qualname] = obj
            if inspect.isclass(obj):
                for member, fn in _members(obj):
                    if id(fn) not in seen:
                        seen.add(id(fn))
                        found[f"{qualname}.{member}"] = fn
    return found


def _failures(api: dict[str, object]) -> list[str]:
    out = []
    for name, obj in api.items():
        try:
            typing.get_type_hints(obj)
        except Exception as exc:  # noqa: BLE001 - every failure is what the test reports
            out.append(f"{name}: {type(exc).__name__}: {exc}")
    return out


def test_the_walk_finds_the_public_api():
    api = _public_api()
    for name in (
        "pidpbc_pin.simulation.engine.simulate",
        "pidpbc_pin.robot.Robot.mass_matrix",
        "pidpbc_pin.simulation.trajectory.Trajectory.to_pandas",
        "pidpbc_pin.controller.PIDPBC.to_iosystem",
        "pidpbc_pin.viz.plots.plot_trajectory",
        "pidpbc_pin.errors.NotInClassError",
    ):
        assert name in api, name
    # functions, classes and members of every public module are there, not a handful
    assert len(api) > 300, len(api)


def test_get_type_hints_resolves_on_the_whole_public_api():
    api = _public_api()
    failures = _failures(api)
    if sys.version_info < (3, 11):  # a forward reference (lazy_type) joins unions from 3.11
        failures = [f for f in failures if not ("for |:" in f and "ForwardRef" in f)]
    assert not failures, f"{len(failures)} of {len(api)} fail:\n" + "\n".join(failures)


def test_a_hint_is_the_real_type():
    """Resolved names are the classes themselves, not strings or stand-ins."""
    control = pytest.importorskip("control", reason="python-control is not installed")
    pd = pytest.importorskip("pandas", reason="pandas is not installed")
    import matplotlib.axes
    import numpy as np
    import numpy.typing as npt

    from pidpbc_pin.protocols import FloatArray
    from pidpbc_pin.viz import plots

    hints = typing.get_type_hints(pp.Robot.mass_matrix)
    assert hints["q"] is npt.ArrayLike and hints["return"] == FloatArray
    seed = typing.get_type_hints(pp.check_assumptions)["seed"]
    assert set(typing.get_args(seed)) == {
        int,
        np.integer[typing.Any],
        np.random.Generator,
        np.random.SeedSequence,
        type(None),
    }, seed
    assert typing.get_type_hints(pp.Trajectory.to_pandas)["return"] is pd.DataFrame
    assert typing.get_type_hints(pp.PIDPBC.to_iosystem)["return"] is control.NonlinearIOSystem
    if sys.version_info >= (3, 11):  # a forward reference joins unions from 3.11
        ax = typing.get_type_hints(plots.plot_basin)["ax"]
        assert ax == (matplotlib.axes.Axes | None), ax


#: Optional or slow dependencies the annotations name: importing the package imports none of
#: them (resolving a hint that names one does).
LAZY_DEPENDENCIES = (
    "pandas",
    "xarray",
    "control",
    "dask",
    "matplotlib",
    "meshcat",
    "IPython",
    "mujoco",
    "scipy.integrate",
    "numpy.random",
)


def _python(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)


def test_import_stays_lazy_and_hints_import_what_they_name():
    """Importing the package and its layers (every lazy name of ``pidpbc_pin`` loaded) imports
    no optional dependency; resolving a hint that names one imports that one (and what it
    imports itself: python-control imports matplotlib), not the others."""
    code = (
        "import sys, typing\n"
        "import pidpbc_pin as pp\n"
        "import pidpbc_pin.analysis, pidpbc_pin.batch, pidpbc_pin.cli, pidpbc_pin.iosys\n"
        "import pidpbc_pin.viz.meshcat, pidpbc_pin.viz.plots\n"
        "[getattr(pp, name) for name in pp.__all__]\n"
        f"lazy = {LAZY_DEPENDENCIES!r}\n"
        "loaded = [m for m in lazy if m in sys.modules]\n"
        "assert not loaded, loaded\n"
        "hint = typing.get_type_hints(pp.Trajectory.to_pandas)['return']\n"
        "assert hint is sys.modules['pandas'].DataFrame, hint\n"
        "hint = typing.get_type_hints(pp.PIDPBC.to_iosystem)['return']\n"
        "assert hint is sys.modules['control'].NonlinearIOSystem, hint\n"
        "assert 'xarray' not in sys.modules and 'mujoco' not in sys.modules\n"
    )
    run = _python(code)
    assert run.returncode == 0, run.stderr


def test_a_missing_optional_package_is_named():
    """Without pandas the package imports and the hints that do not name pandas resolve; the
    one that does raises an ImportError naming it (not a NameError)."""
    code = (
        "import sys, typing\n"
        "sys.modules['pandas'] = None\n"  # makes `import pandas` fail
        "from pidpbc_pin.simulation import Trajectory\n"
        "typing.get_type_hints(Trajectory)\n"
        "typing.get_type_hints(Trajectory.columns)\n"
        "try:\n"
        "    typing.get_type_hints(Trajectory.to_pandas)\n"
        "except ImportError as exc:\n"
        "    assert 'pandas' in str(exc), exc\n"
        "else:\n"
        "    raise AssertionError('resolved without pandas')\n"
    )
    run = _python(code)
    assert run.returncode == 0, run.stderr


def test_lazy_type_imports_its_module_when_resolved():
    """``lazy_type`` names a class without importing its module; ``get_type_hints`` gives the
    class itself, inside unions and generics too; a missing module is named."""
    code = (
        "import sys, typing\n"
        "from pidpbc_pin._lazy import lazy_type\n"
        "Wave = lazy_type('wave', 'Wave_read')\n"
        "Missing = lazy_type('pidpbc_pin_no_such_module', 'Thing')\n"
        "def f(a: 'Wave', b: 'list[Wave]', c: 'type[Wave]') -> 'Wave': ...\n"
        "def g(a: 'Missing') -> None: ...\n"
        "assert 'wave' not in sys.modules\n"
        "hints = typing.get_type_hints(f)\n"
        "import wave\n"
        "assert hints == {'a': wave.Wave_read, 'b': list[wave.Wave_read],\n"
        "                 'c': type[wave.Wave_read], 'return': wave.Wave_read}, hints\n"
        "if sys.version_info >= (3, 11):  # a forward reference joins unions from 3.11\n"
        "    def h(a: 'Wave | None') -> None: ...\n"
        "    assert typing.get_type_hints(h)['a'] == typing.Optional[wave.Wave_read]\n"
        "try:\n"
        "    typing.get_type_hints(g)\n"
        "except ModuleNotFoundError as exc:\n"
        "    assert 'pidpbc_pin_no_such_module' in str(exc), exc\n"
        "else:\n"
        "    raise AssertionError('a missing module resolved')\n"
    )
    run = _python(code)
    assert run.returncode == 0, run.stderr


if __name__ == "__main__":  # pragma: no cover - prints the failures
    api = _public_api()
    fails = _failures(api)
    print("\n".join(fails))
    print(f"{len(fails)} of {len(api)} fail")
