"""The python-control bridge (pidpbc_pin.iosys, ``robot.to_iosystem()``, ``ctrl.to_iosystem()``).

The oracle is ``pp.simulate``: the plant and the controller as ``control.NonlinearIOSystem``,
connected by signal name with ``control.interconnect`` and run by
``control.input_output_response`` with the same integrator (DOP853) at the same tight
tolerances, must give the same states and torques at the same times to ``ROUND_TRIP_TOL``
(two adaptive runs of one ODE: their difference is bounded by the integrators' own error,
about 1e-13 here; measured 1.8e-14 on the Sec. 6.2 run). The plant's vector field is also
checked pointwise against ``pin.aba`` through ``robot.forward_dynamics``.
"""

from __future__ import annotations

import re
import sys

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import iosys
from pidpbc_pin.errors import ConfigurationError, ControlUnavailable

ct = pytest.importorskip("control")

#: Both runs at these tolerances (python-control's solve_ivp_kwargs and simulate's).
TIGHT = {"rtol": 1e-12, "atol": 1e-12}
#: max |x_control - x_simulate| over the samples, states of size <= 30 [rad], [m], [N].
ROUND_TRIP_TOL = 1e-9
#: the plant's vector field against forward_dynamics (the same pin.aba call).
FIELD_TOL = 1e-12
CRANE_GAINS = pp.Gains(ke=0.4, ka=0.3, ku=2.0, KP=12.0, KI=5.0, KD=0.07)


def round_trip(ctrl, q0, v0=None, t_final=3.0, plant=None):
    """max |difference| of q, v, xi and tau between simulate and python-control."""
    traj = pp.simulate(
        ctrl,
        q0,
        v0,
        t_final=t_final,
        solver=pp.Solver(n_out=31, method="DOP853", **TIGHT),
        plant=plant,
    )
    assert traj.success, traj.message
    loop = iosys.closed_loop_iosystem(ctrl, plant=plant)
    x0 = iosys.closed_loop_initial_state(ctrl, q0, v0)
    resp = ct.input_output_response(
        loop, traj.t, 0, x0, solve_ivp_method="DOP853", solve_ivp_kwargs=TIGHT
    )
    n = ctrl.robot.n
    x = resp.states.T
    errs = {
        "q": np.max(np.abs(x[:, :n] - traj.q)),
        "v": np.max(np.abs(x[:, n : 2 * n] - traj.v)),
        "tau": np.max(np.abs(resp.outputs.T[:, 2 * n :] - traj.tau)),
    }
    if ctrl.state_size:
        errs["xi"] = np.max(np.abs(x[:, 2 * n :] - traj.xi))
    return errs


def test_pidpbc_round_trip_reproduces_simulate(paper):
    q0, v0 = np.array(pp.SEC_6_2.q0), np.array(pp.SEC_6_2.v0)
    errs = round_trip(paper, q0, v0)
    assert max(errs.values()) < ROUND_TRIP_TOL, errs


def test_lqr_round_trip_reproduces_simulate(lqr):
    errs = round_trip(lqr, np.array([0.3, -0.2]), t_final=2.0)
    assert max(errs.values()) < ROUND_TRIP_TOL, errs


def test_filtered_derivative_on_the_crane_round_trip():
    crane = pp.load_model("overhead_crane")
    ctrl = pp.PIDPBC(
        crane, CRANE_GAINS, np.zeros(4), derivative="filtered", derivative_filter=(30.0, 30.0)
    )
    sys_ = ctrl.to_iosystem()
    act = crane.coordinate_names[crane.s :]
    assert sys_.state_labels == [f"z1_{c}" for c in act] + [f"z2_{c}" for c in act]
    errs = round_trip(ctrl, np.array([0.3, -0.2, -0.5, 0.4]), t_final=1.0)
    assert max(errs.values()) < ROUND_TRIP_TOL, errs


def test_damped_plant_round_trip(incline, paper):
    # viscous friction on the rail [N s/m] and a little at the pivot [N m s/rad]
    xml = re.sub(
        r'(<joint name="(cart|pendulum)".*?)</joint>',
        lambda m: (
            m.group(1)
            + f'<dynamics damping="{0.2 if m.group(2) == "cart" else 5e-4}"/>'
            + "</joint>"
        ),
        incline.model_xml,
        flags=re.S,
    )
    damped = pp.Robot.from_urdf(xml, actuated=["cart"])
    assert list(damped.damping_coefficients) == [5e-4, 0.2]
    errs = round_trip(paper, np.array(pp.SEC_6_2.q0), t_final=2.0, plant=damped)
    assert max(errs.values()) < ROUND_TRIP_TOL, errs


def test_signals_are_named_by_coordinate(incline, paper, lqr):
    plant = incline.to_iosystem()
    names = incline.coordinate_names  # ("pendulum", "cart")
    assert plant.input_labels == ["tau_cart"]
    expected = [f"q_{c}" for c in names] + [f"v_{c}" for c in names]
    assert plant.state_labels == expected and plant.output_labels == expected
    assert isinstance(plant, ct.NonlinearIOSystem) and plant.name == incline.name
    law = paper.to_iosystem(name="pid")
    assert law.input_labels == expected and law.output_labels == ["tau_cart"]
    assert law.state_labels == ["z1_cart"] and law.name == "pid"
    static = lqr.to_iosystem()
    assert static.nstates == 0 and static.output_labels == ["tau_cart"]


def test_plant_field_is_forward_dynamics(incline, rng):
    plant = incline.to_iosystem()
    for _ in range(5):
        q, v, tau = rng.normal(size=2), rng.normal(size=2), rng.normal(size=1)
        dx = plant.updfcn(0.0, np.concatenate([q, v]), tau, {})
        np.testing.assert_allclose(dx[:2], v, rtol=0, atol=0)
        np.testing.assert_allclose(
            dx[2:], incline.forward_dynamics(q, v, tau), rtol=FIELD_TOL, atol=FIELD_TOL
        )


def test_controller_output_and_state_rate_are_the_protocols(paper, rng):
    law = paper.to_iosystem()
    q, v, z1 = rng.normal(size=2) * 0.3, rng.normal(size=2), rng.normal(size=1)
    u = np.concatenate([q, v])
    tau, rate = paper.control(q, v, z1)
    np.testing.assert_array_equal(law.outfcn(0.0, z1, u, {}), tau)
    np.testing.assert_array_equal(law.updfcn(0.0, z1, u, {}), rate)
    np.testing.assert_allclose(rate, paper.y_d(q, v), rtol=1e-12, atol=1e-12)  # eq. pidcon1


def test_bad_state_groups_and_plants_are_refused(paper, crane):
    with pytest.raises(ConfigurationError, match="the controller's state has 1"):
        iosys.controller_iosystem(paper, states=["z1", "z2"])
    with pytest.raises(ConfigurationError, match="differ from the controller's"):
        iosys.closed_loop_iosystem(paper, plant=crane)
    with pytest.raises(ConfigurationError, match="damping must be True or False"):
        iosys.robot_iosystem(paper.robot, damping="yes")


def test_missing_control_names_the_extra(paper, monkeypatch):
    monkeypatch.setitem(sys.modules, "control", None)
    with pytest.raises(ControlUnavailable, match=r"PIDPBC.to_iosystem\(\) needs python-control"):
        paper.to_iosystem()
    with pytest.raises(ImportError, match=r"pidpbc_pin\[control\]"):
        paper.robot.to_iosystem()
