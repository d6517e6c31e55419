"""Cost of check_assumptions per sample, and how it grows with the number of DOF.

For example-robot-data models of increasing size, each with its first movable joint left
unactuated and every other joint actuated (s = 1, m = n - 1: the largest slices of dM/dq),
the script measures

* the checker's wall time per sample (best of ``--repeats`` runs, to be robust to other
  processes on the machine),
* the time per sample of ``Robot.mass_matrix_derivatives`` alone (n calls of Pinocchio's
  ``computeRNEADerivatives``), the dominant term,

prints a table, and fits the exponent p of ``cost ~ n^p`` by least squares on log-log over
the sizes with n >= ``--fit-from`` (small robots are dominated by fixed Python overhead).
All figures come from one run of this script.

Usage::

    python benchmarks/bench_checker.py [--repeats 3] [--budget 0.5] [--fit-from 6]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from example_robot_data import robots_loader

import pidpbc_pin as pp

#: Models in increasing size (all accepted by Robot: fixed base, no mimic joint).
MODELS = (
    "double_pendulum",
    "finger_edu",
    "ur5",
    "xarm7",
    "tiago_no_hand",
    "allegro_right_hand",
    "alex_nub_hands",
    "alex_sake_hands",
    "tiago",
    "tiago_dual",
)


def _robot(name: str) -> pp.Robot:
    """The model with its first movable joint unactuated and all others actuated."""
    loader = robots_loader.ROBOTS[name]
    rel = os.path.join(loader.path, loader.urdf_subpath, loader.urdf_filename)
    path = os.path.join(loader.model_path or robots_loader.getModelPath(rel), rel)
    joints = list(pin.buildModelFromUrdf(path).names)[1:]  # tree order, universe dropped
    return pp.Robot.from_example_robot_data(name, actuated=joints[1:])


def _best_per_sample(fn, samples: int, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(samples)
        best = min(best, (time.perf_counter() - t0) / samples)
    return best


def measure(name: str, repeats: int, budget: float) -> dict[str, float]:
    robot = _robot(name)
    pp.check_assumptions(robot, samples=2)  # warm-up
    t0 = time.perf_counter()
    pp.check_assumptions(robot, samples=4)
    estimate = (time.perf_counter() - t0) / 4
    samples = int(np.clip(budget / max(estimate, 1e-9), 8, 512))
    check = _best_per_sample(
        lambda k: pp.check_assumptions(robot, samples=k, seed=1), samples, repeats
    )
    lo, hi = robot.default_domain()
    Q = np.random.default_rng(1).uniform(lo, hi, size=(samples, robot.n))

    def derivatives(k: int) -> None:
        for q in Q[:k]:
            D = robot.mass_matrix_derivatives(q)
            del D

    dm = _best_per_sample(derivatives, samples, repeats)
    return {"n": robot.n, "s": robot.s, "m": robot.m, "samples": samples, "check": check, "dM": dm}


def fit_exponent(n: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    """Least-squares fit of log t = p log n + c; returns (p, c)."""
    p, c = np.polyfit(np.log(n), np.log(t), 1)
    return float(p), float(c)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--budget", type=float, default=0.5, help="target seconds per timed run [s]"
    )
    parser.add_argument("--fit-from", type=int, default=6, help="smallest n in the fit")
    parser.add_argument("--models", nargs="*", default=list(MODELS))
    args = parser.parse_args(argv)

    rows = []
    print(
        f"{'model':20s} {'n':>4s} {'s':>3s} {'m':>4s} {'samples':>7s} "
        f"{'check [ms/sample]':>18s} {'dM/dq alone [ms]':>17s} {'dM share':>8s}"
    )
    for name in args.models:
        try:
            r = measure(name, args.repeats, args.budget)
        except pp.PidPbcError as exc:  # a model the loader's physical checks refuse
            print(f"{name:20s} not loaded: {str(exc).splitlines()[0][:150]}", flush=True)
            continue
        rows.append((name, r))
        print(
            f"{name:20s} {r['n']:4d} {r['s']:3d} {r['m']:4d} {r['samples']:7d} "
            f"{r['check'] * 1e3:18.3f} {r['dM'] * 1e3:17.3f} {r['dM'] / r['check']:8.0%}",
            flush=True,
        )
    n = np.array([r["n"] for _, r in rows], dtype=float)
    t = np.array([r["check"] for _, r in rows])
    d = np.array([r["dM"] for _, r in rows])
    sel = n >= args.fit_from
    if np.count_nonzero(sel) >= 2:
        p, _ = fit_exponent(n[sel], t[sel])
        pd, _ = fit_exponent(n[sel], d[sel])
        print(
            f"\ngrowth over n >= {args.fit_from} ({int(sel.sum())} models, "
            f"n = {int(n[sel].min())}..{int(n[sel].max())}): check ~ n^{p:.2f}, "
            f"dM/dq alone ~ n^{pd:.2f}"
        )
    if len(n) >= 2:
        p_all, _ = fit_exponent(n, t)
        print(f"growth over all {len(n)} models: check ~ n^{p_all:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
