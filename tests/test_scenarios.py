"""The Sec. 6.2 scenario is defined once (``pidpbc_pin.scenarios.SEC_6_2``): it holds the
values printed in the paper, its operating range is the one the checks support, and the CLI,
the README and the library agree with it."""

from __future__ import annotations

import ast
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

import pidpbc_pin as pp
from pidpbc_pin import cli
from pidpbc_pin.scenarios import SEC_6_2, Scenario
from pidpbc_pin.simulation import Trajectory

ROOT = Path(__file__).resolve().parents[1]
#: The same closed loop through the CLI and the API: the same calls, bit for bit.
TOL_SAME_RUN = 1e-12
#: |q(10 s) - q*| of the paper's run [rad, m] (measured ~7e-6).
TOL_FINAL = 1e-4


@pytest.fixture(scope="module")
def robot():
    return SEC_6_2.robot()


def test_values_are_the_ones_printed_in_sec_6_2():
    """The paper: K_D = 0.1, K_P = 1, K_I = 2, k_a = 50, k_u = -500, k_e = 5 (the centre of
    the sweeps), q(0) = (20 deg, -0.6 m), qdot(0) = 0, q_a* = 0 m on (0, 5) s and -0.3 m on
    (5, 10) s, q_u* = 0 always."""
    g = SEC_6_2.gains
    assert (g.ke, g.ka, g.ku, g.KP, g.KI, g.KD) == (5.0, 50.0, -500.0, 1.0, 2.0, 0.1)
    assert SEC_6_2.q0 == (math.radians(20.0), -0.6) and SEC_6_2.v0 == (0.0, 0.0)
    assert SEC_6_2.q_star == (0.0, 0.0)
    assert SEC_6_2.setpoints == ((5.0, (0.0, -0.3)),) and SEC_6_2.t_final == 10.0
    assert SEC_6_2.robot().coordinate_names == ("pendulum", "cart")
    for name, values in SEC_6_2.sweeps.items():
        assert getattr(g, name) in values, name


def test_scenario_is_immutable():
    with pytest.raises(AttributeError):
        SEC_6_2.t_final = 5.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        SEC_6_2.operating_range["pendulum"] = (-1.0, 1.0)  # type: ignore[index]
    with pytest.raises(TypeError):
        SEC_6_2.sweeps["ka"] = (1.0,)  # type: ignore[index]
    assert isinstance(SEC_6_2, Scenario) and pp.SEC_6_2 is SEC_6_2


def _det_k_roots(ctrl):
    """Angles around q_u = 0 where det K(q_u) = 0 (A5 fails), by a root find on a bracket."""

    def f(x):
        return float(np.linalg.det(ctrl.nonlinear_gain([x, 0.0])))

    return brentq(f, -0.6, 0.0, xtol=1e-12), brentq(f, 0.6, 1.4, xtol=1e-12)


def test_operating_range_is_what_the_checks_support(robot):
    """A5 and A7 hold on the range (sampled), the range lies strictly inside the angles where
    det K(q_u) vanishes (root find), and both runs of the scenario stay inside it. The
    README's former (-0.35, 0.87) also passes, with a margin min |det K|/|k_e| 2.7x smaller."""
    ctrl = SEC_6_2.controller(robot, cancel_potential=False)
    lo, hi = SEC_6_2.operating_range["pendulum"]
    report = ctrl.check_gains(samples=256, domain=dict(SEC_6_2.operating_range))
    assert report["A5"].holds and report["A7"].holds, report
    root_lo, root_hi = _det_k_roots(ctrl)
    assert math.degrees(root_lo) == pytest.approx(-21.25, abs=0.01)
    assert math.degrees(root_hi) == pytest.approx(61.25, abs=0.01)
    assert root_lo < lo < 0.0 < hi < root_hi
    dets = [np.linalg.det(ctrl.nonlinear_gain([x, 0.0])) for x in np.linspace(lo, hi, 401)]
    assert max(dets) < 0.0  # one sign on the whole range
    other = ctrl.check_gains(samples=256, domain={"pendulum": (-0.35, 0.87)})
    assert other["A5"].holds and other["A5"].residual < report["A5"].residual / 2
    for cancel in (False, True):
        traj = SEC_6_2.simulate(
            SEC_6_2.controller(robot, cancel_potential=cancel), solver=pp.Solver(n_out=401)
        )
        assert traj.success, traj.message
        assert lo < traj.q[:, 0].min() and traj.q[:, 0].max() < hi, cancel
        assert np.abs(traj.final_error()).max() < TOL_FINAL


def test_simulate_is_the_plain_call(robot):
    ctrl = SEC_6_2.controller(robot, cancel_potential=False)
    a = SEC_6_2.simulate(ctrl, solver=pp.Solver(n_out=51))
    b = pp.simulate(
        ctrl,
        [math.radians(20.0), -0.6],
        t_final=10.0,
        setpoints=[(5.0, [0.0, -0.3])],
        solver=pp.Solver(n_out=51),
    )
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.tau, b.tau)


def test_cli_args_give_the_api_run(capsys, tmp_path, robot):
    argv = [
        "simulate",
        SEC_6_2.model,
        *SEC_6_2.cli_args(),
        "--no-cancel",
        "--quiet",
        "--out",
        str(tmp_path),
    ]
    assert cli.main(argv) == cli.EXIT_OK, capsys.readouterr()
    cli_run = Trajectory.load_npz(tmp_path / f"{SEC_6_2.model}.npz")
    api_run = SEC_6_2.simulate(SEC_6_2.controller(robot, cancel_potential=False))
    np.testing.assert_allclose(cli_run.t, api_run.t, rtol=0, atol=TOL_SAME_RUN)
    np.testing.assert_allclose(cli_run.q, api_run.q, rtol=0, atol=TOL_SAME_RUN)


def _readme_python():
    text = (ROOT / "README.md").read_text()
    (block,) = [b for b in re.findall(r"```python\n(.*?)```", text, re.S) if "pp.Gains(" in b]
    return text, block


def test_readme_shows_the_scenario():
    """The README types the scenario out for the reader: these lines must be SEC_6_2's."""
    text, block = _readme_python()
    calls = {}
    for node in ast.walk(ast.parse(block)):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            calls.setdefault(node.func.attr, node)
    gains = {k.arg: ast.literal_eval(k.value) for k in calls["Gains"].keywords}
    assert pp.Gains(**gains) == SEC_6_2.gains
    pidpbc = {k.arg: k.value for k in calls["PIDPBC"].keywords}
    assert tuple(ast.literal_eval(pidpbc["q_star"])) == SEC_6_2.q_star
    domain = ast.literal_eval(calls["check_gains"].keywords[0].value)
    assert domain == dict(SEC_6_2.operating_range)
    sim = {k.arg: k.value for k in calls["simulate"].keywords}
    assert ast.literal_eval(sim["t_final"]) == SEC_6_2.t_final
    setpoints = ast.literal_eval(sim["setpoints"])
    assert [(t, tuple(q)) for t, q in setpoints] == list(SEC_6_2.setpoints)
    assert "np.deg2rad(20), -0.6" in ast.unparse(sim["q0"])
    (line,) = [ln for ln in text.splitlines() if ln.startswith("pidpbc simulate")]
    assert f"--gains {SEC_6_2.cli_gains()} " in line
