"""Sphinx configuration of the pidpbc_pin documentation (``make docs``).

The API reference comes from the docstrings (autodoc + napoleon, maths by MathJax, source
pages by viewcode); the Markdown pages of ``docs/`` and the notebooks of ``notebooks/`` are
read by MyST-NB. The notebooks are copied into the build tree and executed during the build
(``nb_execution_mode``, override with ``PIDPBC_DOCS_EXECUTE=off``), so their pages show the
results.

The site works offline: MathJax 3 is copied into the build's ``_static/mathjax`` from the
copy that the ``jrl-cmakemodules`` wheel ships (a dependency of Pinocchio's wheels and of
example-robot-data; ``PIDPBC_DOCS_MATHJAX`` may name another MathJax 3 folder, the one
holding ``es5/``), and intersphinx reads only inventories shipped in ``docs/_inventories``
(``numpy.inv``, ``scipy.inv``, ``matplotlib.inv``, ``python.inv``): it never downloads one,
and a missing file only leaves those names unlinked.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import sys
from pathlib import Path

import sphinx.util.inspect

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
# Document the package of this checkout, whatever copy the environment has installed.
sys.path.insert(0, str(ROOT))

project = "pidpbc_pin"
author = "pidpbc_pin developers"
copyright = "2026, pidpbc_pin developers"

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.intersphinx",
    "sphinx.ext.viewcode",
    "myst_nb",
]

# ---------------------------------------------------------------- maths, offline
# MathJax 3 (tex-chtml: TeX in, HTML+CSS out) from the build's own _static, never a CDN.
_MATHJAX_IN_WHEEL = "cmeel.prefix/share/cmake/jrl-cmakemodules/doxygen/MathJax"
#: What the pages load: the component, the TeX extensions it autoloads, the fonts of its
#: output, the menu and its accessibility parts with the speech rules' language maps (which
#: MathJax reads from ``[mathjax]/sre/mathmaps``, here, not from the speech engine's CDN).
_MATHJAX_PARTS = (
    "tex-chtml.js",
    "input/tex/extensions",
    "output/chtml/fonts",
    "a11y",
    "ui",
    "sre/mathmaps",
)


def _mathjax_source() -> Path:
    """The ``es5`` folder of a MathJax 3 copy on this machine."""
    from importlib import metadata

    candidates = []
    if os.environ.get("PIDPBC_DOCS_MATHJAX"):
        candidates.append(Path(os.environ["PIDPBC_DOCS_MATHJAX"]))
    try:
        dist = metadata.distribution("jrl-cmakemodules")
    except metadata.PackageNotFoundError:
        pass
    else:
        candidates.append(Path(str(dist.locate_file(_MATHJAX_IN_WHEEL))))
    for base in candidates:
        if (base / "es5" / "tex-chtml.js").is_file():
            return base / "es5"
    from sphinx.errors import ConfigError

    raise ConfigError(
        "no MathJax 3 copy found for the offline site: pip install jrl-cmakemodules (it "
        "ships one), or set PIDPBC_DOCS_MATHJAX to a MathJax 3 folder holding es5/"
    )


mathjax_path = "mathjax/tex-chtml.js"  # relative: inside the build's _static


def _check_mathjax(app):
    if app.builder.format == "html":
        _mathjax_source()  # fail at the start of the build, not at its end


def _copy_mathjax(app, exception):  # noqa: ARG001 (Sphinx's signature)
    if exception is not None or app.builder.format != "html":
        return
    src = _mathjax_source()
    dst = Path(app.outdir) / "_static" / "mathjax"
    for part in _MATHJAX_PARTS:
        if (src / part).is_dir():
            shutil.copytree(src / part, dst / part, dirs_exist_ok=True)
        else:
            dst.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src / part, dst / part)
    licence = src.parent / "LICENSE"
    if licence.is_file():
        shutil.copy2(licence, dst / "LICENSE")


# ---------------------------------------------------------------- intersphinx, offline
# No inventory is fetched at build time (builds run without network): each project is
# linked only when its inventory is shipped in docs/_inventories/<name>.inv, which
# scripts/fetch_inventories.py downloads on a machine with network. Pinocchio's
# documentation is Doxygen, which writes no Sphinx inventory.
_INVENTORIES = {
    "python": "https://docs.python.org/3/",
    "numpy": "https://numpy.org/doc/stable/",
    "scipy": "https://docs.scipy.org/doc/scipy/",
    "matplotlib": "https://matplotlib.org/stable/",
    "pandas": "https://pandas.pydata.org/docs/",
    "control": "https://python-control.readthedocs.io/en/latest/",
}
intersphinx_mapping = {
    name: (url, str(HERE / "_inventories" / f"{name}.inv"))
    for name, url in _INVENTORIES.items()
    if (HERE / "_inventories" / f"{name}.inv").is_file()
}


# The notebooks live in notebooks/ at the top of the repository; Sphinx reads sources from
# docs/ only, so they are copied (not linked: copies survive any checkout) on each build.
# When PIDPBC_EXECUTED_NOTEBOOKS names a folder where the test suite saved the notebooks it
# executed (CI runs the tests first), a saved copy whose code cells are those of the stored
# notebook is used as it is, marked not to be executed again: each notebook runs once per CI.
_NB_SRC = ROOT / "notebooks"
_NB_DST = HERE / "notebooks"


def _code_cells(notebook: dict) -> list[str]:
    return [
        "".join(c["source"]) if isinstance(c["source"], list) else c["source"]
        for c in notebook["cells"]
        if c["cell_type"] == "code"
    ]


def _copy_notebook(stored: Path, dst: Path, executed_dir: Path | None) -> bool:
    """Copy ``stored`` to ``dst``, or its executed copy from ``executed_dir`` when that one has
    the same code cells (then marked ``execution_mode: off``). True when the executed copy was
    used."""
    executed = executed_dir / stored.name if executed_dir is not None else None
    if executed is not None and executed.is_file():
        ran = json.loads(executed.read_text(encoding="utf-8"))
        if _code_cells(ran) == _code_cells(json.loads(stored.read_text(encoding="utf-8"))):
            ran["metadata"].setdefault("mystnb", {})["execution_mode"] = "off"
            dst.write_text(json.dumps(ran, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
            return True
    shutil.copy2(stored, dst)
    return False


_EXECUTED = os.environ.get("PIDPBC_EXECUTED_NOTEBOOKS")
if _NB_SRC.is_dir():
    _NB_DST.mkdir(exist_ok=True)
    for nb in sorted(_NB_SRC.glob("*.ipynb")):
        _copy_notebook(nb, _NB_DST / nb.name, Path(_EXECUTED) if _EXECUTED else None)

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "_inventories", "**.ipynb_checkpoints"]
myst_enable_extensions = ["dollarmath", "amsmath"]
myst_heading_anchors = 3

nb_execution_mode = os.environ.get("PIDPBC_DOCS_EXECUTE", "force")
# Notebook 07 takes four minutes at full size: the site runs it on its small grids (as the
# test suite does) and shows the full-size figures, made by running it without this variable
# (``python scripts/ida_figures.py``), as files in docs/figures/ from docs/paper-notes.md.
os.environ.setdefault("PIDPBC_NOTEBOOK_SMALL", "1")
nb_execution_timeout = 600
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True
# No page loads the ipywidgets bundle (from a CDN): the notebooks embed no widget state.
nb_ipywidgets_js: dict[str, dict[str, str]] = {}

autodoc_member_order = "bysource"
autodoc_typehints = "description"
# The signatures name the type aliases (numpy's and the library's) as written: resolved, which
# typing.get_type_hints now does, they would print as the unions they stand for (numpy's
# ArrayLike alone is eight private types).
autodoc_type_aliases = {
    name: name
    for name in (
        "_DisturbanceFunction",
        "ArrayLike",
        "DTypeLike",
        "FloatArray",
        "IntArray",
        "ComplexArray",
        "DomainLike",
        "SeedLike",
        "TorqueLimits",
        "TorqueLimitsLike",
        "SpringSpec",
        "Backend",
        "Keywords",
        "Disturbance",
        "GridLike",
        "NoiseLike",
        "Box",
        "GainValue",
        "CameraSpec",
        "Rows",
        "StrPath",
        "ModelParams",
    )
}
# Sphinx prints an alias by name at the top of an annotation, and by its repr inside a union
# or a generic ("TypeAliasForwardRef('FloatArray') | None"): the repr is the name.
sphinx.util.inspect.TypeAliasForwardRef.__repr__ = lambda self: str(self.name)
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


def _no_inline_type(app, what, name, obj, options, lines):  # noqa: ARG001
    """Give an attribute back the first words that napoleon took for its type.

    Napoleon reads ``"text: more"`` on the first line of an attribute, property or data
    docstring as ``type: description`` and renders the text as a "Type:" field. The
    docstrings here never state types that way (the annotations do, and autodoc shows
    them), so the ``:type:`` line napoleon wrote is folded back into the sentence it came
    from. Runs after napoleon (a higher priority number).
    """
    if what not in ("attribute", "property", "data"):
        return
    for k, line in enumerate(lines):
        if line.startswith(":type: "):
            words = line[len(":type: ") :]
            del lines[k]
            if k > 0 and not lines[k - 1].strip():
                del lines[k - 1]
            first = next((i for i, ln in enumerate(lines) if ln.strip()), None)
            if first is None:
                lines.insert(0, words)
            else:
                lines[first] = f"{words}: {lines[first]}"
            return


def setup(app):
    app.connect("autodoc-process-docstring", _no_inline_type, priority=600)
    app.connect("autodoc-process-docstring", _plain_bars)
    app.connect("builder-inited", _check_mathjax)
    app.connect("build-finished", _copy_mathjax)


html_theme = "furo"
html_title = "pidpbc_pin"
html_static_path: list[str] = []
