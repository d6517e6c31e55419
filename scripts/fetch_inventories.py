"""Download the intersphinx inventories that the documentation links to, into docs/_inventories.

The documentation build never downloads anything (it runs without network, see
``docs/conf.py``): it links names of numpy, scipy, matplotlib, the standard library, pandas
and python-control only when their inventory ``docs/_inventories/<name>.inv`` is there. Run
this once on a machine with network, check the files in, and the next build links them.

Each file is checked to be a Sphinx inventory (version 2 header) before it replaces the old
one; a failed download leaves the old file as it was.

Usage::

    python scripts/fetch_inventories.py [--only numpy scipy ...]
"""

from __future__ import annotations

import argparse
import runpy
import sys
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "_inventories"
HEADER = b"# Sphinx inventory version 2"


def projects() -> dict[str, str]:
    """name -> documentation root URL, as docs/conf.py lists them."""
    return dict(runpy.run_path(str(ROOT / "docs" / "conf.py"))["_INVENTORIES"])


def fetch(name: str, url: str, out: Path = OUT, timeout: float = 30.0) -> Path:
    """Write ``<url>objects.inv`` to ``out/<name>.inv``; raise ValueError if it is not one."""
    with urllib.request.urlopen(url + "objects.inv", timeout=timeout) as response:
        data = response.read()
    if not data.startswith(HEADER):
        raise ValueError(f"{url}objects.inv is not a Sphinx inventory (starts {data[:40]!r})")
    out.mkdir(parents=True, exist_ok=True)
    target = out / f"{name}.inv"
    partial = target.with_suffix(".inv.part")
    partial.write_bytes(data)
    partial.replace(target)
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", help="project names (default: all of docs/conf.py)")
    args = parser.parse_args(argv)
    known = projects()
    names = args.only or list(known)
    unknown = sorted(set(names) - set(known))
    if unknown:
        parser.error(f"unknown projects {unknown}; known: {sorted(known)}")
    status = 0
    for name in names:
        try:
            path = fetch(name, known[name])
        except (OSError, ValueError) as exc:
            print(f"{name}: not fetched: {exc}", file=sys.stderr)
            status = 1
        else:
            print(f"{name}: {path.relative_to(ROOT)} ({path.stat().st_size} bytes)")
    return status


if __name__ == "__main__":
    sys.exit(main())
