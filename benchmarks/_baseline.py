"""The figures behind the speed aims of the release, as measured before the law was written
once (the tree at commit 5920501, CHANGELOG's "Measured" section of that time: ranges over
runs on the same shared 2-core machine). Each benchmark prints its figure of today beside
the one here, so that a change can be read against where it started."""

from __future__ import annotations

#: key: (what is measured, the figure before, the aim)
BEFORE: dict[str, tuple[str, str, str]] = {
    "torque": (
        "one torque over its Pinocchio calls (plain pip install / make)",
        "3.17-3.36 / 3.14-3.53",
        "<= 4",
    ),
    "closed_loop": (
        "closed loop, 2 samples, over a bare solve_ivp(DOP853) on the same calls",
        "0.64-0.68",
        "<= 1",
    ),
    "sampled": (
        "sampled data at 1 kHz over a bare MuJoCo loop under the same law",
        "1.39-1.71",
        "<= 2",
    ),
    "batch": (
        "10^4 ten-second runs on 2 cores, measured rate [min] (joblib / Dask)",
        "0.91-1.07 / 0.99-1.34 (1.04-1.92 / 1.53-1.91 on a loaded machine)",
        "<= 2",
    ),
    "discrete": (
        "discrete stepper, one unsaturated step [us] (2 DOF / crane)",
        "8.0-8.3 / 8.9-9.4",
        "<= 10",
    ),
}


def beside(key: str, now: str) -> None:
    """Print ``now`` (today's figure, as text) beside the figure before and the aim."""
    what, before, aim = BEFORE[key]
    print(f"   {what}: {now} now; {before} before (5920501); aim {aim}")
