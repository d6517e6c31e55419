"""Run notebook 07 (total energy shaping) at full size and copy its three figures into
docs/figures/, where docs/paper-notes.md shows them (the site runs the notebook on its small
grids: at full size it takes about four minutes on two cores).

    python scripts/ida_figures.py
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import nbclient
import nbformat

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "07_total_energy_shaping.ipynb"
FIGURES = {
    "sec62_transients.png": "ida_sec62_transients.png",
    "basins.png": "ida_basins.png",
    "poles.png": "ida_poles.png",
}


def main() -> int:
    with tempfile.TemporaryDirectory() as out:
        env = {k: v for k, v in os.environ.items() if k != "PIDPBC_NOTEBOOK_SMALL"}
        env["PIDPBC_NOTEBOOK_OUT"] = out
        os.environ.clear()
        os.environ.update(env)
        nb = nbformat.read(NOTEBOOK, as_version=4)
        client = nbclient.NotebookClient(
            nb, timeout=1800, kernel_name="python3", resources={"metadata": {"path": str(ROOT)}}
        )
        client.execute()
        made = Path(out) / NOTEBOOK.stem
        for src, dst in FIGURES.items():
            shutil.copy2(made / src, ROOT / "docs" / "figures" / dst)
            print(f"docs/figures/{dst}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
