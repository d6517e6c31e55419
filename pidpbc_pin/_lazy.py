"""Module-level ``__getattr__`` for names imported on first use (PEP 562)."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_getattr(
    package: str, names: Mapping[str, str], namespace: dict[str, Any]
) -> Callable[[str], Any]:
    """A ``__getattr__`` for ``package`` that imports ``names[attr]`` (a submodule) on first
    access of ``attr`` and caches the value in ``namespace`` (the package's globals)."""

    def __getattr__(name: str) -> Any:
        if name in names:
            module = importlib.import_module(f".{names[name]}", package)
            value = getattr(module, name)
            namespace[name] = value
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
