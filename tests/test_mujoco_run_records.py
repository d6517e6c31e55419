"""What the MuJoCo engine hands to the Trajectory: its own accelerations (MuJoCo's qacc, one
row per sample, in the samples' order), the last point of a stopped run, and a dropped
mesh's warning attributed to the line that built the plant."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin.errors import MeshWarning

pytest.importorskip("mujoco", reason="MuJoCo engine tests need pip install .[mujoco]")

from pidpbc_pin.simulation.mujoco import MujocoPlant  # noqa: E402


def _ctrl():
    robot = pp.load_model("cart_pendulum_incline")
    return pp.PIDPBC(robot, pp.SEC_6_2.gains, [0.0, 0.0], cancel_potential=False)


def test_qdd_is_the_mujoco_acceleration_of_each_sample_and_the_signals_stay_deferred():
    ctrl = _ctrl()
    fb = pp.Feedback(control_period=1e-3)
    tr = pp.simulate(ctrl, [0.3, -0.6], t_final=0.2, engine="mujoco", feedback=fb)
    assert tr.engine == "mujoco" and tr.success
    # MuJoCo's qacc at every sample, under the torque applied over its step: a MuJoCo plant
    # at the sampled state and torque gives the same acceleration (an independent call)
    plant = MujocoPlant(ctrl.robot, timestep=1e-3, friction=False)
    for k in (0, len(tr.t) // 2, len(tr.t) - 1):
        expected = plant.forward_dynamics(tr.q[k], tr.v[k], tr.tau[k])
        np.testing.assert_allclose(tr.qdd[k], expected, rtol=1e-9, atol=1e-9)
    assert tr.qdd.shape == (len(tr.t), ctrl.robot.n)
    # the other signals are read on demand, as for the Pinocchio engine
    assert tr.tau.shape == (len(tr.t), ctrl.robot.m) and np.all(np.isfinite(tr.tau))


def test_the_recorded_qdd_is_kept_not_recomputed_from_the_plant(monkeypatch):
    from pidpbc_pin.simulation import assemble

    def recomputed(self):
        raise AssertionError("qdd recomputed from the plant: MuJoCo's own was dropped")

    monkeypatch.setattr(assemble._Signals, "acceleration", property(recomputed))
    fb = pp.Feedback(control_period=1e-3)
    tr = pp.simulate(_ctrl(), [0.3, -0.6], t_final=0.05, engine="mujoco", feedback=fb)
    assert tr.qdd.shape == (len(tr.t), 2) and np.all(np.isfinite(tr.qdd))


def test_a_diverged_mujoco_run_ends_on_its_last_point():
    ctrl = _ctrl()
    fb = pp.Feedback(control_period=1e-3)
    tr = pp.simulate(
        ctrl,
        [0.3, -0.6],
        t_final=2.0,
        engine="mujoco",
        feedback=fb,
        solver=pp.Solver(n_out=3, max_state_norm=0.7),
    )
    assert tr.status == "diverged" and "diverged" in tr.message
    # the stop point is recorded once, after the last output time before it
    assert tr.t[-1] < 2.0 and np.all(np.diff(tr.t) > 0)
    assert np.max(np.abs(np.concatenate([tr.q[-1], tr.v[-1]]))) >= 0.7
    assert tr.qdd.shape == (len(tr.t), ctrl.robot.n) and np.all(np.isfinite(tr.qdd))


def test_the_mesh_warning_points_at_the_line_that_builds_the_plant():
    xml = pp.load_model("cart_pole").urdf_xml
    robot = pp.Robot.from_urdf(
        xml.replace('<box size="0.3 0.2 0.1"/>', '<mesh filename="package://nowhere/c.dae"/>')
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", MeshWarning)
        MujocoPlant(robot)
    (w,) = [w for w in caught if issubclass(w.category, MeshWarning)]
    assert w.filename == __file__ and "package://nowhere/c.dae" in str(w.message)
