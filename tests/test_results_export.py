"""Trajectory.to_pandas() and Trajectory.to_xarray(): the samples as labelled tables.

The tables must hold the trajectory's own numbers (compared column by column with the
arrays), name every column by signal and coordinate as :meth:`Trajectory.columns` does, carry
the units of the robot's joints, evaluate a lazy signal only when asked for, and refuse an
unknown or unrecorded signal by name. Without pandas or xarray the error names the extra.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin.errors import ConfigurationError, ExtraUnavailable

pd = pytest.importorskip("pandas")


@pytest.fixture(scope="module")
def traj(paper: pp.PIDPBC) -> pp.Trajectory:
    """The Sec. 6.2 run (with its set-point change) on 41 samples."""
    return pp.SEC_6_2.simulate(paper, solver=pp.Solver(n_out=41))


@pytest.fixture(scope="module")
def lqr_traj(lqr: pp.LQR) -> pp.Trajectory:
    return pp.simulate(lqr, np.array([0.2, -0.1]), t_final=2.0, solver=pp.Solver(n_out=21))


def test_default_table_is_q_v_tau_z1_indexed_by_time(traj):
    df = traj.to_pandas()
    names = traj.coordinate_names  # ("pendulum", "cart"): q_u first
    assert df.index.name == "t [s]"
    np.testing.assert_array_equal(df.index.to_numpy(), traj.t)
    expected = [f"q[{c}]" for c in names] + [f"v[{c}]" for c in names]
    expected += ["tau[cart]", "z1[cart]"]
    assert list(df.columns) == expected
    for i, c in enumerate(names):
        np.testing.assert_array_equal(df[f"q[{c}]"].to_numpy(), traj.q[:, i])
        np.testing.assert_array_equal(df[f"v[{c}]"].to_numpy(), traj.v[:, i])
    np.testing.assert_array_equal(df["tau[cart]"].to_numpy(), traj.tau[:, 0])
    np.testing.assert_array_equal(df["z1[cart]"].to_numpy(), traj.z1[:, 0])
    assert df.attrs["units"] == {
        "q[pendulum]": "rad",
        "q[cart]": "m",
        "v[pendulum]": "rad/s",
        "v[cart]": "m/s",
        "tau[cart]": "N",
    }
    assert df.attrs["actuated"] == ("cart",) and df.attrs["status"] == traj.status
    # the set-point change is kept as two rows at the same instant
    assert df.index.duplicated().sum() == len(pp.SEC_6_2.setpoints)


def test_all_signals_match_the_csv_columns(traj):
    df = traj.to_pandas("all")
    cols = traj.columns()
    assert ["t", *df.columns] == list(cols)
    for name in df.columns:
        np.testing.assert_array_equal(df[name].to_numpy(), cols[name], err_msg=name)
    assert df.attrs["units"]["H_d"] == "J" and df.attrs["units"]["qdd[cart]"] == "m/s^2"
    assert "K[0,0]" in df.columns and "K[0,0]" not in df.attrs["units"]


def test_lazy_signals_are_evaluated_only_on_request(paper):
    traj = pp.SEC_6_2.simulate(paper, solver=pp.Solver(n_out=11))
    assert traj.diagnostics_pending
    df = traj.to_pandas(["q", "v"])
    assert list(df.columns) == ["q[pendulum]", "q[cart]", "v[pendulum]", "v[cart]"]
    assert traj.diagnostics_pending, "q and v need no evaluation of the lazy signals"
    df = traj.to_pandas(["q", "H_d", "U"])
    np.testing.assert_array_equal(df["H_d"].to_numpy(), traj.H_d)


def test_lqr_table_has_no_integrator_and_refuses_h_d(lqr_traj):
    df = lqr_traj.to_pandas()
    assert not any(c.startswith("z1") for c in df.columns)
    with pytest.raises(ConfigurationError, match="has no 'H_d'"):
        lqr_traj.to_pandas(["q", "H_d"])
    with pytest.raises(ConfigurationError, match="unknown signal 'torque'"):
        lqr_traj.to_pandas(["torque"])


def test_loaded_trajectory_states_unknown_units(traj, tmp_path):
    traj.save_npz(tmp_path / "run.npz")
    loaded = pp.Trajectory.load_npz(tmp_path / "run.npz")
    df = loaded.to_pandas()
    assert df.attrs["units"]["q[cart]"] == "rad or m"
    np.testing.assert_array_equal(df["q[cart]"].to_numpy(), traj.q[:, 1])


def test_missing_pandas_names_the_extra(traj, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas now raises ImportError
    with pytest.raises(ExtraUnavailable, match=r"pip install 'pidpbc_pin\[pandas\]'") as info:
        traj.to_pandas()
    assert isinstance(info.value, ImportError) and info.value.extra == "pandas"
    assert info.value.name == "pandas"


def test_missing_xarray_names_the_extra(traj, monkeypatch):
    monkeypatch.setitem(sys.modules, "xarray", None)
    with pytest.raises(ExtraUnavailable, match=r"pip install 'pidpbc_pin\[xarray\]'"):
        traj.to_xarray()


def test_to_xarray_labels_dimensions_and_units(traj):
    pytest.importorskip("xarray")
    ds = traj.to_xarray("all")
    assert ds["q"].dims == ("t", "coordinate")
    assert list(ds["coordinate"].values) == list(traj.coordinate_names)
    assert ds["tau"].dims == ("t", "actuated") and ds["K"].dims == ("t", "actuated", "actuated_j")
    np.testing.assert_array_equal(ds["q"].values, traj.q)
    np.testing.assert_array_equal(ds["H_d"].values, traj.H_d)
    assert ds["t"].attrs["units"] == "s" and ds["q"].attrs["units"] == "rad, m"
    assert ds["tau"].attrs["units"] == "N" and ds["H_d"].attrs["units"] == "J"
