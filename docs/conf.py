"""Sphinx configuration of the pidpbc_pin documentation (``make docs``).

The API reference comes from the docstrings (autodoc + napoleon, maths by MathJax); the
Markdown pages of ``docs/`` and the notebooks of ``notebooks/`` are read by MyST-NB. The
notebooks are copied into the build tree and executed during the build (``nb_execution_mode``,
override with ``PIDPBC_DOCS_EXECUTE=off``), so their pages show the results.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

project = "pidpbc_pin"
author = "pidpbc_pin developers"
copyright = "2026, pidpbc_pin developers"

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "myst_nb",
]

# The notebooks live in notebooks/ at the top of the repository; Sphinx reads sources from
# docs/ only, so they are copied (not linked: copies survive any checkout) on each build.
_NB_SRC = ROOT / "notebooks"
_NB_DST = HERE / "notebooks"
if _NB_SRC.is_dir():
    _NB_DST.mkdir(exist_ok=True)
    for nb in sorted(_NB_SRC.glob("*.ipynb")):
        shutil.copy2(nb, _NB_DST / nb.name)

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "**.ipynb_checkpoints"]
myst_enable_extensions = ["dollarmath", "amsmath"]
myst_heading_anchors = 3

nb_execution_mode = os.environ.get("PIDPBC_DOCS_EXECUTE", "force")
nb_execution_timeout = 600
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False

html_theme = "furo"
html_title = "pidpbc_pin"
html_static_path: list[str] = []
