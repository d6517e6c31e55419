"""What the package index and pip see: the licence file in the repository, the wheel and
the sdist; complete metadata (Project-URLs, classifiers, ``Typing :: Typed``); one version,
read from the metadata by ``pidpbc_pin.__version__``."""

from __future__ import annotations

import email
import importlib.metadata
import importlib.util
import json
import re
import shutil
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

import pidpbc_pin as pp

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser as a package
    tomllib = pytest.importorskip("tomli", reason="reading pyproject.toml needs tomli on 3.10")

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
PROJECT = PYPROJECT["project"]
REPOSITORY = "https://github.com/pidpbc-pin/pidpbc_pin"
URL_LABELS = ("Homepage", "Documentation", "Source", "Issues", "Changelog")


def _version_tuple(text: str) -> tuple[int, ...]:
    return tuple(int(x) for x in text.split("."))


# ---------------------------------------------------------------------------- source tree
def test_license_file_is_bsd_3_clause_of_the_developers():
    text = (REPO / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("BSD 3-Clause License")
    assert "Copyright (c) 2026, the pidpbc_pin developers" in text
    assert "3. Neither the name of the copyright holder" in text
    assert PROJECT["license"] == "BSD-3-Clause"
    assert PROJECT["license-files"] == ["LICENSE"]


def test_project_urls_point_at_the_repository():
    urls = PROJECT["urls"]
    assert tuple(urls) == URL_LABELS
    assert all(u.startswith(REPOSITORY) for u in urls.values()), urls
    assert urls["Issues"] == f"{REPOSITORY}/issues"
    assert urls["Changelog"].endswith("/CHANGELOG.md")


def test_classifiers_name_the_python_versions_typing_and_the_field():
    classifiers = PROJECT["classifiers"]
    assert "Typing :: Typed" in classifiers
    assert "Topic :: Scientific/Engineering" in classifiers
    floor = _version_tuple(PROJECT["requires-python"].removeprefix(">="))
    versions = [
        _version_tuple(c.rsplit(" ", 1)[1])
        for c in classifiers
        if re.fullmatch(r"Programming Language :: Python :: 3\.\d+", c)
    ]
    assert versions and min(versions) == floor, versions
    # PEP 639: the licence is the SPDX expression; setuptools >= 77 refuses a
    # "License ::" classifier next to it, so there is none
    assert not [c for c in classifiers if c.startswith("License ::")]
    assert (REPO / "pidpbc_pin" / "py.typed").is_file()


def test_the_version_is_the_release_the_changelog_holds():
    """The version is the newest section of CHANGELOG.md, or the release being prepared
    under [Unreleased], newer than every released section."""
    version = PROJECT["version"]
    assert re.fullmatch(r"\d+\.\d+\.\d+", version), version
    sections = re.findall(r"^## \[([^\]]+)\]", (REPO / "CHANGELOG.md").read_text(), re.M)
    released = [s for s in sections if s != "Unreleased"]
    if sections[0] == "Unreleased":
        assert all(_version_tuple(version) > _version_tuple(s) for s in released), released
    else:
        assert sections[0] == version, sections


def test_dunder_version_is_the_installed_metadata():
    assert pp.__version__ == importlib.metadata.version("pidpbc_pin")
    dist = importlib.metadata.distribution("pidpbc_pin")
    origin = json.loads(dist.read_text("direct_url.json") or "{}").get("url", "")
    if origin.removeprefix("file://") != str(REPO):
        pytest.skip(f"the installed pidpbc_pin is another checkout ({origin or 'a wheel'})")
    assert pp.__version__ == PROJECT["version"]


# ---------------------------------------------------------------------------- built files
def _source_copy(tmp_path: Path) -> Path:
    """What the build reads, copied (the build writes build/ and *.egg-info next to it)."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(REPO / name, src)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(REPO / "pidpbc_pin", src / "pidpbc_pin", ignore=ignore)
    shutil.copytree(REPO / "urdf", src / "urdf", ignore=ignore)
    return src


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("wheel")
    out = tmp / "dist"
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(out)]
        + ["--disable-pip-version-check", str(_source_copy(tmp))],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    (path,) = out.glob("pidpbc_pin-*.whl")
    return path


@pytest.mark.slow
def test_the_wheel_carries_the_license_and_the_metadata(wheel):
    version = PROJECT["version"]
    assert wheel.name == f"pidpbc_pin-{version}-py3-none-any.whl"
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        info = f"pidpbc_pin-{version}.dist-info"
        assert f"{info}/licenses/LICENSE" in names, sorted(n for n in names if "dist-info" in n)
        assert z.read(f"{info}/licenses/LICENSE") == (REPO / "LICENSE").read_bytes()
        assert "pidpbc_pin/py.typed" in names and "pidpbc_pin/__main__.py" in names
        meta = email.message_from_bytes(z.read(f"{info}/METADATA"))
        entry_points = z.read(f"{info}/entry_points.txt").decode()
    assert meta["Version"] == version
    assert meta["License-Expression"] == "BSD-3-Clause"
    assert meta.get_all("License-File") == ["LICENSE"]
    urls = dict(u.split(", ", 1) for u in meta.get_all("Project-URL"))
    assert urls == PROJECT["urls"]
    assert set(meta.get_all("Classifier")) == set(PROJECT["classifiers"])
    assert meta["Requires-Python"] == PROJECT["requires-python"]
    assert meta["Description-Content-Type"] == "text/markdown"
    assert "pidpbc = pidpbc_pin.cli:main" in entry_points


@pytest.mark.slow
@pytest.mark.skipif(
    importlib.util.find_spec("build") is None,
    reason="the sdist needs a PEP 517 front end (pip install build); pip builds wheels only",
)
def test_the_sdist_carries_the_license(tmp_path):
    out = tmp_path / "dist"
    proc = subprocess.run(
        [sys.executable, "-m", "build", "--sdist", "--outdir", str(out)]
        + [str(_source_copy(tmp_path))],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    (path,) = out.glob("pidpbc_pin-*.tar.gz")
    with tarfile.open(path) as tar:
        names = tar.getnames()
        root = f"pidpbc_pin-{PROJECT['version']}"
        assert f"{root}/LICENSE" in names
        member = tar.extractfile(f"{root}/LICENSE")
        assert member is not None and member.read() == (REPO / "LICENSE").read_bytes()
        pkg_info = tar.extractfile(f"{root}/PKG-INFO")
        assert pkg_info is not None
        assert "License-Expression: BSD-3-Clause" in pkg_info.read().decode()
