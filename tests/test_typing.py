"""The typed contracts: what a type checker sees of the public API.

The lazy names of the packages are visible to type checkers through ``if TYPE_CHECKING:``
imports, which must match ``_LAZY`` (run time) name for name; and a user's script is checked
by mypy against the real signatures: the controllers satisfy the ``Controller`` protocol, a
Robot is ``RobotLike``, a Trajectory ``TrajectoryLike``, and wrong arguments are reported.
"""

from __future__ import annotations

import ast
import re
import textwrap
from pathlib import Path

import pytest

import pidpbc_pin as pp
import pidpbc_pin.viz

ROOT = Path(pp.__file__).resolve().parent


def _type_checking_imports(path: Path) -> dict[str, str]:
    """name -> submodule of the ``from .sub import name`` statements under ``if TYPE_CHECKING``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found: dict[str, str] = {}
    for node in tree.body:
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            for stmt in node.body:
                assert isinstance(stmt, ast.ImportFrom) and stmt.level == 1, ast.dump(stmt)
                for alias in stmt.names:
                    found[alias.asname or alias.name] = str(stmt.module)
    return found


@pytest.mark.parametrize(
    ("package", "init"),
    [(pp, ROOT / "__init__.py"), (pidpbc_pin.viz, ROOT / "viz" / "__init__.py")],
    ids=["pidpbc_pin", "pidpbc_pin.viz"],
)
def test_type_checkers_see_every_lazy_name_from_its_module(package, init):
    seen = _type_checking_imports(init)
    lazy = package._LAZY
    assert set(seen) == set(lazy), (
        f"{init.name}: TYPE_CHECKING imports differ from _LAZY: missing "
        f"{sorted(set(lazy) - set(seen))}, extra {sorted(set(seen) - set(lazy))}"
    )
    for name, module in lazy.items():
        # the submodule that defines it, or that module's own submodule
        assert seen[name].split(".")[0] == module, (name, seen[name], module)
        assert getattr(package, name) is not None


USER_SCRIPT = """
import numpy as np

import pidpbc_pin as pp
from pidpbc_pin.protocols import FloatArray, RobotLike, TrajectoryLike
from pidpbc_pin.simulation import (
    Controller,
    SupportsAuxiliary,
    SupportsDiagnostics,
    SupportsForms,
    SupportsSampledData,
    SupportsSetpoints,
    SupportsSignalBatch,
    SupportsStop,
    SupportsUncheckedControl,
)
from pidpbc_pin.viz import static_html

robot = pp.load_model("cart_pendulum_incline")
gains = pp.Gains(ke=1.0, ka=1.0, ku=-1.0, KP=[[2.0]], KD=0.1)
ctrl = pp.PIDPBC(robot, gains, np.zeros(robot.n))
lqr = pp.LQR(robot, np.zeros(robot.n))
as_controller: Controller = ctrl
lqr_as_controller: Controller = lqr
as_robot: RobotLike = robot
traj = pp.simulate(ctrl, [0.1, 0.0], t_final=1.0, setpoints=[(0.5, [0.0, 0.2])])
as_trajectory: TrajectoryLike = traj
M: FloatArray = robot.mass_matrix([0.1, 0.0])
report = pp.check_assumptions(robot, domain={"cart": (-1.0, 1.0)})
in_class: bool = report.in_class
stepper = ctrl.discrete(1e-3, torque_limits="urdf")
html = static_html(traj, camera={"target": (0.0, 0.0, 0.0), "position": (0, -2, 0)})
stop: SupportsStop = ctrl
setpoints: SupportsSetpoints = ctrl
lqr_setpoints: SupportsSetpoints = lqr
sampled: SupportsSampledData = ctrl
diagnostics: SupportsDiagnostics = ctrl
auxiliary: SupportsAuxiliary = ctrl
signals: SupportsSignalBatch = ctrl
forms: SupportsForms = ctrl
unchecked: SupportsUncheckedControl = ctrl
runs = pp.simulate_many(ctrl, [[0.1, 0.0]], seeds=[1, 2], settling={"band": 0.05}, n_jobs=1)

pp.simulate(ctrl, [0.1, 0.0], plant="cart_pendulum_incline")  # E: arg-type
pp.simulate(ctrl, None)  # E: arg-type
pp.simulate(robot, [0.1, 0.0])  # E: arg-type
not_a_float: float = robot.mass_matrix([0.1, 0.0])  # E: assignment
not_text: str = ctrl.det_gain([0.0, 0.0])  # E: assignment
pp.PIDPBC(robot, gains, np.zeros(robot.n), check_class=1.5)  # E: arg-type
pp.simulate_many(ctrl, [[0.1, 0.0]], backend=3)  # E: arg-type
pp.simulate_many(ctrl, [[0.1, 0.0]], seeds=[0.5])  # E: list-item
"""


def test_mypy_checks_a_user_script_against_the_contracts(tmp_path, monkeypatch):
    api = pytest.importorskip("mypy.api", reason="mypy is not installed (pip install mypy)")
    script = tmp_path / "user_script.py"
    script.write_text(textwrap.dedent(USER_SCRIPT), encoding="utf-8")
    expected = {
        i: m.group(1)
        for i, line in enumerate(script.read_text().splitlines(), 1)
        if (m := re.search(r"# E: ([\w-]+)$", line))
    }
    # the package is found from the source tree (an editable install has no path mypy reads)
    monkeypatch.setenv("MYPYPATH", str(ROOT.parent))
    stdout, stderr, status = api.run(
        [
            str(script),
            "--config-file",
            str(ROOT.parent / "pyproject.toml"),
            "--cache-dir",
            str(tmp_path / "cache"),
            "--no-error-summary",
            "--hide-error-context",
        ]
    )
    errors: dict[int, set[str]] = {}
    for line in stdout.splitlines():
        if ": note: " in line:  # the details of the error before it
            continue
        m = re.match(r"(.+?):(\d+): error: .*\[([\w-]+)\]$", line)
        assert m, f"unexpected mypy output: {line}\n{stdout}{stderr}"
        assert Path(m.group(1)).name == script.name, f"error inside the package: {line}"
        errors.setdefault(int(m.group(2)), set()).add(m.group(3))
    assert {i: {code} for i, code in expected.items()} == errors, stdout + stderr
    assert status == 1
