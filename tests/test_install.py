"""The test suite runs from a plain (non-editable) install and from the source tree.

A copy of the project is installed with ``pip install --target`` (no dependencies: they
come from this interpreter). In the copy of the source tree, a small test module then runs
twice: under ``python -m pytest``, which puts the working directory first on ``sys.path`` and
so imports the source tree, and under the ``pytest`` script, which imports the install. Both
must pass, and each must have imported the package from where it says. The package data
(the bundled URDFs) lives in the top-level ``urdf/``, installed as ``pidpbc_pin.urdf``; a
source-tree import finds it there.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

PROBE = textwrap.dedent(
    """
    import os
    from pathlib import Path

    import pidpbc_pin as pp
    from pidpbc_pin import models


    def test_imported_from_the_expected_place():
        where = Path(pp.__file__).resolve()
        assert where.is_relative_to(Path(os.environ["EXPECT_PIDPBC_ROOT"]).resolve()), where


    def test_bundled_models_load():
        for name in pp.bundled_models():
            robot = pp.load_model(name)
            assert robot.actuated_joints, name
            shipped = models.urdf_path(name).read_text()
            assert robot.urdf_xml == shipped, name
            assert shipped == getattr(models, name)(), name
    """
)


def _pytest_script() -> list[str] | None:
    script = Path(sys.executable).with_name("pytest")
    return [sys.executable, str(script)] if script.exists() else None


@pytest.mark.slow
def test_pytest_runs_from_a_plain_install_and_from_the_source_tree(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        if (REPO / name).exists():
            shutil.copy(REPO / name, src)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(REPO / "pidpbc_pin", src / "pidpbc_pin", ignore=ignore)
    shutil.copytree(REPO / "urdf", src / "urdf", ignore=ignore)
    (src / "tests").mkdir()
    (src / "tests" / "test_probe.py").write_text(PROBE, encoding="utf-8")
    site = tmp_path / "site"
    cmd = [
        sys.executable,
        "-m",
        "pip",
        "install",
        "--no-deps",
        "--no-compile",
        "--quiet",
        "--disable-pip-version-check",
        "--target",
        str(site),
        str(src),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if proc.returncode != 0 and "Could not find a version that satisfies" in proc.stderr:
        pytest.skip("pip could not fetch the build backend (no package index reachable)")
    assert proc.returncode == 0, proc.stderr
    from pidpbc_pin import models

    shipped = sorted(p.name for p in (site / "pidpbc_pin" / "urdf").glob("*.urdf"))
    assert shipped == sorted(f"{n}.urdf" for n in models.bundled_models())
    shutil.rmtree(src / "build", ignore_errors=True)
    script = _pytest_script()
    runs = [([sys.executable, "-m", "pytest"], src / "pidpbc_pin")]
    if script is not None:
        runs.append((script, site / "pidpbc_pin"))
    for command, expected in runs:
        env = dict(os.environ, PYTHONPATH=str(site), EXPECT_PIDPBC_ROOT=str(expected))
        run = subprocess.run(
            [*command, "-q", "-p", "no:cacheprovider", "tests/test_probe.py"],
            capture_output=True,
            text=True,
            env=env,
            cwd=src,
            timeout=300,
        )
        assert run.returncode == 0, (command, run.stdout[-3000:], run.stderr[-2000:])
        assert "2 passed" in run.stdout, run.stdout
