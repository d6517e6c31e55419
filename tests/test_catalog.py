"""The example-robot-data catalog: only PidPbcError comes out, docs/catalog.md is current."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

robots_loader = pytest.importorskip("example_robot_data.robots_loader")

REPO = Path(__file__).resolve().parents[1]
CATALOG = REPO / "docs" / "catalog.md"


def _load_script():
    spec = importlib.util.spec_from_file_location(
        "make_catalog", REPO / "scripts" / "make_catalog.py"
    )
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    sys.modules["make_catalog"] = module  # dataclasses resolve their module by name
    spec.loader.exec_module(module)
    return module


make_catalog = _load_script()
NAMES = sorted(robots_loader.ROBOTS)
COMMITTED = make_catalog.parse_verdicts(CATALOG.read_text(encoding="utf-8"))


def test_catalog_lists_every_model():
    assert sorted(COMMITTED) == NAMES


@pytest.mark.parametrize("name", NAMES)
def test_model_loads_or_is_rejected_with_a_library_error(name):
    """Loading and checking raise nothing but PidPbcError, and the committed verdict is the
    one the script produces now (same samples and seed)."""
    entry = make_catalog.catalog_entry(name)
    assert entry.status != "bug", f"{name}: {entry.error}: {entry.message}"
    assert entry.status in ("in class", "not in class", "rejected"), entry
    assert COMMITTED.get(name) == entry.verdict, (
        f"{name}: docs/catalog.md says {COMMITTED.get(name)!r}, the script gives "
        f"{entry.verdict!r}; run python scripts/make_catalog.py"
    )


def test_render_and_parse_round_trip():
    entries = [
        make_catalog.catalog_entry(n) for n in ("double_pendulum", "cassie", "tiago_no_hand")
    ]
    text = make_catalog.render(entries, make_catalog.DEFAULT_SAMPLES, make_catalog.DEFAULT_SEED)
    assert make_catalog.parse_verdicts(text) == {e.name: e.verdict for e in entries}
    assert "- models: 3" in text and "- in class: 1" in text and "- rejected: 1" in text


def test_other_exceptions_are_reported_as_bugs(monkeypatch, tmp_path, capsys):
    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(make_catalog.pp, "check_assumptions", broken)
    entry = make_catalog.catalog_entry("double_pendulum")
    assert entry.status == "bug" and entry.error == "RuntimeError" and entry.message == "boom"
    monkeypatch.setattr(
        make_catalog.robots_loader,
        "ROBOTS",
        {"double_pendulum": robots_loader.ROBOTS["double_pendulum"]},
    )
    out = tmp_path / "catalog.md"
    assert make_catalog.main(["--out", str(out), "--samples", "2"]) == 1
    assert "library bugs" in out.read_text(encoding="utf-8")
    assert "BUG double_pendulum: RuntimeError: boom" in capsys.readouterr().err
