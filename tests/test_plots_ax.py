"""Plots drawn on the caller's axes (pidpbc_pin.viz.plots, ``ax=`` / ``axes=``).

Two plot functions are composed into one user figure made with pyplot (Agg backend); the
artists must land on the given axes, with the trajectory's data, and nothing else of the
figure may be touched. Wrong counts and non-Axes are refused by name.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import pidpbc_pin as pp  # noqa: E402
from pidpbc_pin.errors import ConfigurationError  # noqa: E402
from pidpbc_pin.viz import plots  # noqa: E402

#: Drawn data must equal the trajectory's to this tolerance (float conversions only).
DATA_TOL = 1e-12


@pytest.fixture(scope="module")
def traj(paper: pp.PIDPBC) -> pp.Trajectory:
    return pp.SEC_6_2.simulate(paper, solver=pp.Solver(n_out=101))


@pytest.fixture(scope="module")
def lqr_traj(lqr: pp.LQR) -> pp.Trajectory:
    return pp.simulate(lqr, np.array([0.2, -0.1]), t_final=3.0, solver=pp.Solver(n_out=61))


@pytest.fixture
def user_figure():
    fig, (a, b) = plt.subplots(1, 2)
    yield fig, a, b
    plt.close(fig)


def lines(ax, gid: str) -> list:
    return [ln for ln in ax.get_lines() if ln.get_gid() == gid]


def test_two_plots_compose_into_one_user_figure(traj, lqr_traj, user_figure):
    fig, a, b = user_figure
    layout = fig.get_layout_engine()
    out_a = plots.plot_lyapunov(traj, ax=a)
    out_b = plots.plot_sweep([traj, lqr_traj], ["PID-PBC", "LQR"], quantity="lyapunov", axes=[b])
    assert out_a is fig and out_b is fig, "the figure holding the axes is returned"
    assert fig.axes == [a, b], "no axes may be added to the user's figure"
    assert fig.get_layout_engine() is layout, "the user's layout is left alone"
    assert not fig.legends, "legends go inside the user's axes, not on the figure"
    (h_a,) = lines(a, "H_d")
    assert np.allclose(h_a.get_xdata(), traj.t, atol=DATA_TOL, rtol=0)
    assert np.allclose(h_a.get_ydata(), traj.H_d, atol=DATA_TOL, rtol=0)
    assert lines(b, "H_d") and lines(b, "V"), "the sweep's H_d (PID-PBC) and V (LQR) are on b"
    assert not lines(a, "V"), "nothing of the second plot lands on the first axes"
    fig.canvas.draw()  # the composed figure renders


def test_multi_panel_plot_fills_the_users_axes_in_order(traj, user_figure):
    fig, a, b = user_figure
    out = plots.plot_positions(traj, axes=np.array([a, b]))  # as plt.subplots returns them
    assert out is fig and fig.axes == [a, b]
    for i, ax in enumerate((a, b)):
        (line,) = lines(ax, f"q[{i}]")
        assert np.allclose(line.get_ydata(), traj.q[:, i], atol=DATA_TOL, rtol=0)
        assert traj.coordinate_names[i] in ax.get_ylabel()
    assert fig.get_suptitle() == "", "no title unless asked"
    plots.plot_velocities(traj, axes=(a, b), title="velocities too")
    assert fig.get_suptitle() == "velocities too"
    assert lines(b, "v[1]")


def test_plot_trajectory_and_sweep_all_on_user_axes(traj, lqr_traj):
    n = traj.q.shape[1]
    m = traj.tau.shape[1]
    count = n + n + (m + 1) + 1  # positions, velocities, input and K, H_d
    fig, axs = plt.subplots(2, (count + 1) // 2)
    try:
        flat = list(axs.ravel())[:count]
        assert plots.plot_trajectory(traj, axes=flat) is fig
        assert lines(flat[0], "q[0]") and lines(flat[n], "v[0]")
        assert lines(flat[2 * n], "u[0]") and lines(flat[2 * n + m], "K")
        assert lines(flat[-1], "H_d")
        # the LQR records no K: its input group is m panels
        sweep_count = n + n + m
        assert plots.plot_sweep([lqr_traj, lqr_traj], ["a", "b"], axes=flat[:sweep_count]) is fig
        assert len(flat[0].get_legend().get_texts()) == 2, "one legend entry per trajectory"
    finally:
        plt.close(fig)


def test_own_figures_are_unchanged_and_stay_out_of_pyplot(traj):
    before = plt.get_fignums()
    fig = plots.plot_positions(traj)
    assert len(fig.axes) == traj.q.shape[1]
    assert len(plots.plot_trajectory(traj).axes) == 2 * 2 + 2 + 1
    assert plt.get_fignums() == before


def test_axes_of_the_wrong_count_or_kind_are_refused(traj, user_figure):
    fig, a, b = user_figure
    with pytest.raises(ConfigurationError, match="plot_positions draws 2 panels; axes has 1"):
        plots.plot_positions(traj, axes=[a])
    with pytest.raises(ConfigurationError, match="plot_input draws 2 panels; axes has 3"):
        plots.plot_input(traj, axes=[a, b, a])
    with pytest.raises(ConfigurationError, match=r"axes\[1\] is axes\[0\]"):
        plots.plot_velocities(traj, axes=[a, a])
    with pytest.raises(ConfigurationError, match=r"axes\[1\] must be a matplotlib Axes"):
        plots.plot_positions(traj, axes=[a, fig])
    with pytest.raises(ConfigurationError, match="plot_lyapunov: ax must be 1 matplotlib Axes"):
        plots.plot_lyapunov(traj, ax="left")
    with pytest.raises(ConfigurationError, match="plot_trajectory draws 7 panels; axes has 2"):
        plots.plot_trajectory(traj, axes=[a, b])
    assert fig.axes == [a, b] and not a.get_lines(), "a refused call draws nothing"


def test_nothing_calls_plt_show(traj, monkeypatch, user_figure):
    fig, a, b = user_figure

    def refuse(*args, **kwargs):
        raise AssertionError("plt.show() was called")

    monkeypatch.setattr(plt, "show", refuse)
    plots.plot_lyapunov(traj, ax=a)
    plots.plot_input(traj, axes=[a, b])
    plots.plot_trajectory(traj)
