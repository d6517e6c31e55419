"""The documentation's tables stay true to the code: every name the glossary gives exists,
every equation it cites is in docs/equations.md with the same number, and the API reference
has a page for every public module. (``make docs`` builds the pages themselves.)"""

from __future__ import annotations

import importlib
import pkgutil
import re
from pathlib import Path

import pytest

import pidpbc_pin as pp

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _rows(path: Path) -> list[list[str]]:
    """Cells of the body rows of the Markdown tables of ``path``."""
    rows = []
    for line in path.read_text().splitlines():
        if line.startswith("|") and not re.match(r"\|\s*-", line):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if cells[0] not in ("symbol", "eq."):
                rows.append(cells)
    return rows


@pytest.fixture(scope="module")
def objects():
    """One instance of each class the glossary names, from the Sec. 6.2 scenario."""
    robot = pp.SEC_6_2.robot()
    ctrl = pp.SEC_6_2.controller(robot)
    traj = pp.SEC_6_2.simulate(ctrl, solver=pp.Solver(n_out=11))
    return {
        "Robot": robot,
        "PIDPBC": ctrl,
        "Gains": pp.SEC_6_2.gains,
        "Trajectory": traj,
        "AssumptionReport": pp.check_assumptions(robot, samples=8, seed=0),
        "GainReport": ctrl.check_gains(samples=8),
    }


def test_every_code_name_of_the_glossary_exists(objects):
    names = []
    for cells in _rows(DOCS / "glossary.md"):
        assert len(cells) == 5, cells
        names += re.findall(r"`([A-Za-z_][\w.]*)(?:\(|`)", cells[3])
    assert len(names) >= 50
    for name in names:
        head, _, attr = name.partition(".")
        if head == "pp":
            assert hasattr(pp, attr), name
        elif head in objects and attr:
            assert hasattr(objects[head], attr), f"{name}: no such member"
        elif head in objects:
            assert getattr(pp, head) is type(objects[head]), name
        else:
            assert name in ("q", "v"), f"{name}: not a name the glossary can resolve"


def test_glossary_cites_equations_by_their_numbers():
    numbers = {}
    for cells in _rows(DOCS / "equations.md"):
        number, label = cells[0], cells[1].strip("`")
        numbers[label] = number
    assert len(numbers) >= 40
    cited = 0
    for cells in _rows(DOCS / "glossary.md"):
        for number, label in re.findall(r"(\(\d+\)) `(\w+)`", cells[2]):
            assert numbers.get(label) == number, f"{label}: {number} here, {numbers.get(label)}"
            cited += 1
    assert cited >= 30


def test_every_public_module_has_an_api_page():
    documented = set()
    for page in (DOCS / "api").glob("*.rst"):
        documented |= set(re.findall(r"\.\. automodule:: ([\w.]+)", page.read_text()))
    public: set[str] = set()
    for info in pkgutil.walk_packages(pp.__path__, "pidpbc_pin."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            public.add(info.name)
    public -= {"pidpbc_pin.viz"}  # a namespace of its two modules, both documented
    missing = sorted(public - documented)
    assert not missing, f"modules without an API page: {missing}"
    for name in documented:
        importlib.import_module(name)
