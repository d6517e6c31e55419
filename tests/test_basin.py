"""pp.basin_map: a map point is the direct run, the certified region lies in the converged
set, a controller that fails somewhere shows it, the criterion flips at its tolerance."""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin.analysis.basin import BASIN_OUTCOMES, MAX_GRID_POINTS
from pidpbc_pin.viz.plots import plot_basin

matplotlib.use("Agg")

#: duration of the map runs [s]
T_MAP = 8.0
#: convergence tolerance of the maps [rad]/[m]
TOL = 1e-3


@pytest.fixture(scope="module")
def wide(paper):
    """The paper's gains over the pendulum angle, across both zeros of K(q_u)."""
    return pp.basin_map(paper, {"pendulum": np.linspace(-1.2, 1.2, 13)}, T_MAP, n_jobs=1)


def test_a_map_point_is_the_direct_run(paper):
    grid = {"pendulum": [-0.2, 0.1, 0.3], "cart": [-0.4, 0.5]}
    bm = pp.basin_map(paper, grid, T_MAP, n_jobs=1)
    assert bm.shape == (3, 2) and len(bm) == 6
    # point k is (values0[k // 2], values1[k % 2]), the other coordinates at q*
    k = 3
    assert np.array_equal(bm.q0[k], [0.1, 0.5])
    traj = pp.simulate(paper, [0.1, 0.5], t_final=T_MAP, solver=pp.Solver(n_out=51))
    assert bm.status[k] == traj.status
    assert bm.error[k] == np.abs(traj.final_error()).max()  # bit for bit
    expected = "converged" if traj.success and bm.error[k] <= TOL else "unsettled"
    assert bm.outcome[k] == expected
    assert bm.grid("error")[1, 1] == bm.error[k]


def test_the_certified_region_is_converged_on_the_map(paper):
    region = pp.region_of_attraction(paper, domain={"pendulum": (-0.3, 0.9)}, samples=512, seed=0)
    lo, hi = region.extent
    grid = {"pendulum": np.linspace(lo[0], hi[0], 7), "cart": np.linspace(lo[1], hi[1], 7)}
    bm = pp.basin_map(paper, grid, T_MAP, n_jobs=1)
    inside = np.array([region.contains(q) for q in bm.q0])
    assert inside.sum() >= 5, "the grid must hold certified states for the test to mean much"
    bad = [
        (q, o, s)
        for q, o, s, i in zip(bm.q0, bm.outcome, bm.status, inside, strict=True)
        if i and o != "converged"
    ]
    assert not bad, f"certified states that did not converge: {bad}"


def test_a_controller_that_fails_somewhere_shows_it(paper, lqr, wide):
    # K(q_u) of the paper's gains vanishes at -21.25 deg: every start beyond it stops with a
    # singular law (A5 fails along the motion), and so do the larger positive starts, whose
    # swing crosses a zero of K; the small ones converge
    x = wide.values[0]
    out = np.array(wide.outcome)
    assert np.all(out[x < np.deg2rad(-21.25)] == "stopped"), out
    assert np.all(out[(x >= -0.2) & (x <= 0.4)] == "converged"), out
    assert np.all(out[x >= 0.6] == "stopped"), out
    for o, msg in zip(wide.outcome, wide.messages, strict=True):
        assert o != "stopped" or msg.startswith("det K(q_u) reached"), msg
    assert 0.0 < wide.fraction < 1.0
    for o, s in zip(wide.outcome, wide.status, strict=True):
        assert (o == "stopped") == (s in ("singular_gain", "integration_failed", "error"))
    # the LQR, from the pendulum lying far over, does not come back (from 1.4 rad it does,
    # slowly: not within the tolerance by T_MAP)
    far = pp.basin_map(lqr, {"pendulum": [0.0, 1.4, 1.8]}, T_MAP, n_jobs=1)
    assert far.outcome == ("converged", "unsettled", "diverged"), far.status


def test_the_criterion_flips_at_its_tolerance(paper):
    q0 = np.array([[0.2, -0.3]])
    short = pp.basin_map(paper, q0, 2.0, tolerance=10.0, n_jobs=1)
    err = float(short.error[0])
    assert short.axes == () and short.outcome == ("converged",) and 1e-6 < err < 1.0
    assert pp.basin_map(paper, q0, 2.0, tolerance=err * 1.001, n_jobs=1).outcome == ("converged",)
    # farther than the tolerance, yet closer than it started: unsettled, not diverged
    assert pp.basin_map(paper, q0, 2.0, tolerance=err * 0.999, n_jobs=1).outcome == ("unsettled",)


def test_parallel_map_equals_serial(paper):
    grid = {"pendulum": [-0.5, 0.0, 0.5], "cart": [0.0, 0.6]}
    a = pp.basin_map(paper, grid, 3.0, n_jobs=1)
    b = pp.basin_map(paper, grid, 3.0, n_jobs=2)
    assert a.outcome == b.outcome and np.array_equal(a.error, b.error, equal_nan=True)


def test_text_html_and_pandas(wide):
    text = str(wide)
    assert "converged: reached t_final = 8 s with max |q - q*| <= 0.001" in text
    counts = wide.counts()
    assert sum(counts.values()) == 13 and set(counts) == set(BASIN_OUTCOMES)
    assert f"{wide.fraction:.1%} converged" in text
    assert (
        "pendulum: "
        + "".join(
            {"converged": "o", "unsettled": "u", "diverged": "x", "stopped": "s"}[o]
            for o in wide.outcome
        )
        in text
    )
    assert "<pre>" in wide._repr_html_() and "Basin map" in wide._repr_html_()
    df = wide.to_pandas()
    assert list(df["outcome"]) == list(wide.outcome)
    assert np.array_equal(df["q0[pendulum]"], wide.values[0])
    d = wide.to_dict()
    assert d["counts"] == counts and d["shape"] == [13]


def test_plot_overlays_region_and_another_map(paper, lqr):
    grid = {"pendulum": np.linspace(-0.6, 0.6, 5), "cart": np.linspace(-0.6, 0.6, 3)}
    a = pp.basin_map(paper, grid, 4.0, n_jobs=1)
    b = pp.basin_map(lqr, grid, 4.0, n_jobs=1)
    region = pp.region_of_attraction(paper, domain={"pendulum": (-0.3, 0.9)}, samples=256)
    fig = plot_basin(a, region=region, others=[b], labels=["PID-PBC", "LQR"], resolution=15)
    texts = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert any(t.startswith("LQR: boundary of its converged points") for t in texts), texts
    assert any(t.startswith("certified region at rest") for t in texts), texts
    assert any(t.startswith("PID-PBC: converged") for t in texts), texts
    line = pp.basin_map(paper, {"cart": [-0.5, 0.0, 0.5]}, 2.0, n_jobs=1)
    fig1 = plot_basin(line, region=region)
    assert [t.get_text() for t in fig1.axes[0].get_yticklabels()] == [line.controller]


@pytest.mark.parametrize(
    ("grid", "error", "match"),
    [
        ({"slider": [0.0]}, pp.ActuationError, "unknown coordinate 'slider'.*'pendulum'"),
        ({}, pp.ConfigurationError, "one or two coordinates"),
        ({"pendulum": [0.0], "cart": [0.0], "x": [0.0]}, pp.ConfigurationError, "one or two"),
        ({"pendulum": "abc"}, pp.ConfigurationError, r"grid\['pendulum'\] must be a sequence"),
        ({"pendulum": [0.0, np.nan]}, pp.ConfigurationError, "non-finite"),
        (
            {"pendulum": np.zeros(400), "cart": np.zeros(400)},
            pp.ConfigurationError,
            f"160000 points; at most {MAX_GRID_POINTS}",
        ),
        (np.zeros((3, 3)), pp.ConfigurationError, r"shape \(3, 3\); expected \(N, 2\)"),
        ("abc", pp.ConfigurationError, "grid must be a dict"),
    ],
)
def test_bad_grids_are_refused(paper, grid, error, match):
    with pytest.raises(error, match=match):
        pp.basin_map(paper, grid, 1.0, n_jobs=1)


def test_bad_arguments_are_refused(paper):
    grid = {"pendulum": [0.0]}
    with pytest.raises(pp.ConfigurationError, match=r"t_final must be finite and > 0"):
        pp.basin_map(paper, grid, -1.0)
    with pytest.raises(pp.ConfigurationError, match="tolerance must be a number"):
        pp.basin_map(paper, grid, 1.0, tolerance="small")
    with pytest.raises(pp.ConfigurationError, match=r"v0 has shape \(3,\)"):
        pp.basin_map(paper, grid, 1.0, v0=[0.0, 0.0, 0.0])
    with pytest.raises(pp.ConfigurationError, match="needs a controller"):
        pp.basin_map("ctrl", grid, 1.0)
    with pytest.raises(pp.ConfigurationError, match="BasinMap.controller must be a str"):
        pp.BasinMap(None, None, None, None, None, None, None, None, None)
    from pidpbc_pin.viz import plot_basin

    with pytest.raises(pp.ConfigurationError, match="basin must be a BasinMap"):
        plot_basin("map")


def test_basin_map_plot_is_a_deprecated_shortcut_of_plot_basin(paper):
    """BasinMap.plot() still draws the map for one release, with a DeprecationWarning that
    names its replacement (the analysis does not import the viz)."""
    line = pp.basin_map(paper, {"cart": [-0.5, 0.0, 0.5]}, 1.0, n_jobs=1)
    with pytest.warns(DeprecationWarning, match=r"plot_basin\(basin"):
        fig = line.plot()
    new = plot_basin(line)
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()] == [line.controller]
    assert [t.get_text() for t in new.axes[0].get_yticklabels()] == [line.controller]
