"""Imports on first use: a module-level ``__getattr__`` (PEP 562), a stand-in for a module
imported when one of its attributes is first read.

They keep ``import pidpbc_pin`` cheap: scipy's integrators, yourdfpy (and with it trimesh),
Numba, matplotlib and meshcat are imported where they are first needed, not by the package.
"""

from __future__ import annotations

import importlib
import types
from collections.abc import Callable, Mapping
from typing import Any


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
