"""Accuracy of DOP853's dense output against an interpolant without extra evaluations.

The recorded samples of a run come from DOP853's 7th-order interpolant, which costs three
more evaluations of the vector field in every step that holds a sample. The interpolant that
needs none, the degree-7 Hermite polynomial through the values and slopes (y, f) of four
consecutive step ends (the two of the step and one on each side, one-sided at the ends), is
compared here with it on the first segment of the Sec. 6.2 scenario (the bare closed-loop
field of ``bench_engine``, 0 to 5 s, the README's 1001-sample grid): the largest error of
each at the samples against a reference run at rtol 1e-13, and the error of the step ends
themselves, at three tolerances. No timing: the figures are errors.

Usage::

    python benchmarks/bench_interpolant.py
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import numpy as np
from bench_engine import Q0, SCENARIO, bare_rhs
from scipy.integrate import DOP853, solve_ivp
from scipy.interpolate import KroghInterpolator

T_END = SCENARIO.setpoints[0][0]  # the first segment


def _steps(f, x0, rtol, atol):
    """The accepted steps of scipy's DOP853: times, states, slopes, dense outputs."""
    s = DOP853(f, 0.0, x0, T_END, rtol=rtol, atol=atol)
    ts, ys, fs, dense = [0.0], [x0.copy()], [f(0.0, x0)], []
    while s.status == "running":
        s.step()
        ts.append(s.t)
        ys.append(s.y.copy())
        fs.append(s.f.copy())
        dense.append(s.dense_output())
    return np.array(ts), np.array(ys), np.array(fs), dense


def _hermite(ts, ys, fs, t, i):
    """The degree-7 Hermite interpolant at t in step i (nodes i-1 .. i+2, shifted inwards at
    the ends)."""
    last = len(ts) - 1
    lo = max(0, min(i - 1, last - 3))
    nodes = range(lo, lo + 4)
    xs = np.repeat(ts[list(nodes)], 2)
    values = np.empty((8, ys.shape[1]))
    for j, k in enumerate(nodes):
        values[2 * j], values[2 * j + 1] = ys[k], fs[k]
    return KroghInterpolator(xs, values)(t)


def main(argv: Sequence[str] | None = None) -> int:
    argparse.ArgumentParser(description=__doc__.split("\n")[0]).parse_args(argv)
    ctrl = SCENARIO.controller()
    robot = ctrl.robot
    n, idx = robot.n, robot.velocity_index
    x0 = np.zeros(2 * n + robot.m)
    x0[idx] = Q0
    x0[2 * n :] = ctrl.initial_integrator(Q0)
    f = bare_rhs(ctrl)
    grid = np.linspace(0.0, SCENARIO.t_final, 1001)
    grid = grid[(grid > 0.0) & (grid < T_END)]
    ref = solve_ivp(f, (0.0, T_END), x0, method="DOP853", rtol=1e-13, atol=1e-15,
                    dense_output=True, t_eval=grid)  # fmt: skip
    exact = ref.y.T
    print(f"Sec. 6.2, 0-{T_END:g} s, {grid.size} samples; errors against rtol 1e-13 (max abs)")
    for rtol in (1e-9, 1e-6, 1e-4):
        ts, ys, fs, dense = _steps(f, x0, rtol, rtol / 100)
        steps = len(ts) - 1
        at = np.minimum(np.searchsorted(ts, grid, side="right") - 1, steps - 1)
        d = np.array([dense[i](t) for t, i in zip(grid, at, strict=True)])
        h = np.array([_hermite(ts, ys, fs, t, i) for t, i in zip(grid, at, strict=True)])
        ends = float(np.abs(np.array([ref.sol(t) for t in ts]) - ys).max())
        e_d, e_h = float(np.abs(d - exact).max()), float(np.abs(h - exact).max())
        print(
            f"  rtol {rtol:g}: {steps} steps; step ends {ends:.2e}; DOP853 dense output "
            f"{e_d:.2e} (3 evaluations a step); Hermite, 4 step ends {e_h:.2e} (none); "
            f"ratio {e_h / e_d:.1f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
