"""Wall time of the one-call tune, ``pp.tune_gains(robot, q_star)`` without a domain, on every
bundled model: the domain search (its probes and time), the whole call, and what it found
(domain, why each side stops, decay rate, peak torque over the certified region).

Goal: each call well under :data:`GOAL` seconds on 2 cores (the best of ``--repeats`` runs,
robust to other processes on the machine). All figures come from one run of this script.

Usage::

    python benchmarks/bench_tune.py [--repeats 1] [--models cart_pole ...]
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np
from _timing import best_run

import pidpbc_pin as pp

#: Seconds a default one-call tune of a bundled model should stay under.
GOAL = 30.0


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--models", nargs="+", default=list(pp.bundled_models()))
    args = ap.parse_args(argv)
    pp.tune_gains(pp.load_model("two_mass_spring"), np.zeros(2), maxiter=2)  # warm-up
    worst = 0.0
    print(
        f"{'model':26s} {'wall [s]':>9s} {'search [s]':>10s} {'probes':>6s} "
        f"{'decay [1/s]':>11s}  peak |tau|  domain and why"
    )
    for name in args.models:
        robot = pp.load_model(name)
        wall, res = best_run(lambda r=robot: pp.tune_gains(r, np.zeros(r.n)), args.repeats)
        worst = max(worst, wall)
        search = res.domain_search
        s = robot.s
        dom = ", ".join(
            f"{c} [{a:.3g}, {b:.3g}]"
            for c, a, b in zip(
                robot.coordinate_names[:s], res.domain[0][:s], res.domain[1][:s], strict=True
            )
        )
        print(
            f"{name:26s} {wall:9.2f} {search.wall_time:10.2f} {search.probes:6d} "
            f"{res.decay_rate:11.4g}  {np.array2string(res.peak_torque, precision=3)}  "
            f"{dom}; {search.reason()}"
        )
    ok = worst < GOAL
    print(f"slowest {worst:.1f} s: {'within' if ok else 'OVER'} the goal of {GOAL:g} s")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
