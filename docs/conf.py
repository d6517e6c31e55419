"""Sphinx configuration of the pidpbc_pin documentation (``make docs``).

The API reference comes from the docstrings (autodoc + napoleon, maths by MathJax); the
Markdown pages of ``docs/`` and the notebooks of ``notebooks/`` are read by MyST-NB. The
notebooks are copied into the build tree and executed during the build (``nb_execution_mode``,
override with ``PIDPBC_DOCS_EXECUTE=off``), so their pages show the results.
"""

from __future__ import annotations

import os
import re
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
# Each object is documented once, in the module that defines it (the packages' __all__
# re-export names from their submodules and from errors.py).
autodoc_default_options = {"members": True, "show-inheritance": True, "ignore-module-all": True}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
# "Attributes:" sections as fields of the class, so that an attribute also annotated in
# __init__ is not described twice.
napoleon_use_ivar = True

# The docstrings are written for help() as much as for this site: plain-text |x| (a norm, an
# absolute value) is not a reStructuredText substitution here. Outside maths and literals,
# such bars are escaped before the docstring is parsed.
_BARS = re.compile(r"(?<![\\|`])\|(?=[^\s|])([^|`\n]*?[^\s|\\])\|(?![_|`])")
_LITERAL = re.compile(r"(``.*?``|:math:`[^`]*`|`[^`]*`)")


def _escape_bars(line: str) -> str:
    parts = _LITERAL.split(line)
    for i in range(0, len(parts), 2):  # even parts lie outside literals and roles
        parts[i] = _BARS.sub(lambda m: "\\|" + m.group(1) + "\\|", parts[i])
    return "".join(parts)


def _plain_bars(app, what, name, obj, options, lines):  # noqa: ARG001 (Sphinx's signature)
    math_indent = None
    for k, line in enumerate(lines):
        indent = len(line) - len(line.lstrip())
        if math_indent is not None:
            if not line.strip() or indent > math_indent:
                continue
            math_indent = None
        if line.lstrip().startswith(".. math::"):
            math_indent = indent
            continue
        lines[k] = _escape_bars(line)


def setup(app):
    app.connect("autodoc-process-docstring", _plain_bars)

html_theme = "furo"
html_title = "pidpbc_pin"
html_static_path: list[str] = []
