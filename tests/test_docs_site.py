"""The built documentation site works offline and reads as sentences.

The HTML site (``make docs``; CI builds it after the tests) must load nothing from outside:
no page or stylesheet names a CDN or any external script, stylesheet, font or image, and the
MathJax it loads is the copy in its own ``_static``. No API field renders a sentence
fragment as "Type:" (napoleon's reading of ``text: more`` on an attribute's first line).
The site also has the source pages (viewcode), the changelog and the benchmarks page.

The site is the one in ``PIDPBC_DOCS_HTML`` or ``docs/_build/html`` when it is newer than
every source of the docs; otherwise it is built here (notebooks not executed), which takes
about a minute.
"""

from __future__ import annotations

import json
import os
import re
import runpy
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

#: Hosts of content delivery networks: none may appear in a page or stylesheet.
CDN = re.compile(r"cdn\.|jsdelivr|unpkg\.com|cdnjs|googleapis|gstatic|bootstrapcdn", re.I)
#: Attributes that make a browser fetch something (links to read elsewhere are fine).
FETCHING = re.compile(
    r"<(script|img|iframe|source|embed|audio|video)\b[^>]*\bsrc=\"(https?:)?//[^\"]*\""
    r"|<link\b[^>]*\bhref=\"(https?:)?//[^\"]*\"[^>]*>",
    re.I,
)
CSS_FETCH = re.compile(r"(@import|url\()\s*[\"']?(https?:)?//", re.I)
TYPE_FIELD = re.compile(r">Type<span class=\"colon\">:</span></dt>")


def _sources_mtime() -> float:
    files = [p for p in DOCS.rglob("*") if p.is_file() and "_build" not in p.parts]
    files += [*(ROOT / "pidpbc_pin").rglob("*.py"), ROOT / "CHANGELOG.md"]
    return max(p.stat().st_mtime for p in files)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    given = os.environ.get("PIDPBC_DOCS_HTML")
    if given:
        return Path(given)
    built = DOCS / "_build" / "html"
    if (built / "index.html").is_file() and built.stat().st_mtime >= _sources_mtime():
        return built
    for module in ("sphinx", "myst_nb", "furo"):
        pytest.importorskip(module, reason="the docs extra (pip install '.[docs]')")
    out = tmp_path_factory.mktemp("html")
    env = {**os.environ, "PIDPBC_DOCS_EXECUTE": "off"}
    cmd = [sys.executable, "-m", "sphinx", "-E", "-W", "--keep-going", "-q", "-b", "html"]
    done = subprocess.run(
        [*cmd, str(DOCS), str(out)], env=env, capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return out


def _pages(site: Path) -> list[Path]:
    pages = sorted(site.rglob("*.html"))
    assert len(pages) > 20, f"only {len(pages)} pages in {site}"
    return pages


@pytest.mark.slow
def test_no_page_or_stylesheet_fetches_from_outside(site):
    offenders = []
    for page in _pages(site):
        text = page.read_text(encoding="utf-8")
        offenders += [
            f"{page.relative_to(site)}: {m.group(0)[:120]}" for m in FETCHING.finditer(text)
        ]
        offenders += [f"{page.relative_to(site)}: CDN {m.group(0)}" for m in CDN.finditer(text)]
    for css in site.rglob("*.css"):
        text = css.read_text(encoding="utf-8", errors="replace")
        if CSS_FETCH.search(text) or CDN.search(text):
            offenders.append(f"{css.relative_to(site)} fetches from outside")
    assert not offenders, "\n".join(offenders[:20])


@pytest.mark.slow
def test_mathjax_is_the_sites_own_copy(site):
    page = (site / "api" / "robot.html").read_text(encoding="utf-8")
    scripts = re.findall(r"<script[^>]*src=\"([^\"]*mathjax[^\"]*)\"", page, re.I)
    assert [src.split("?")[0] for src in scripts] == ["../_static/mathjax/tex-chtml.js"], scripts
    mathjax = site / "_static" / "mathjax"
    assert (mathjax / "tex-chtml.js").stat().st_size > 500_000
    assert list((mathjax / "output" / "chtml" / "fonts").rglob("*.woff")), "no CHTML fonts"
    extensions = mathjax / "input" / "tex" / "extensions"
    assert list(extensions.glob("*.js")), "no TeX extensions to autoload"
    assert r"\(" in page or "\\[" in page, "the robot page has maths to render"


@pytest.mark.slow
def test_no_api_field_renders_a_fragment_as_its_type(site):
    found = {}
    for page in _pages(site):
        count = len(TYPE_FIELD.findall(page.read_text(encoding="utf-8")))
        if count:
            found[str(page.relative_to(site))] = count
    assert not found, f"'Type:' fields: {found}"
    # the words napoleon took for a type are back in their sentence
    text = (site / "api" / "gains.html").read_text(encoding="utf-8")
    assert re.search(r"A5 in .{0,400}check_gains.{0,400}min", text, re.S)


@pytest.mark.slow
def test_source_pages_changelog_and_benchmarks_are_in_the_site(site):
    assert (site / "_modules" / "pidpbc_pin" / "robot.html").is_file(), "viewcode pages"
    robot = (site / "api" / "robot.html").read_text(encoding="utf-8")
    assert "_modules/pidpbc_pin/robot.html" in robot, "no [source] link"
    changelog = (site / "changelog.html").read_text(encoding="utf-8")
    assert "Unreleased" in changelog and "Keep a Changelog" in changelog
    bench = (site / "benchmarks.html").read_text(encoding="utf-8")
    assert "one torque evaluation" in bench and "<table" in bench


def _conf() -> dict:
    """docs/conf.py, run (it imports Sphinx: the docs extra)."""
    pytest.importorskip("sphinx", reason="the docs extra (pip install '.[docs]')")
    return runpy.run_path(str(DOCS / "conf.py"))


def test_conf_reads_local_inventories_only_and_finds_mathjax():
    conf = _conf()
    for name, (url, inventory) in conf["intersphinx_mapping"].items():
        assert url.startswith("https://"), name
        assert inventory is not None and Path(inventory).is_file(), (
            f"{name}: intersphinx would download {url}objects.inv at build time"
        )
    assert not conf["mathjax_path"].startswith(("http", "//")), conf["mathjax_path"]
    if "sphinx" in sys.modules or _importable("sphinx"):
        assert (conf["_mathjax_source"]() / "tex-chtml.js").is_file()


def test_napoleon_type_is_folded_back_into_the_sentence():
    conf = _conf()
    lines = ["min det K over the samples.", "", ":type: A5 in PIDPBC.check_gains()"]
    conf["_no_inline_type"](None, "data", "x", None, {}, lines)
    assert lines == ["A5 in PIDPBC.check_gains(): min det K over the samples."]
    method = ["Returns x.", "", ":type: kept"]
    conf["_no_inline_type"](None, "method", "f", None, {}, method)
    assert method == ["Returns x.", "", ":type: kept"], "only attributes, properties, data"


def _importable(name: str) -> bool:
    try:
        __import__(name)
    except ImportError:
        return False
    return True


def test_ecosystem_page_runs(tmp_path, monkeypatch):
    pytest.importorskip("pandas")
    pytest.importorskip("control")
    text = (DOCS / "ecosystem.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 3
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {}
    for block in blocks:
        exec(compile(block, "docs/ecosystem.md", "exec"), namespace)  # noqa: S102
    assert (tmp_path / "composed.png").stat().st_size > 10_000
    resp, ref = namespace["resp"], namespace["ref"]
    assert abs(resp.outputs[:2].T - ref.q).max() < 1e-9, "the page's claim of agreement"


@pytest.mark.slow
@pytest.mark.browser
def test_maths_render_offline_in_a_browser(site, tmp_path):
    """Headless Chromium, with no network, typesets the maths of an API page from the file."""
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("headless Chromium not found on PATH (apt-get install chromium)")
    page = site / "api" / "robot.html"
    maths = len(re.findall(r"\\\(|\\\[", page.read_text(encoding="utf-8")))
    assert maths > 10, "the robot page has maths to render"
    done = subprocess.run(
        [
            chromium,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--proxy-server=127.0.0.1:9",  # any request to the network fails
            f"--user-data-dir={tmp_path}",
            "--virtual-time-budget=15000",
            "--dump-dom",
            page.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    dom = done.stdout
    rendered = dom.count("<mjx-container")
    assert rendered >= maths, f"{rendered} of {maths} formulas typeset"
    assert "<mjx-merror" not in dom, "MathJax reported a TeX error"


def test_fetch_inventories_writes_checked_files(tmp_path, monkeypatch):
    """scripts/fetch_inventories.py, with the network replaced by two canned answers."""
    pytest.importorskip("sphinx", reason="the docs extra (pip install '.[docs]')")
    import io
    import urllib.request

    fetcher = runpy.run_path(str(ROOT / "scripts" / "fetch_inventories.py"))
    answers = {
        "https://numpy.org/doc/stable/objects.inv": b"# Sphinx inventory version 2\n# x",
        "https://bad.example/objects.inv": b"<html>not found</html>",
    }
    monkeypatch.setattr(urllib.request, "urlopen", lambda url, timeout: io.BytesIO(answers[url]))
    path = fetcher["fetch"]("numpy", "https://numpy.org/doc/stable/", tmp_path)
    assert path == tmp_path / "numpy.inv" and path.read_bytes() == answers[next(iter(answers))]
    with pytest.raises(ValueError, match="not a Sphinx inventory"):
        fetcher["fetch"]("bad", "https://bad.example/", tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["numpy.inv"]
    assert {"numpy", "scipy", "matplotlib", "python"} <= set(fetcher["projects"]())


def test_conf_uses_an_executed_notebook_only_when_its_code_is_the_stored_code(tmp_path):
    copy = _conf()["_copy_notebook"]
    stored, executed, dst = tmp_path / "nb.ipynb", tmp_path / "ran", tmp_path / "out.ipynb"
    executed.mkdir()
    cell = {"cell_type": "code", "source": ["x = 1\n", "x"], "metadata": {}, "outputs": []}
    nb = {"cells": [cell], "metadata": {}, "nbformat": 4, "nbformat_minor": 5}
    stored.write_text(json.dumps(nb), encoding="utf-8")
    ran = json.loads(json.dumps(nb))
    ran["cells"][0]["source"] = "x = 1\nx"  # nbformat writes sources as one string
    ran["cells"][0]["outputs"] = [{"output_type": "execute_result", "data": {"text/plain": "1"}}]
    (executed / "nb.ipynb").write_text(json.dumps(ran), encoding="utf-8")

    assert copy(stored, dst, executed) is True
    got = json.loads(dst.read_text(encoding="utf-8"))
    assert got["cells"][0]["outputs"] and got["metadata"]["mystnb"]["execution_mode"] == "off"

    ran["cells"][0]["source"] = "x = 2\nx"  # the notebook changed since it was executed
    (executed / "nb.ipynb").write_text(json.dumps(ran), encoding="utf-8")
    assert copy(stored, dst, executed) is False
    assert json.loads(dst.read_text(encoding="utf-8")) == nb
    assert copy(stored, dst, None) is False
