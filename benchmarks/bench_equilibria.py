"""Cost of the multi-start root find of eq. (25) [nabvu1] behind ``pp.equilibria``,
``pp.nearest_equilibrium`` and ``PIDPBC(..., "nearest")``.

For each bundled model (and the example-robot-data UR5 with two joints actuated, s = 4, where
the starts are Latin-hypercube samples), the script reports the wall time of
``pp.equilibria(robot)`` (best of ``--repeats``, after one warm-up call that imports scipy),
the number of gradient evaluations and the time per evaluation, the number of equilibria by
type, the largest residual |grad V_u(q_u*)| and the time of ``pp.nearest_equilibrium`` from
q = 0. Aim: a listing under 50 ms for s <= 2 (a set-point choice costs less than the class
check that ``PIDPBC`` runs on construction).

Usage::

    python benchmarks/bench_equilibria.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from collections.abc import Sequence

import numpy as np
from _timing import best_run

import pidpbc_pin as pp

#: aim for the listing of a robot with s <= 2 [s]
AIM_LISTING = 0.05


def _robots() -> list[pp.Robot]:
    robots = [pp.load_model(name) for name in pp.bundled_models()]
    try:
        robots.append(
            pp.Robot.from_example_robot_data(
                "ur5", actuated=["shoulder_pan_joint", "wrist_3_joint"]
            )
        )
    except pp.PidPbcError as exc:  # pragma: no cover - example-robot-data missing
        print(f"(no UR5: {exc})")
    return robots


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    ok = True
    head = f"{'robot':<26} {'s':>2} {'list [ms]':>9} {'evals':>6} {'us/eval':>8} "
    print(head + f"{'nearest [ms]':>12}  {'max residual':>12}  equilibria")
    for robot in _robots():
        pp.equilibria(robot)  # warm-up: scipy.optimize is imported by the first root find
        wall, table = best_run(lambda r=robot: pp.equilibria(r), args.repeats)
        near, _ = best_run(lambda r=robot: pp.nearest_equilibrium(r, np.zeros(r.n)), args.repeats)
        kinds = Counter(e.label for e in table)
        worst = max((e.residual for e in table), default=float("nan"))
        print(
            f"{robot.name:<26} {robot.s:>2} {wall * 1e3:>9.1f} {table.evaluations:>6} "
            f"{wall / table.evaluations * 1e6:>8.1f} {near * 1e3:>12.1f}  {worst:>12.2g}  "
            + ", ".join(f"{k} x{v}" for k, v in kinds.items())
        )
        if robot.s <= 2 and wall > AIM_LISTING:
            ok = False
    print(f"aim: listing <= {AIM_LISTING * 1e3:g} ms for s <= 2: {'met' if ok else 'NOT met'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
