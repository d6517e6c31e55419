"""Imports on first use: a module-level ``__getattr__`` (PEP 562), a stand-in for a module
imported when one of its attributes is first read, and a stand-in for a class in annotations.

They keep ``import pidpbc_pin`` cheap: scipy's integrators, yourdfpy (and with it trimesh),
Numba, matplotlib and meshcat are imported where they are first needed, not by the package.

The annotations of the package name optional or slow dependencies (``pd.DataFrame``,
``control.NonlinearIOSystem``, matplotlib's ``Axes``) that a module imports only for type
checkers, under ``if TYPE_CHECKING:``. At run time the same names are bound to stand-ins, so
that :func:`typing.get_type_hints` (IDEs, pydantic, Sphinx) resolves them to the real classes,
importing the dependency then and not before::

    if TYPE_CHECKING:
        import pandas as pd
        from matplotlib.axes import Axes
    else:
        pd = LazyModule("pandas")  # a module alias
        Axes = lazy_type("matplotlib.axes", "Axes")  # a class alias

Where the dependency is not installed, resolving such a hint raises :class:`ImportError`
naming it (``ModuleNotFoundError: No module named 'pandas'``); every other hint still
resolves.
"""

from __future__ import annotations

import importlib
import types
from collections.abc import Callable, Mapping
from typing import Any, ForwardRef


def lazy_getattr(
    package: str, names: Mapping[str, str], namespace: dict[str, object]
) -> Callable[[str], object]:
    """A ``__getattr__`` for ``package`` that imports ``names[attr]`` (a submodule) on first
    access of ``attr`` and caches the value in ``namespace`` (the package's globals).

    Type checkers see the lazy names through the package's ``if TYPE_CHECKING:`` imports;
    this function only answers at run time."""

    def __getattr__(name: str) -> object:
        if name in names:
            module = importlib.import_module(f".{names[name]}", package)
            value = getattr(module, name)
            namespace[name] = value
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__


class LazyModule:
    """A stand-in for the module ``name``, imported on the first read of one of its attributes.

    For heavy dependencies used by a few functions of a module that is itself cheap to import
    (``yourdfpy = LazyModule("yourdfpy")`` at the top of :mod:`pidpbc_pin.models`): call sites
    and annotations stay ``yourdfpy.Robot``. Nothing is put in ``sys.modules`` until the real
    import runs.
    """

    __slots__ = ("_name", "_hint", "_module")

    def __init__(self, name: str, hint: str = "") -> None:
        object.__setattr__(self, "_name", name)
        object.__setattr__(self, "_hint", hint)
        object.__setattr__(self, "_module", None)

    def _load(self) -> types.ModuleType:
        module = self._module
        if module is None:
            try:
                module = importlib.import_module(self._name)
            except ImportError as exc:
                hint = f": {self._hint}" if self._hint else ""
                raise ImportError(f"{self._name} could not be imported ({exc}){hint}") from exc
            object.__setattr__(self, "_module", module)
        return module

    def __getattr__(self, attr: str) -> Any:  # a module's attributes: any value
        return getattr(self._load(), attr)

    def __setattr__(self, attr: str, value: object) -> None:
        raise AttributeError(f"LazyModule({self._name!r}) is read-only")

    def __repr__(self) -> str:
        state = "imported" if self._module is not None else "not imported yet"
        return f"<LazyModule {self._name!r} ({state})>"


def lazy_type(module: str, name: str) -> Any:  # a stand-in for any class in annotations
    """The class ``module.name`` as annotations use it, without importing ``module``.

    A :class:`typing.ForwardRef` whose expression imports ``module`` (with the builtin
    ``__import__``, so it needs nothing from the namespace it is evaluated in):
    :func:`typing.get_type_hints` gives the class itself, importing ``module`` then; a
    missing ``module`` raises :class:`ModuleNotFoundError` naming it.

    A forward reference joins unions with ``|`` from Python 3.11 on: on 3.10,
    ``get_type_hints`` cannot evaluate an annotation ``Axes | None`` whose ``Axes`` is one
    (``typing.Optional[Axes]`` it can). Module-level aliases built from it are therefore
    written with strings or ``typing`` forms, never ``|``, so that importing works everywhere.
    """
    return ForwardRef(f"__import__({module!r}, fromlist=[{name!r}]).{name}")
