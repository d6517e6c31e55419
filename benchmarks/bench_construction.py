"""Cost of constructing a PIDPBC, and of the check of its gains at q* (GainWarning).

``PIDPBC(robot, gains, q_star)`` checks, after the robot's class (A1-A4, A6, A8 on 64
samples), that the gains meet A5 and A7 at q* and leave no pole of the linearised loop in
the right half plane (a ``GainWarning`` otherwise). Internal constructions (the tuner's
candidates, ``with_setpoint``: the class report passed in) skip both. For the inclined
cart-pendulum, the overhead crane and the inertia-wheel pendulum with stabilising gains
the script prints, each as the minimum over ``--repeats`` repeats of the mean of
``--number`` calls:

1. a public construction (class check, gain check);
2. ``check_class=False`` (the gain check, no class check);
3. the internal path (``_report=``: neither);
4. the gain check alone (aim: <= 1 ms), and its share of 1.

Usage::

    python benchmarks/bench_construction.py [--repeats 5] [--number 50]
"""

from __future__ import annotations

import argparse
import warnings
from collections.abc import Sequence

import numpy as np
from _timing import mean_call

import pidpbc_pin as pp
from pidpbc_pin.gains import warn_if_not_stabilising

#: aim: the gain check's cost per public construction [s]
AIM_CHECK = 1e-3

CASES = (
    ("cart_pendulum_incline", pp.SEC_6_2.gains, (0.0, 0.0)),
    (
        "overhead_crane",
        pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07),
        (0.0, 0.0, 0.5, 0.3),
    ),
    (
        "inertia_wheel_pendulum",
        pp.Gains(ke=0.5, ka=0.5, ku=-20.0, KP=0.4, KI=2.0, KD=0.02),
        (0.0, 0.0),
    ),
)


def _measure(name: str, gains: pp.Gains, q: Sequence[float], number: int, repeats: int):
    """(public, check_class=False, internal, gain check alone) [s] for one robot."""
    robot = pp.load_model(name)
    q_star = np.array(q)
    with warnings.catch_warnings():
        warnings.simplefilter("error", pp.GainWarning)  # stabilising gains: none
        ctrl = pp.PIDPBC(robot, gains, q_star)
    report = ctrl.report
    return (
        mean_call(lambda: pp.PIDPBC(robot, gains, q_star), number, repeats),
        mean_call(lambda: pp.PIDPBC(robot, gains, q_star, check_class=False), number, repeats),
        mean_call(lambda: pp.PIDPBC(robot, gains, q_star, _report=report), number, repeats),
        mean_call(lambda: warn_if_not_stabilising(ctrl), number, repeats),
    )


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="timeit repeats (min is kept)")
    ap.add_argument("--number", type=int, default=50, help="calls per timeit repeat")
    args = ap.parse_args(argv)
    worst = 0.0
    print(f"{'robot':<24} {'public':>10} {'no class':>10} {'internal':>10} {'check':>10} share")
    for name, gains, q in CASES:
        public, no_class, internal, check = _measure(name, gains, q, args.number, args.repeats)
        worst = max(worst, check)
        print(
            f"{name:<24} {public * 1e3:8.3f}ms {no_class * 1e3:8.3f}ms "
            f"{internal * 1e3:8.3f}ms {check * 1e3:8.3f}ms {check / public:5.1%}"
        )
    print(f"slowest gain check: {worst * 1e3:.3f} ms (aim <= {AIM_CHECK * 1e3:g} ms)")
    return 0 if worst <= AIM_CHECK else 1


if __name__ == "__main__":
    raise SystemExit(main())
