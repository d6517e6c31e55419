"""pp.compare: every column against its own direct computation, the robustness runs against
direct runs on the same plants, determinism, mismatched plants, display and refusals."""

from __future__ import annotations

import json
import types

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin.analysis.compare import (
    _overshoot,
    _perturbations,
    _scale_xml,
    mismatched_plants,
)

PAPER_GAINS = pp.SEC_6_2.gains
DOMAIN = dict(pp.SEC_6_2.operating_range)
Q0 = [0.2, -0.3]
#: relative agreement of a scaled plant's M and V with factor x the model's
TOL_SCALED = 1e-12


@pytest.fixture(scope="module")
def controllers(incline):
    return [pp.PIDPBC(incline, PAPER_GAINS, np.zeros(2)), pp.LQR(incline, np.zeros(2))]


@pytest.fixture(scope="module")
def scenarios():
    return pp.Scenarios(
        q0=Q0,
        t_final=6.0,
        grid={"pendulum": np.linspace(-0.6, 0.6, 5)},
        basin_t_final=12.0,
        domain=DOMAIN,
        region_samples=256,
        seed=3,
    )


@pytest.fixture(scope="module")
def table(controllers, scenarios):
    return pp.compare(controllers, scenarios, labels=["PID-PBC", "LQR"])


def test_nominal_columns_are_the_direct_run(table, controllers, scenarios):
    for label, ctrl in zip(("PID-PBC", "LQR"), controllers, strict=True):
        row = table[label]
        # each controller runs over its own horizon (compare.horizon), never below t_final
        assert row.t_final >= scenarios.t_final, label
        traj = pp.simulate(ctrl, Q0, t_final=row.t_final, solver=pp.Solver(n_out=1001))
        assert row.final_error == np.abs(traj.final_error()).max(), label
        assert row.settling_time == traj.settling_time(), label
        assert np.array_equal(row.peak_torque, np.abs(traj.tau).max(axis=0)), label
        assert row.overshoot == _overshoot(traj, ctrl.q_star), label
        assert row.nominal_converged == row.nominal_runs == 1, label


def test_region_and_basin_columns_are_their_functions(table, controllers, scenarios):
    for label, ctrl in zip(("PID-PBC", "LQR"), controllers, strict=True):
        region = pp.region_of_attraction(ctrl, DOMAIN, samples=256, seed=3)
        assert table[label].region_fraction == region.fraction > 0.0, label
        basin = pp.basin_map(ctrl, scenarios.grid, 12.0, n_jobs=1)
        assert table[label].basin_fraction == basin.fraction, label
        assert table.basins[label].outcome == basin.outcome, label
    # the paper's gains stop beyond the zero of K(q_u) at -21.25 deg; the LQR comes back
    assert table["PID-PBC"].basin_fraction < table["LQR"].basin_fraction == 1.0


def test_robustness_runs_are_direct_runs_on_the_same_plants(table, controllers, scenarios, incline):
    plants = mismatched_plants(incline, 0.2)
    assert [label for label, _ in plants] == ["model x0.8", "model x1.2"]
    assert table.robust_labels[:2] == ("q0[0], plant model x0.8", "q0[0], plant model x1.2")
    assert len(table.robust_labels) == 4  # two plants, noise, saturation
    for label, ctrl in zip(("PID-PBC", "LQR"), controllers, strict=True):
        row = table[label]
        assert row.robust_runs == 4 and set(row.robust_by_kind) == {"model", "noise", "saturation"}
        for k, (_, plant) in enumerate(plants):
            traj = pp.simulate(
                ctrl, Q0, t_final=row.t_final, plant=plant, solver=pp.Solver(n_out=101)
            )
            ok = traj.is_converged(q_tol=0.05, v_tol=0.5)
            assert table.robust_outcomes[label][k] == ok, (label, k)
        assert row.robust_by_kind["model"] == np.mean(table.robust_outcomes[label][:2])
        assert row.robust_success == np.mean(table.robust_outcomes[label])
    # the saturated runs share one limit, 0.75 of the smaller nominal peak torque
    limit = 0.75 * min(table["PID-PBC"].peak_torque[0], table["LQR"].peak_torque[0])
    shown = float(table.robust_labels[3].split("torque limit [")[1].rstrip("]"))
    assert shown == pytest.approx(limit, rel=1e-3)


def test_the_table_is_deterministic(controllers, scenarios, table):
    again = pp.compare(controllers, scenarios, labels=["PID-PBC", "LQR"])
    assert json.dumps(again.to_dict()) == json.dumps(table.to_dict())


def test_text_html_and_pandas(table):
    text = str(table)
    assert text.splitlines()[0].split()[:4] == ["controller", "nominal", "settling", "[s]"]
    assert text.splitlines()[2].split()[:2] == ["PID-PBC", "1/1"]
    assert "PID-PBC" in text and "LQR" in text and "converged within 0.05" in text
    assert "<table>" in table._repr_html_() and "certified" in table._repr_html_()
    df = table.to_pandas()
    assert list(df.index) == ["PID-PBC", "LQR"]
    assert df.loc["LQR", "basin_fraction"] == table["LQR"].basin_fraction
    assert {"robust[model]", "robust[noise]", "robust[saturation]"} <= set(df.columns)
    d = table.to_dict()
    assert d["LQR"]["robust_runs"] == 4 and json.loads(json.dumps(d)) == d


def test_overshoot_closed_form():
    t = np.linspace(0.0, 1.0, 5)
    q = np.array([[0.2, 0.0], [0.0, 0.1], [-0.05, -0.02], [0.01, 0.0], [0.0, 0.0]])
    traj = types.SimpleNamespace(q=q, t=t)
    # only the displaced coordinate counts: 0.05 past q* after a 0.2 start = 25 %
    assert _overshoot(traj, np.zeros(2)) == pytest.approx(25.0, rel=1e-12)
    assert _overshoot(types.SimpleNamespace(q=np.zeros((3, 2))), np.zeros(2)) == 0.0


def test_bundled_plants_change_masses_and_lengths(incline):
    low, high = (p for _, p in mismatched_plants(incline, 0.2))
    # m_aa = cart + pendulum mass, scaled with both masses
    maa = incline.mass_matrix(np.zeros(2))[1, 1]
    assert low.mass_matrix(np.zeros(2))[1, 1] == pytest.approx(0.8 * maa, rel=1e-12)
    assert high.mass_matrix(np.zeros(2))[1, 1] == pytest.approx(1.2 * maa, rel=1e-12)
    assert mismatched_plants(incline, 0.0) == []


def test_other_robots_get_scaled_masses_and_inertias(incline):
    # the bundled URDF under another name: not recognised as bundled, so its XML is scaled
    robot = pp.Robot.from_urdf(incline.urdf_xml, actuated=["cart"], name="my_incline")
    (_, low), (_, high) = mismatched_plants(robot, 0.25)
    rng = np.random.default_rng(0)
    for q in rng.uniform(-1.0, 1.0, (5, 2)):
        M = robot.mass_matrix(q)
        for f, plant in ((0.75, low), (1.25, high)):
            assert np.allclose(plant.mass_matrix(q), f * M, rtol=TOL_SCALED, atol=0.0)
            assert plant.potential_energy(q) == pytest.approx(
                f * robot.potential_energy(q), rel=1e-9, abs=1e-12
            )
    assert 'value="2.0"' in _scale_xml('<mass value="1.0"/>', 2.0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"q0": "abc"}, r"Scenarios.q0 must be configurations"),
        ({"q0": [[np.nan, 0.0]]}, "finite configurations"),
        ({"q0": Q0, "t_final": 0.0}, r"Scenarios.t_final must be in \(0, inf\)"),
        ({"q0": Q0, "mass_length": 1.5}, r"mass_length must be in \[0, 1\)"),
        ({"q0": Q0, "saturation": 0.0}, r"saturation must be in \(0, 1\)"),
        ({"q0": Q0, "noise": "loud"}, "noise must be"),
        ({"q0": Q0, "noise": [1e-3, 1e-2, 1.0]}, "noise must be one or two"),
        ({"q0": Q0, "plants": "robot"}, "plants must be a sequence"),
        ({"q0": Q0, "n_jobs": 0}, "n_jobs must be a nonzero integer"),
        ({"q0": Q0, "region_samples": 10**400}, "exceeds the limit"),
    ],
)
def test_bad_scenarios_are_refused(kwargs, match):
    with pytest.raises(pp.ConfigurationError, match=match):
        pp.Scenarios(**kwargs)


def test_bad_calls_are_refused(controllers, scenarios):
    crane = pp.LQR(pp.load_model("overhead_crane"), np.zeros(4))
    with pytest.raises(pp.ConfigurationError, match="compare controllers of one robot"):
        pp.compare([controllers[0], crane], scenarios)
    with pytest.raises(pp.ConfigurationError, match="2 distinct strings"):
        pp.compare(controllers, scenarios, labels=["a", "a"])
    with pytest.raises(pp.ConfigurationError, match="non-empty list"):
        pp.compare([], scenarios)
    with pytest.raises(pp.ConfigurationError, match="must be a pp.Scenarios"):
        pp.compare(controllers, [0.1, 0.0])
    with pytest.raises(pp.ConfigurationError, match="robot has 4"):
        pp.compare([crane], {"q0": Q0})
    with pytest.raises(pp.ConfigurationError, match="made by pp.compare"):
        pp.Comparison(None, None)


def test_the_model_sweep_needs_a_robot():
    # a robot known only by its sizes and names (the RobotLike protocol) cannot be rescaled
    robot = types.SimpleNamespace(name="sizes_only", n=2, s=1, m=1)
    sc = pp.Scenarios(q0=Q0, noise=None, saturation=None)
    with pytest.raises(pp.ConfigurationError, match="SimpleNamespace: give Scenarios"):
        _perturbations(robot, sc, None)
    assert _perturbations(robot, pp.Scenarios(q0=Q0, mass_length=0.0, noise=None), None) == []
