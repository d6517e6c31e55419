"""The README's first code block ("From your URDF to a working controller") runs as printed,
from the repository's root, and does what its comments say: the run converges."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _first_block() -> str:
    text = (ROOT / "README.md").read_text()
    section = text.split("## From your URDF to a working controller", 1)[1]
    m = re.search(r"```python\n(.*?)```", section, re.S)
    assert m, "no python block under 'From your URDF to a working controller'"
    return m.group(1)


@pytest.mark.slow
def test_the_first_code_block_gives_a_converging_controller(tmp_path, monkeypatch, capsys):
    code = _first_block()
    lines = [ln for ln in code.splitlines() if ln.strip() and not ln.startswith(("import", "from"))]
    assert len(lines) <= 5, "the one-call path is at most five lines"
    assert not re.search(r"\bq_star\s*=|domain=|Gains\(", code), "no hand-picked number"
    path = ROOT / "tests" / "data" / "urdf" / "solidworks_reaction_wheel.urdf"
    code = code.replace('"tests/data/urdf/solidworks_reaction_wheel.urdf"', repr(str(path)))
    monkeypatch.chdir(tmp_path)  # wheel.html lands here
    scope: dict[str, object] = {}
    exec(compile(code, "README.md", "exec"), scope)  # noqa: S102 - the README's own code
    assert scope["traj"].converged, scope["traj"].convergence()
    assert (tmp_path / "wheel.html").stat().st_size > 0
    assert capsys.readouterr().out.rstrip().endswith("True")
