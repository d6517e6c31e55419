"""Issue 16's promise, on files other people write: from a URDF to a controller that works,
with no number picked by hand. For each public-style file of ``tests/data/urdf/`` (and each
bundled model, in ``test_tune_auto.py``): load it, take its upright equilibrium from
``pp.equilibria`` (a maximum of V_u, CAD rounding included), call ``pp.tune_gains(robot,
q_star)`` without a domain, and run the tuned loop from seeded states of its certified region
with the URDF's torque limits applied: every run converges (``Trajectory.converged``) and its
torque stays within the declared limit."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import cli

DATA = Path(__file__).parent / "data" / "urdf"

#: file -> (actuated joint, Robot.from_urdf keywords).
FILES = {
    "drake_cart_pole.urdf": ("x", {}),
    "onshape_cart_pole.urdf": ("slider", {}),
    "solidworks_cart_pole.urdf": ("cart_joint", {}),
    "solidworks_reaction_wheel.urdf": ("wheel_joint", {}),
    "ocs2_planar_cart_pole.urdf": ("slideBarToCart", {"inertia_check": "warn"}),
    "ocs2_negative_effort_cart_pole.urdf": ("cartJoint", {}),
    "ocs2_negative_velocity_cart_pole.urdf": ("cartJoint", {}),
}
#: The quick ones; the others take 5-15 s each on 2 cores (marked slow, still run).
FAST = ("solidworks_reaction_wheel.urdf", "ocs2_negative_velocity_cart_pole.urdf")
#: Seeded states of each certified region simulated.
RUNS = 3


def _load(name: str) -> pp.Robot:
    actuated, kw = FILES[name]
    if kw.get("inertia_check") == "warn":
        with pytest.warns(pp.InertiaWarning):
            return pp.Robot.from_urdf(DATA / name, actuated=[actuated], **kw)
    return pp.Robot.from_urdf(DATA / name, actuated=[actuated], **kw)


def _upright(robot: pp.Robot) -> np.ndarray:
    """The one maximum of V_u the listing finds (the upright pendulum), as q*."""
    uprights = pp.equilibria(robot).of_kind("maximum")
    assert len(uprights) == 1, (robot.name, [e.kind for e in pp.equilibria(robot)])
    return np.asarray(uprights[0], dtype=float)


@pytest.mark.parametrize(
    "name", [n if n in FAST else pytest.param(n, marks=pytest.mark.slow) for n in FILES]
)
def test_one_call_gives_a_converging_loop_within_the_limits(name):
    robot = _load(name)
    assert pp.check_assumptions(robot).in_class, name
    q_star = _upright(robot)
    res = pp.tune_gains(robot, q_star)
    assert res.decay_rate > 0.0 and res.report.lyapunov_stable, (name, str(res))
    lo, hi = res.domain
    assert np.all(lo <= res.controller.q_star) and np.all(res.controller.q_star <= hi), name
    limit = robot.effort_limits[robot.s :]
    declared = bool(np.all(np.isfinite(limit)))
    if declared:
        np.testing.assert_array_equal(res.torque_limit, limit)
        assert np.all(res.peak_torque <= limit), (name, res.peak_torque, limit)
    kw = {"torque_limits": "urdf"} if declared else {}
    t_final = max(10.0, 12.0 / res.decay_rate)
    Q0, V0 = res.region.sample(RUNS, seed=1)
    for q0, v0 in zip(Q0, V0, strict=True):
        tr = pp.simulate(res.controller, q0, v0, t_final=t_final, solver=pp.Solver(n_out=301), **kw)
        assert tr.converged, (name, q0, v0, tr.convergence())
        if declared:
            assert np.all(np.abs(tr.tau) <= limit * (1 + 1e-12)), (name, np.abs(tr.tau).max())


def test_the_reaction_wheels_upright_is_its_cad_value_not_pi():
    """The SolidWorks wheel's upright is off pi by the exporter's rounding (2.68e-8 rad):
    the listing finds it there, and 'nearest' to a guess near pi gives the same q*."""
    robot = _load("solidworks_reaction_wheel.urdf")
    q_star = _upright(robot)
    assert 1e-9 < abs(abs(q_star[0]) - math.pi) < 1e-7, q_star
    near = pp.nearest_equilibrium(robot, [3.0, 0.0])
    np.testing.assert_allclose(
        np.asarray(near, dtype=float)[0] % (2 * math.pi),
        q_star[0] % (2 * math.pi),
        rtol=0,
        atol=1e-12,
    )


def test_the_command_line_tunes_the_wheel_in_one_call(capsys):
    """``pidpbc tune FILE --actuated J --q-star nearest --near ...``: no --domain; the
    domain it found and the torque within the wheel's 1 N m are printed."""
    path = str(DATA / "solidworks_reaction_wheel.urdf")
    code = cli.main(
        [
            "tune",
            path,
            "--actuated",
            "wheel_joint",
            "--q-star",
            "nearest",
            "--near",
            "3",
            "0",
            "--json",
        ]
    )
    out = capsys.readouterr().out
    assert code == 0, out
    summary = json.loads(out)
    assert summary["domain_search"]["sides"], summary.keys()
    assert max(summary["peak_torque"]) <= 1.0, summary["peak_torque"]
