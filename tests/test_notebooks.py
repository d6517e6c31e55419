"""The tutorial notebooks: stored clean, executed end to end, and their results checked.

Each notebook asserts its own key facts (a broken library fails the notebook); here the
stored files are checked for outputs, every notebook is executed with the ``python3`` kernel
(the venv's, installed by ``make``), and the JSON line printed by each notebook's cell tagged
``summary`` is read back and checked against the paper's claims and the measured facts.
Outputs go to a temporary directory through ``PIDPBC_NOTEBOOK_OUT``; with
``PIDPBC_EXECUTED_NOTEBOOKS`` set, each executed notebook is saved in that folder for the
documentation build (docs/conf.py), so that CI runs each notebook once.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NAMES = (
    "01_quickstart",
    "02_inclined_cart_pendulum",
    "03_your_urdf",
    "04_overhead_crane",
    "05_linear_systems",
    "06_pidpbc_vs_lqr",
    "07_total_energy_shaping",
)
#: Seconds a single cell may take before the run is declared hung.
CELL_TIMEOUT = 300
#: Regulation error [rad or m] the Sec. 6.2 runs with the paper's gains reach at t = 10 s.
TOL_PAPER_FINAL = 1e-4


def _read(name: str) -> Any:
    return nbformat.read(NOTEBOOK_DIR / f"{name}.ipynb", as_version=4)


def _kernel_available() -> bool:
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    try:
        KernelSpecManager().get_kernel_spec("python3")
    except NoSuchKernel:
        return False
    return True


# ---------------------------------------------------------------------------- stored files
def test_the_documented_notebooks_are_there():
    stored = sorted(p.stem for p in NOTEBOOK_DIR.glob("*.ipynb"))
    assert stored == sorted(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_stored_notebook_is_valid_and_has_no_outputs(name):
    nb = _read(name)
    nbformat.validate(nb)
    assert nb.metadata["kernelspec"]["name"] == "python3", name
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, name
    for i, cell in enumerate(code):
        assert cell.outputs == [], f"{name}: code cell {i} has stored outputs"
        assert cell.execution_count is None, f"{name}: code cell {i} has an execution count"
    assert sum(c.cell_type == "markdown" for c in nb.cells) >= len(code) // 2, (
        f"{name}: a tutorial needs prose between its code cells"
    )
    summary = [c for c in code if "summary" in c.metadata.get("tags", [])]
    assert len(summary) == 1, f"{name}: expected one code cell tagged 'summary'"
    text = "\n".join(c.source for c in nb.cells)
    assert "/work/" not in text and "/home/" not in text and "/tmp/" not in text, (
        f"{name}: absolute paths"
    )


# ---------------------------------------------------------------------------- execution
@pytest.fixture(scope="module")
def executed(tmp_path_factory) -> Callable[[str], tuple[Any, Path]]:
    """Each notebook executed once (lazily), with outputs under a temporary directory."""
    if not _kernel_available():
        pytest.skip("no Jupyter kernel named 'python3' (make installs it into the venv)")
    out = tmp_path_factory.mktemp("notebook_out")
    keep = (
        Path(os.environ["PIDPBC_EXECUTED_NOTEBOOKS"])
        if os.environ.get("PIDPBC_EXECUTED_NOTEBOOKS")
        else None
    )
    if keep:
        keep.mkdir(parents=True, exist_ok=True)
    cache: dict[str, Any] = {}

    def run(name: str) -> tuple[Any, Path]:
        if name not in cache:
            nb = _read(name)
            client = nbclient.NotebookClient(
                nb,
                timeout=CELL_TIMEOUT,
                kernel_name="python3",
                resources={"metadata": {"path": str(NOTEBOOK_DIR)}},
            )
            mp = pytest.MonkeyPatch()
            mp.setenv("PIDPBC_NOTEBOOK_OUT", str(out))
            mp.setenv("PIDPBC_NOTEBOOK_SMALL", "1")  # the small grids of notebooks that have them
            try:
                client.execute()
            finally:
                mp.undo()
            if keep:  # for the documentation build that follows (docs/conf.py)
                nbformat.write(nb, keep / f"{name}.ipynb")
            cache[name] = (nb, out / name)
        return cache[name]

    return run


def _streams(nb: Any, stream: str) -> str:
    return "".join(
        o.text
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.outputs
        if o.output_type == "stream" and o.name == stream
    )


def _summary(nb: Any) -> dict[str, Any]:
    cell = next(c for c in nb.cells if "summary" in c.metadata.get("tags", []))
    text = "".join(o.text for o in cell.outputs if o.output_type == "stream")
    return json.loads(text.strip().splitlines()[-1])


def _mime_count(nb: Any, mime: str) -> int:
    return sum(
        mime in o.get("data", {})
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.outputs
        if o.output_type in ("display_data", "execute_result")
    )


@pytest.mark.notebook
@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_notebook_executes_without_errors_or_warnings(executed, name):
    nb, out = executed(name)
    errors = [
        o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"
    ]
    assert not errors, f"{name}: {errors}"
    stderr = _streams(nb, "stderr")
    assert "Warning" not in stderr and "Traceback" not in stderr, f"{name}: {stderr}"
    assert _mime_count(nb, "image/png") >= 1, f"{name}: no figure was shown"
    assert out.is_dir() and any(out.glob("*.png")), f"{name}: wrote no figure to {out}"
    # the site shows these outputs (CI): no path of the machine that ran them
    assert str(out.parent) not in _streams(nb, "stdout"), f"{name} prints its output folder"


@pytest.mark.notebook
@pytest.mark.slow
def test_quickstart_results(executed):
    nb, out = executed("01_quickstart")
    s = _summary(nb)
    assert s["in_class"] and s["lyapunov_stable"] and s["status"] == "success"
    assert s["final_error"] < TOL_PAPER_FINAL
    assert all(0.0 < t < 5.0 for t in s["settling_times"]), s["settling_times"]
    assert s["wheel_final_error"] < TOL_PAPER_FINAL
    assert {"trajectory.png", "cart_pendulum_incline.html"} <= set(s["files"])
    # the report renders as a table, and the animation is shown without a server
    html = [
        o["data"]["text/html"]
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.outputs
        if "text/html" in o.get("data", {})
    ]
    assert any("<table>" in h and "A6" in h for h in html)
    assert any("<iframe srcdoc=" in h for h in html)
    page = (out / "cart_pendulum_incline.html").read_text(encoding="utf-8")
    assert "<script" in page and len(page) > 100_000, "the page inlines MeshCat's viewer"


@pytest.mark.notebook
@pytest.mark.slow
def test_sec62_notebook_results(executed):
    nb, out = executed("02_inclined_cart_pendulum")
    s = _summary(nb)
    assert max(s["variants_final_error"]) < TOL_PAPER_FINAL
    # z1(0) of eq. z10 without the shift: the cart rests k_e |s_a| / (K_I k_a) off
    s_a = -(0.44 + 0.14) * 9.81 * math.sin(math.radians(20.0))
    assert s["unshifted_offset"] == pytest.approx(-5.0 * s_a / (2.0 * 50.0), abs=1e-3)
    assert [len(s["sweeps"][k]) for k in ("ka", "ku", "ke")] == [4, 3, 3]
    for name, rows in s["sweeps"].items():
        for label, ts1, ts2, err in rows:
            assert math.isfinite(ts1) and math.isfinite(ts2), (name, label)
            assert err < 5e-3, (name, label, err)
    # the zeros of the correct K(q_u): -21.25 deg and 61.25 deg
    assert s["K_zeros_deg"] == pytest.approx([-21.25, 61.25], abs=0.01)
    assert {"sweep_ka.png", "sweep_ku.png", "sweep_ke.png", "K_typo.png"} <= {
        p.name for p in out.iterdir()
    }
    assert "docs/paper-notes.md" in "".join(c.source for c in nb.cells)


@pytest.mark.notebook
@pytest.mark.slow
def test_your_urdf_notebook_results(executed):
    nb, _ = executed("03_your_urdf")
    s = _summary(nb)
    assert s["in_class"] and s["final_error"] < 1e-4
    # check -> tune -> certify -> simulate with no hand-picked number: one tune_gains call
    # found the domain (the upright pendulum's sides stop at A5 or A7 short of +-90 deg,
    # where the coupling vanishes), the torque stayed within the URDF's 100 N over the
    # region, the run started in the certificate and lasted fifteen time constants of the
    # linearised loop
    assert s["decay_rate"] > 0.0
    assert set(s["domain_reasons"]) <= {"A5", "A7"} and len(s["domain_reasons"]) == 2
    lo, hi = s["domain"]
    assert -np.pi / 2 < lo[0] < 0.0 < hi[0] < np.pi / 2
    assert s["torque_limit"] == [100.0] and 0.0 < s["peak_torque"][0] <= 100.0
    assert s["q0_certified"] and 0.0 < s["region_fraction"] < 1.0
    assert s["t_final"] == pytest.approx(15.0 / s["decay_rate"], rel=1e-12)
    gains = dict(kv.split("=") for kv in s["gains"].split(","))
    assert set(gains) == {"ke", "ka", "ku", "KP", "KI", "KD"}
    assert "A3" in s["furuta_failed"]
    assert {"A3", "A4"} <= set(s["joint1_failed"])
    assert "A2" in s["joint2_failed"]
    stdout = _streams(nb, "stdout")
    assert "ActuationError: unknown actuated joint 'cart_slide'; valid joints are:" in stdout
    assert "NotInClassError: assumption A3 fails" in stdout


@pytest.mark.notebook
@pytest.mark.slow
def test_overhead_crane_notebook_results(executed):
    nb, _ = executed("04_overhead_crane")
    s = _summary(nb)
    tuned, guess = s["rows"]["tuned"], s["rows"]["first guess"]
    assert tuned["final_error"] < 1e-3 and tuned["settling_1cm"] < 10.0
    assert tuned["max_sway_deg"] < guess["max_sway_deg"]
    assert tuned["final_sway_deg"] < guess["final_sway_deg"]
    assert s["slowest"]["tuned"] < s["slowest"]["first guess"] < 0.0


@pytest.mark.notebook
@pytest.mark.slow
def test_linear_systems_notebook_results(executed):
    nb, _ = executed("05_linear_systems")
    s = _summary(nb)
    growth = s.pop("growth")
    assert growth["stable"] < 0.1 and growth["unstable"] > 5.0
    for label, r in s.items():
        assert r["eig_vs_roots"] < 1e-6, label
        assert r["eig_vs_printed"] > 1e-2, label
        assert r["hurwitz"] == (r["max_re"] < 0), label
    assert s["stable"]["hurwitz"] and not s["unstable"]["hurwitz"]


@pytest.mark.notebook
@pytest.mark.slow
def test_pidpbc_vs_lqr_notebook_results(executed):
    nb, out = executed("06_pidpbc_vs_lqr")
    s = _summary(nb)
    # the certificates do not lie: every certified grid point converged on the map
    assert s["region_in_basin"] == {"PID-PBC": True, "LQR": True}
    for model in ("incline", "crane"):
        rows = s[model]
        assert set(rows) == {"PID-PBC", "LQR"}, model
        for label, r in rows.items():
            assert 0.0 < r["region_fraction"] < 1.0, (model, label)
            assert 0.0 < r["basin_fraction"] <= 1.0, (model, label)
            # a certified region inside the domain, a basin on a grid reaching beyond it
            assert r["robust_runs"] == 4 * r["nominal_runs"], (model, label)
            assert set(r["robust_by_kind"]) == {"model", "noise", "saturation"}
    inc = s["incline"]
    # the tuned PID-PBC is faster than the untuned LQR on both models
    assert s["incline_decay"]["PID-PBC"] > s["incline_decay"]["LQR"] > 0
    assert s["crane_decay"]["PID-PBC"] > s["crane_decay"]["LQR"] > 0
    # the LQR's model-based holding torque leaves it off q* on a plant 20 % off; the
    # PID-PBC's law stops where K(q_u) is singular, so its basin on the grid is smaller
    assert inc["PID-PBC"]["robust_by_kind"]["model"] > inc["LQR"]["robust_by_kind"]["model"]
    assert inc["PID-PBC"]["basin_fraction"] < inc["LQR"]["basin_fraction"]
    assert s["crane"]["PID-PBC"]["nominal_converged"] == s["crane"]["PID-PBC"]["nominal_runs"]
    # the paper's Sec. 6.2 start: outside both certificates, reached by both
    for label, r in s["paper_start"].items():
        assert r["status"] == "success" and r["final_error"] < 1e-4, label
        assert r["certified"] is False, label
    assert {"basins_incline.png", "transients_incline.png", "basins_crane.png"} <= {
        p.name for p in out.iterdir()
    }


@pytest.mark.notebook
@pytest.mark.slow
def test_total_energy_shaping_notebook_results(executed):
    nb, out = executed("07_total_energy_shaping")
    s = _summary(nb)
    assert s["small"] is True
    # Sec. 6.2 from q(0) = (20 deg, -0.6 m): every controller converges, none needs 100 s
    rows = s["sec62"]
    assert {"PID-PBC (paper)", "PID-PBC (tuned)", "IDA-PBC"} <= set(rows)
    for label, r in rows.items():
        assert r["status"] == "success" and r["final error"] < 1e-6, label
        assert 0.0 < r["settling 2 % [s]"] <= r["settling 1e-3 [s]"] < 30.0, label
        assert r["peak |q_u| [deg]"] >= 20.0 - 1e-9 and r["peak |u| [N]"] > 0.0, label
    assert s["verdict_sec62"]["over_100_s"] is False
    for label, r in s["scenario"].items():
        assert r["status"] == "success" and r["error at 10 s"] < 5e-3, label
    # certified sets: non-empty, inside the box, and not lying on the basin grid
    assert s["certificates_hold"] is True
    for key, r in s["areas"].items():
        assert 0.0 < r["fraction"] < 1.0, key
    assert set(s["area_ratio_ida_pid"]) == {"cart_pendulum_incline", "inertia_wheel_pendulum"}
    # every admissible design of either method is Hurwitz; the PID-PBC sweep holds the
    # paper's gains, whose slowest pole is -2.17 1/s
    for method, r in s["poles"].items():
        assert r["designs"] >= 2 and r["max Re"] < 0.0, method
    assert s["poles"]["PID-PBC"]["best decay rate"] > 2.0
    assert {"sec62_transients.png", "basins.png", "poles.png"} <= {p.name for p in out.iterdir()}
    assert "docs/paper-notes.md" in "".join(c.source for c in nb.cells)
