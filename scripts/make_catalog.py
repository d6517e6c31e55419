"""Run every example-robot-data model through Robot and check_assumptions; write docs/catalog.md.

For each loader name in ``example_robot_data.robots_loader.ROBOTS`` the script

1. reads the model's size (nq, nv) from Pinocchio directly (``buildModelFromUrdf``, with the
   free-flyer root joint the loader adds, no geometry), so that models the library rejects
   still get their size;
2. loads it with ``Robot.from_example_robot_data(name, actuated=[first joint])``, the first
   movable joint of the kinematic tree (Pinocchio's depth-first order, after the free-flyer
   when there is one) being the one actuated joint;
3. runs ``check_assumptions`` on ``--samples`` seeded samples of the default domain.

The verdict is "in class" (A1-A4 and A6 hold), "not in class" with the failing assumptions,
or "rejected" with the :class:`~pidpbc_pin.PidPbcError` subclass and its message. Any other
exception is a bug in the library: it is reported as such and the script exits with status 1.

Usage::

    python scripts/make_catalog.py [--samples 32] [--seed 0] [--out docs/catalog.md]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pinocchio as pin
from example_robot_data import robots_loader

import pidpbc_pin as pp
from pidpbc_pin.assumptions import IN_CLASS

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "docs" / "catalog.md"
DEFAULT_SAMPLES = 32
DEFAULT_SEED = 0


@dataclass(frozen=True)
class Entry:
    """One row of the catalog.

    Attributes:
        name: loader name.
        nq, nv: Pinocchio configuration and velocity sizes (``None`` when Pinocchio cannot
            read the model description).
        actuated: the actuated joint chosen, or ``None`` when the model has no movable joint
            besides a free-flyer.
        status: "in class", "not in class", "rejected" or "bug".
        failed: assumptions that fail (A1-A4, A6 for the verdict; A8, A9 listed apart).
        error: exception class name for "rejected" / "bug".
        message: exception message, or the A8/A9 summary for checked models.
        seconds: wall time of loading and checking [s].
    """

    name: str
    nq: int | None
    nv: int | None
    actuated: str | None
    status: str
    failed: tuple[str, ...] = ()
    error: str = ""
    message: str = ""
    seconds: float = 0.0

    @property
    def verdict(self) -> str:
        """The verdict column of docs/catalog.md."""
        if self.status == "in class":
            return "in class"
        if self.status == "not in class":
            return "not in class (" + ", ".join(self.failed) + ")"
        return f"{self.status}: {self.error}"


def _pinocchio_size(loader: type) -> tuple[int | None, int | None, str | None]:
    """(nq, nv, first movable joint) read by Pinocchio from the model's URDF."""
    if not loader.urdf_filename:
        return None, None, None
    rel = os.path.join(loader.path, loader.urdf_subpath, loader.urdf_filename)
    model_path = loader.model_path or robots_loader.getModelPath(rel)
    path = os.path.join(model_path, rel)
    try:
        if loader.free_flyer:
            model = pin.buildModelFromUrdf(path, pin.JointModelFreeFlyer())
        else:
            model = pin.buildModelFromUrdf(path)
    except Exception:  # the library reports why when it loads the model itself
        return None, None, None
    first = 2 if loader.free_flyer else 1
    actuated = model.names[first] if model.njoints > first else None
    return int(model.nq), int(model.nv), actuated


def catalog_entry(name: str, samples: int = DEFAULT_SAMPLES, seed: int = DEFAULT_SEED) -> Entry:
    """Load and check one example-robot-data model; never raises for a PidPbcError."""
    loader = robots_loader.ROBOTS[name]
    nq, nv, actuated = _pinocchio_size(loader)
    t0 = time.perf_counter()
    try:
        robot = pp.Robot.from_example_robot_data(name, actuated=[actuated] if actuated else [])
        report = pp.check_assumptions(robot, samples=samples, seed=seed)
    except pp.PidPbcError as exc:
        # URDFError keeps the cause apart from the file path, which is machine-specific.
        message = getattr(exc, "reason", None) or str(exc)
        return Entry(
            name,
            nq,
            nv,
            actuated,
            "rejected",
            error=type(exc).__name__,
            message=message,
            seconds=time.perf_counter() - t0,
        )
    except Exception as exc:  # a bug in the library: reported, never hidden
        return Entry(
            name,
            nq,
            nv,
            actuated,
            "bug",
            error=type(exc).__name__,
            message=str(exc),
            seconds=time.perf_counter() - t0,
        )
    failed = tuple(a for a in IN_CLASS if not report[a].holds)
    others = "; ".join(f"{a} {'holds' if report[a].holds else 'fails'}" for a in ("A8", "A9"))
    return Entry(
        name,
        nq,
        nv,
        actuated,
        "not in class" if failed else "in class",
        failed=failed,
        message=f"n = {robot.n} (s = {robot.s}, m = {robot.m}); {others}",
        seconds=time.perf_counter() - t0,
    )


def catalog(samples: int = DEFAULT_SAMPLES, seed: int = DEFAULT_SEED) -> list[Entry]:
    """Every example-robot-data model, sorted by name."""
    return [catalog_entry(name, samples, seed) for name in sorted(robots_loader.ROBOTS)]


#: Phrases of the library's rejection messages, to summarise the causes in the counts.
_CAUSES = (
    ("floating base", "floating base"),
    ("mimic joint", "mimic joint"),
    ("only as SDF", "SDF only"),
    ("inertia matrix is singular", "singular inertia"),
    ("triangle inequality", "non-physical inertia"),
    ("not positive semi-definite", "non-physical inertia"),
)


def _cause(message: str) -> str:
    for phrase, label in _CAUSES:
        if phrase in message:
            return label
    return "other"


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def render(entries: Sequence[Entry], samples: int, seed: int) -> str:
    """The Markdown text of docs/catalog.md."""
    status = Counter(e.status for e in entries)
    errors = Counter(e.error for e in entries if e.status == "rejected")
    failures = Counter(a for e in entries for a in e.failed)
    lines = [
        "# Catalog: example-robot-data models against the PID-PBC class",
        "",
        "Generated by `python scripts/make_catalog.py` (do not edit by hand). Every model of "
        "`example_robot_data.robots_loader.ROBOTS` is loaded with "
        "`pp.Robot.from_example_robot_data(name, actuated=[first joint])`, the first movable "
        "joint of the kinematic tree being the only actuated one, and checked with "
        f"`pp.check_assumptions(robot, samples={samples}, seed={seed})` on the default domain "
        "(joint limits). *In class* means A1-A4 and A6 hold on the samples (evidence, not a "
        "proof); *rejected* means the library refused the model, with the error it raised. "
        "nq and nv are read from Pinocchio directly (with the free-flyer the loader adds).",
        "",
        "With a single actuated joint at the root of the tree, A2 always holds (moving the "
        "first joint, attached to the fixed base, moves its subtree rigidly, which leaves M "
        "unchanged), so the verdict "
        "turns on A3 (m_aa, the inertia seen by the first joint, constant), A4 and A6.",
        "",
        "## Counts",
        "",
        f"- models: {len(entries)}",
        f"- in class: {status['in class']}",
        f"- not in class: {status['not in class']}"
        + (
            " (failing: " + ", ".join(f"{a} {failures[a]}" for a in IN_CLASS if failures[a]) + ")"
            if failures
            else ""
        ),
        f"- rejected: {status['rejected']}"
        + (" (" + ", ".join(f"{k} {v}" for k, v in sorted(errors.items())) + ")" if errors else ""),
    ]
    causes = Counter(_cause(e.message) for e in entries if e.status == "rejected")
    for label, count in causes.most_common():
        lines.append(f"  - {label}: {count}")
    if status["bug"]:
        lines.append(f"- **library bugs (exceptions other than PidPbcError): {status['bug']}**")
    lines += [
        "",
        "## Models",
        "",
        "| model | nq | nv | actuated | verdict | details |",
        "| --- | ---: | ---: | --- | --- | --- |",
    ]
    for e in entries:
        lines.append(
            "| "
            + " | ".join(
                _cell(x)
                for x in (
                    f"`{e.name}`",
                    "-" if e.nq is None else e.nq,
                    "-" if e.nv is None else e.nv,
                    f"`{e.actuated}`" if e.actuated else "-",
                    e.verdict,
                    e.message,
                )
            )
            + " |"
        )
    lines.append("")
    return "\n".join(lines)


def parse_verdicts(text: str) -> dict[str, str]:
    """Model name -> verdict column, read back from a rendered catalog."""
    out = {}
    for line in text.splitlines():
        if not line.startswith("| `"):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
        out[cells[0].strip("`")] = cells[4]
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=DEFAULT_SAMPLES)
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED)
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    entries = []
    for name in sorted(robots_loader.ROBOTS):
        e = catalog_entry(name, args.samples, args.seed)
        entries.append(e)
        print(f"{name:28s} {e.verdict:40s} {e.seconds:6.2f} s", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(render(entries, args.samples, args.seed), encoding="utf-8")
    bugs = [e for e in entries if e.status == "bug"]
    print(f"wrote {args.out} ({len(entries)} models, {time.perf_counter() - t0:.1f} s)")
    for e in bugs:
        print(f"BUG {e.name}: {e.error}: {e.message}", file=sys.stderr)
    return 1 if bugs else 0


if __name__ == "__main__":
    sys.exit(main())
