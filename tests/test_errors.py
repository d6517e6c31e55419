"""Every exception and warning class lives in ``pidpbc_pin.errors``, is exported from the
package, derives from ``PidPbcError`` (``PidPbcWarning``), and the README says which built-in
type each one also is; every package the library imports is declared in pyproject.toml."""

from __future__ import annotations

import ast
import builtins
import importlib
import importlib.metadata as metadata
import inspect
import pkgutil
import re
import sys
from pathlib import Path

import pytest

import pidpbc_pin as pp
from pidpbc_pin import errors

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "pidpbc_pin"

#: Exceptions that never leave the module defining them: control-flow signals of the engine,
#: caught where they are raised (each turns into a stopped Trajectory).
INTERNAL_SIGNALS = {
    "pidpbc_pin._meshes._Refused",
    "pidpbc_pin.simulation.closed_loop.NonFinite",
}

#: The errors that are not ValueErrors, and the built-in type each is instead (README).
NOT_VALUE_ERRORS = {
    "SimulationError": RuntimeError,
    "MeshcatUnavailable": ImportError,
    "ControlUnavailable": ImportError,
    "ExtraUnavailable": ImportError,
}

#: The one exception of the family that is not a PidPbcError: Ctrl-C during a batch stays a
#: KeyboardInterrupt (``except Exception`` must not swallow it) and carries the finished rows.
INTERRUPTS = {"BatchInterrupted": KeyboardInterrupt}

#: Import names whose distribution ``importlib.metadata`` cannot see (cmeel wheels install
#: their modules outside the distribution's own file list).
CMEEL = {"pinocchio": "pin", "coal": "coal", "example_robot_data": "example-robot-data-loaders"}


def _classes():
    return [getattr(errors, name) for name in errors.__all__]


def test_every_name_in_errors_all_is_a_class_of_the_right_family_and_exported():
    assert errors.__all__ == sorted(errors.__all__)
    assert len(errors.__all__) >= 20
    for cls in _classes():
        assert inspect.isclass(cls), cls
        assert cls.__module__ == "pidpbc_pin.errors", cls
        if issubclass(cls, Warning):
            assert issubclass(cls, errors.PidPbcWarning) and issubclass(cls, UserWarning), cls
            assert not issubclass(cls, errors.PidPbcError), cls
        elif cls.__name__ in INTERRUPTS:
            assert issubclass(cls, INTERRUPTS[cls.__name__]), cls
            assert not issubclass(cls, Exception), cls
        else:
            assert issubclass(cls, errors.PidPbcError), cls
        assert cls.__name__ in pp.__all__, cls
        assert getattr(pp, cls.__name__) is cls, cls
        assert cls.__doc__ and cls.__doc__.strip(), f"{cls.__name__} has no docstring"


def test_builtin_bases_are_the_ones_the_readme_states():
    bases = (ValueError, RuntimeError, ImportError)
    for cls in _classes():
        if issubclass(cls, Warning) or cls is errors.PidPbcError or cls.__name__ in INTERRUPTS:
            continue
        # a subclass of an error the README names is what that error is (BatchError is a
        # SimulationError, hence a RuntimeError)
        stated_for = [c.__name__ for c in cls.__mro__ if c.__name__ in NOT_VALUE_ERRORS]
        expected = NOT_VALUE_ERRORS[stated_for[0]] if stated_for else ValueError
        assert issubclass(cls, expected), cls
        others = [b for b in bases if b is not expected and issubclass(cls, b)]
        assert not others, f"{cls.__name__} is also {others}"
    readme = (ROOT / "README.md").read_text()
    m = re.search(
        r"Every one derives from `PidPbcError` and from `ValueError`, except (.*?); the warnings"
        r"\s+derive from `PidPbcWarning` \(a `UserWarning`\)",
        readme,
        re.S,
    )
    assert m, "the README's sentence about the errors' base classes changed"
    named = re.findall(r"`(\w+)`", m.group(1))
    # each exception named in the exception clause is followed by the built-in type it is
    stated, pending = {}, []
    for word in named:
        if isinstance(getattr(builtins, word, None), type):
            stated.update(dict.fromkeys(pending, getattr(builtins, word)))
            pending = []
        else:
            pending.append(word)
    assert not pending, pending
    assert stated == NOT_VALUE_ERRORS


def test_errors_can_be_caught_as_either_type():
    with pytest.raises(ValueError, match="unknown bundled model 'nope'"):
        pp.load_model("nope")
    with pytest.raises(pp.PidPbcError, match="unknown bundled model 'nope'"):
        pp.load_model("nope")
    with pytest.raises(pp.UnknownModelError) as info:
        pp.load_model("nope")
    assert "cart_pendulum_incline" in info.value.valid_names


def _modules():
    yield pp
    for info in pkgutil.walk_packages(pp.__path__, "pidpbc_pin."):
        yield importlib.import_module(info.name)


def test_no_exception_or_warning_class_is_defined_outside_errors():
    found = []
    for module in _modules():
        for obj in vars(module).values():
            if (
                inspect.isclass(obj)
                and issubclass(obj, BaseException)
                and obj.__module__ == module.__name__
                and module.__name__ != "pidpbc_pin.errors"
            ):
                found.append(f"{module.__name__}.{obj.__qualname__}")
    assert sorted(found) == sorted(INTERNAL_SIGNALS)


@pytest.mark.parametrize(
    ("module", "name"),
    [
        ("pidpbc_pin.viz.meshcat", "MeshcatUnavailable"),
        ("pidpbc_pin.viz.meshcat", "NotSelfContained"),
        ("pidpbc_pin.models", "UnknownModelError"),
        ("pidpbc_pin.models", "ModelParameterError"),
        ("pidpbc_pin.analysis", "ControlUnavailable"),
        ("pidpbc_pin.analysis", "UnstabilisableError"),
        ("pidpbc_pin.analysis.linearize", "ControlUnavailable"),
        ("pidpbc_pin.analysis.lqr", "UnstabilisableError"),
        ("pidpbc_pin.simulation.mujoco", "MeshWarning"),
        ("pidpbc_pin.cli", "_Usage"),
    ],
)
def test_old_import_paths_give_the_same_class(module, name):
    cls = getattr(importlib.import_module(module), name)
    assert cls is getattr(errors, name.lstrip("_").replace("Usage", "UsageError"))


def _imported_top_names():
    """Top-level names of the absolute imports of the package's sources (not the stdlib)."""
    names: dict[str, set[str]] = {}
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                mods = [node.module]
            else:
                continue
            for mod in mods:
                top = mod.split(".")[0]
                if top not in sys.stdlib_module_names and top != "pidpbc_pin":
                    names.setdefault(top, set()).add(path.relative_to(ROOT).as_posix())
    return names


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def test_every_directly_imported_package_is_declared():
    tomllib = pytest.importorskip("tomllib", reason="tomllib is in the standard library >= 3.11")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    requirements = list(project["dependencies"])
    for extra in project["optional-dependencies"].values():
        requirements += extra
    declared = {_norm(re.split(r"[<>=!~\[; ]", r, maxsplit=1)[0]) for r in requirements}
    distributions = metadata.packages_distributions()
    imported = _imported_top_names()
    assert {"numpy", "pinocchio", "lxml", "umsgpack"} <= set(imported)
    missing = {}
    for top, files in sorted(imported.items()):
        dists = [CMEEL[top]] if top in CMEEL else distributions.get(top, [])
        assert dists, f"no installed distribution provides {top!r} (imported by {files})"
        if not any(_norm(d) in declared for d in dists):
            missing[top] = (dists, sorted(files))
    assert not missing, f"imported but not declared in pyproject.toml: {missing}"
