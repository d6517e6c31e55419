"""Run one benchmark script on today's tree and on an earlier commit, in interleaved rounds,
so that both see the same machine load (ratios within one run, as every figure here).

    python benchmarks/bench_against.py bench_discrete.py               # against 5920501
    python benchmarks/bench_against.py bench_controller.py --rev HEAD~5 --rounds 3

The earlier tree is exported with ``git archive`` into a temporary folder and imported from
there (``PYTHONPATH``); each side runs its own version of the script, so a script whose
options changed still runs on both. The first round of the earlier tree also compiles its
Numba kernels (a cold cache): it is run once before the rounds that count, and its output
dropped. Every line of each round is printed under its side's name."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tarfile
import tempfile
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: the tree before the law was written once (the figures of ``_baseline.BEFORE``)
DEFAULT_REV = "5920501"


def _export(rev: str, into: Path) -> Path:
    archive = into / "tree.tar"
    with archive.open("wb") as out:
        subprocess.run(["git", "-C", str(ROOT), "archive", rev], stdout=out, check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(into / "tree", filter="data")
    return into / "tree"


def _run(tree: Path, script: str, args: Sequence[str]) -> str:
    env = dict(os.environ, PYTHONPATH=str(tree))
    proc = subprocess.run(
        [sys.executable, str(tree / "benchmarks" / script), *args],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    return proc.stdout + (f"(exit {proc.returncode})\n{proc.stderr}" if proc.returncode else "")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("script", help="a script of benchmarks/, e.g. bench_discrete.py")
    ap.add_argument("--rev", default=DEFAULT_REV, help="the earlier commit (default: %(default)s)")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds (default: 2)")
    ap.add_argument("args", nargs="*", help="arguments of the script (after --)")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        before = _export(a.rev, Path(tmp))
        _run(before, a.script, a.args)  # warms the earlier tree's Numba cache
        for k in range(a.rounds):
            for name, tree in ((a.rev, before), ("today", ROOT)):
                print(f"===== round {k + 1}, {name}")
                print(_run(tree, a.script, a.args), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
