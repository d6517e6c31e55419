"""The import graph of the package runs one way (DESIGN.md: "Each arrow goes one way"): no
cycle among its modules, counting imports under ``if TYPE_CHECKING:`` and inside functions,
and no package-internal import inside a function. Read from the source (nothing imported)."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin._pidpbc_like import PidPbcLike
from pidpbc_pin.errors import ConfigurationError

PACKAGE = Path(pp.__file__).parent


def _modules() -> dict[str, Path]:
    out = {}
    for f in sorted(PACKAGE.rglob("*.py")):
        parts = list(f.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def _targets(module: str, is_package: bool, node: ast.AST) -> list[str]:
    """The dotted names an import statement may refer to (a module, or a module's member)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    assert isinstance(node, ast.ImportFrom)
    if node.level:
        base = module.split(".") if is_package else module.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        mod = ".".join(base + ([node.module] if node.module else []))
    else:
        mod = node.module or ""
    return [mod] + [f"{mod}.{a.name}" for a in node.names]


def _graph() -> tuple[dict[str, set[str]], list[str]]:
    """Edges between the package's modules (a package ``__init__`` that re-exports is not a
    room of its own) and the package-internal imports found inside functions."""
    mods = _modules()
    rooms = {m for m, f in mods.items() if f.name != "__init__.py"}
    edges: dict[str, set[str]] = {m: set() for m in mods}
    local: list[str] = []
    for m, f in mods.items():
        tree = ast.parse(f.read_text())
        in_function = {
            id(s)
            for fn in ast.walk(tree)
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef))
            for s in ast.walk(fn)
        }
        for node in ast.walk(tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            hits = {t for t in _targets(m, f.name == "__init__.py", node) if t in rooms} - {m}
            if hits:
                edges[m] |= hits
                if id(node) in in_function:
                    local.append(f"{m}:{node.lineno}")
    return edges, local


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected groups of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                out.append(sorted(group))

    for v in edges:
        if v not in index:
            visit(v)
    return out


def test_the_import_graph_has_no_cycle():
    edges, _ = _graph()
    assert _cycles(edges) == []


def test_no_package_import_inside_a_function():
    _, local = _graph()
    assert local == []


def test_the_cycle_finder_sees_a_cycle():
    """The check above can fail: a two-module loop is found."""
    assert _cycles({"a": {"b"}, "b": {"a"}, "c": {"a"}}) == [["a", "b"]]


def test_pidpbc_is_what_the_lower_modules_read():
    """The diagnostics, the stepper and the linearisation take a PidPbcLike: a PIDPBC is one,
    an LQR is not, and the stepper refuses it by name."""
    robot = pp.load_model("cart_pendulum_incline")
    ctrl = pp.PIDPBC(robot, pp.SEC_6_2.gains, np.zeros(2))
    assert isinstance(ctrl, PidPbcLike)
    assert ctrl.plain_evaluate and ctrl.plain_sampled_update
    lqr = pp.LQR(robot, np.zeros(2))
    assert not isinstance(lqr, PidPbcLike)
    with pytest.raises(ConfigurationError, match="must be a pidpbc_pin.PIDPBC, got LQR"):
        pp.DiscretePIDPBC(lqr, 1e-3)  # type: ignore[arg-type]
