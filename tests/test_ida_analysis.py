"""IDA-PBC in the analysis layer: its certified region, its tuning, the CLI's method.

The region's level is checked against the controller's closed-form certificate
(``certified_level``, the interval ends' V_p), its states by runs on Pinocchio's ``aba``
(H_d never increases, the run converges), its torque-limited version against the torque
evaluated at sampled states.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import cli
from pidpbc_pin.models import urdf_path

ROBOTS = ("cart_pole", "cart_pendulum_incline", "inertia_wheel_pendulum")
T_FINAL = {"cart_pole": 15.0, "cart_pendulum_incline": 15.0, "inertia_wheel_pendulum": 5.0}
#: H_d(t) may rise above its past minimum by the run's integration error only (relative to
#: H_d(0), rtol 1e-9 on the state).
BALANCE_TOL = 1e-5
#: how the runs here integrate [rel, abs]
SOLVER = pp.Solver(rtol=1e-9, atol=1e-11)


@pytest.fixture(scope="module", params=ROBOTS)
def ida(request: pytest.FixtureRequest) -> pp.IDAPBC:
    robot = pp.load_model(request.param)
    return pp.IDAPBC(robot, np.zeros(robot.n))


@pytest.fixture(scope="module")
def region(ida: pp.IDAPBC) -> pp.RegionEstimate:
    return pp.region_of_attraction(ida, samples=256, seed=0, torque_limits=None)


# ------------------------------------------------------------------ item 2: the region
def test_region_level_below_certificate(ida: pp.IDAPBC, region: pp.RegionEstimate) -> None:
    """level <= certified_level (the interval ends' V_p, the exact minimum of V_d there);
    equal when the interval binds; > 0; the evidence says its domain and samples."""
    c_star = ida.certified_level()
    assert 0.0 < region.level <= c_star * (1 + 1e-12)
    if region.binding == "interval":
        assert region.level == pytest.approx(c_star, rel=1e-12)
        assert ida.lyapunov(region.binding_q, np.zeros(ida.robot.n)) == pytest.approx(c_star)
    else:
        assert region.binding == "domain"
    lo, hi = region.domain
    assert lo[ida.r] >= ida.interval[0] and hi[ida.r] <= ida.interval[1]
    assert region.samples == 256 and region.seed == 0
    assert "256 seeded samples" in str(region)
    assert region.lyapunov.startswith("H_d")
    assert 0.0 < region.fraction < 1.0


def test_region_states_converge(ida: pp.IDAPBC, region: pp.RegionEstimate) -> None:
    """3 seeded states of the region (with velocity): each in ``ida.contains`` (the region
    is inside the controller's certified set), H_d non-increasing, the run converges."""
    qs, vs = region.sample(3, seed=1)
    for q0, v0 in zip(qs, vs, strict=True):
        assert region.contains(q0, v0) and ida.contains(q0, v0)
        assert ida.lyapunov(q0, v0) <= region.level
        traj = pp.simulate(ida, q0, v0, t_final=T_FINAL[ida.robot.name], solver=SOLVER)
        assert traj.status == "success", traj.message
        Hd = np.asarray(traj.H_d)
        assert np.max(np.diff(Hd)) <= BALANCE_TOL * max(Hd[0], 1e-12)
        assert traj.converged, (ida.robot.name, q0, v0, traj.q[-1])


def test_region_outside_points() -> None:
    """A state above the level, and a configuration with q_r beyond the interval, are not
    in the region."""
    ida = pp.IDAPBC(pp.load_model("cart_pole"), np.zeros(2))
    reg = pp.region_of_attraction(ida, samples=128, torque_limits=None)
    q = np.zeros(2)
    q[ida.r] = 1.01 * ida.interval[1]
    assert not reg.contains(q)
    v = np.zeros(2)
    v[0] = 1.0
    while ida.lyapunov(np.zeros(2), v) <= reg.level:
        v *= 2.0
    assert not reg.contains(np.zeros(2), v)
    assert reg.contains(np.zeros(2), 1e-6 * v)


def test_torque_limit_shrinks_region() -> None:
    """With a limit below the unlimited region's peak torque the level drops, the torque
    binds, and on seeded states of the new region |tau| stays within the limit (up to the
    samples' evidence: checked at 40 states drawn in it)."""
    ida = pp.IDAPBC(pp.load_model("cart_pole"), np.zeros(2))
    free = pp.region_of_attraction(ida, samples=256, torque_limits=None)
    assert free.peak_torque is not None
    bound = 0.3 * float(free.peak_torque[0])
    tight = pp.region_of_attraction(ida, samples=256, torque_limits=bound)
    assert tight.binding == "torque"
    assert 0.0 < tight.level < free.level
    assert tight.binding_state is not None
    x = tight.binding_state
    n = ida.robot.n
    assert np.max(np.abs(ida.torque(x[:n], x[n:]))) == pytest.approx(bound, rel=1e-6)
    assert ida.lyapunov(x[:n], x[n:]) == pytest.approx(tight.level)
    qs, vs = tight.sample(40, seed=2)
    peak = max(np.max(np.abs(ida.torque(q, v))) for q, v in zip(qs, vs, strict=True))
    assert peak <= bound * (1 + 1e-6)
    # a limit above the peak changes nothing
    loose = pp.region_of_attraction(ida, samples=256, torque_limits=10 * free.peak_torque[0])
    assert loose.level == pytest.approx(free.level) and loose.binding == free.binding


# ------------------------------------------------------------------ item 3: tuning
@pytest.fixture(scope="module")
def tuned() -> tuple[pp.Robot, object]:
    robot = pp.load_model("inertia_wheel_pendulum")
    res = pp.tune_gains(robot, np.zeros(2), method="idapbc", seed=0, maxiter=10, samples=128)
    return robot, res


def test_tune_idapbc_result(tuned: tuple[pp.Robot, object]) -> None:
    """An IDAPBC whose conditions hold (check_idapbc with its M_d*), decay_rate = -max Re of
    its poles, at least the untuned default's decay, and a region with evidence."""
    robot, res = tuned
    ctrl = res.controller
    assert isinstance(ctrl, pp.IDAPBC)
    assert res.decay_rate == pytest.approx(-float(ctrl.poles().real.max()), rel=1e-12)
    assert pp.check_idapbc(robot, np.zeros(2), inertia=ctrl.inertia).holds
    assert res.report.holds
    default = pp.IDAPBC(robot, np.zeros(2))
    assert res.default_decay_rate == pytest.approx(-float(default.poles().real.max()))
    assert res.decay_rate >= res.default_decay_rate * (1 - 1e-9)
    assert res.region.level > 0 and res.region.lyapunov.startswith("H_d")
    assert "Tuned IDA-PBC" in str(res) and res.to_dict()["method"] == "idapbc"


def test_tune_idapbc_reproducible(tuned: tuple[pp.Robot, object]) -> None:
    """Same seed, same design (to the bit); the search is seeded."""
    robot, res = tuned
    again = pp.tune_gains(robot, np.zeros(2), method="idapbc", seed=0, maxiter=10, samples=128)
    assert (again.kappa, again.rho, again.nu) == (res.kappa, res.rho, res.nu)
    assert np.array_equal(again.controller.K_v, res.controller.K_v)
    assert again.decay_rate == res.decay_rate


def test_tune_idapbc_torque_limit() -> None:
    """A limit the decay optimum's region exceeds: P and K_v scaled down, the note says so,
    the region's sampled states keep |tau| within the limit."""
    robot = pp.load_model("cart_pole")
    res = pp.tune_gains(
        robot, np.zeros(2), method="idapbc", seed=0, maxiter=10, samples=128, torque_limits=5.0
    )
    assert res.region.torque_limit is not None and res.region.torque_limit[0] == 5.0
    assert any("torque limit binds" in n for n in res.notes)
    assert res.peak_torque is not None and res.peak_torque[0] <= 5.0 * (1 + 1e-6)
    assert pp.check_idapbc(robot, np.zeros(2), inertia=res.controller.inertia).holds


def test_tune_idapbc_region_objective() -> None:
    """objective "region": decay x region share, at least the untuned default's score on the
    same samples (the default is a candidate), and the value is that product."""
    robot = pp.load_model("cart_pole")
    res = pp.tune_gains(
        robot, np.zeros(2), method="idapbc", objective="region", seed=0, maxiter=10,
        samples=128, torque_limits=None,
    )  # fmt: skip
    assert res.objective == "region"
    assert res.value == pytest.approx(res.decay_rate * res.region.fraction, rel=1e-12)
    default = pp.IDAPBC(robot, np.zeros(2))
    reg = pp.region_of_attraction(default, samples=128, seed=0, torque_limits=None)
    assert res.value >= -float(default.poles().real.max()) * reg.fraction * (1 - 1e-9)
    assert res.report.holds
    with pytest.raises(pp.ConfigurationError, match="objective"):
        pp.tune_gains(robot, np.zeros(2), method="idapbc", objective="speed")


def test_tune_unknown_method() -> None:
    with pytest.raises(pp.ConfigurationError, match="pidpbc.*idapbc"):
        pp.tune_gains(pp.load_model("cart_pole"), np.zeros(2), method="lqr")


def test_tune_idapbc_outside_setting() -> None:
    """Two unactuated coordinates: the IDA-PBC's failed condition named."""
    with pytest.raises(pp.IdaPbcError, match="unactuated"):
        pp.tune_gains(pp.load_model("spherical_pendulum_puck"), np.zeros(4), method="idapbc")


# ------------------------------------------------------------------ item 5: check, CLI
ARM = (Path(__file__).parent / "data" / "acrobot.urdf").read_text()


def _main(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = cli.main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_find_actuations_ida_column() -> None:
    """Each choice carries the IDA-PBC verdict: the cart-pole with the cart actuated holds
    (q_r = pole), with the pole actuated it fails a named condition; the two-link arm of
    Spong fails the potential condition for both choices (as check_idapbc says)."""
    table = pp.find_actuations("cart_pole")
    by = {c.actuated: c for c in table}
    assert by[("cart",)].idapbc == "holds (q_r = pole)"
    bad = by[("pole",)].idapbc
    assert bad.startswith("fails ")
    name = bad.removeprefix("fails ").partition(":")[0]
    robot = pp.Robot.from_urdf(urdf_path("cart_pole").read_text(), ["pole"])
    assert [r.name for r in pp.check_idapbc(robot).failed()][0] == name
    text = str(table)
    assert "IDA-PBC" in text and "holds (q_r = pole)" in text
    assert table.to_dict()["choices"][0]["idapbc"] == "holds (q_r = pole)"
    arm = pp.find_actuations(ARM)
    assert all(c.idapbc.startswith("fails potential on q_r") for c in arm)


def test_cli_check_says_ida(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _main(capsys, "check", "cart_pole")
    assert code == cli.EXIT_OK
    assert "IDA-PBC (total energy shaping, at q = 0): holds (q_r = pole)" in out
    code, out, _ = _main(capsys, "check", "spherical_pendulum_puck", "--json")
    verdict = json.loads(out)["idapbc"]
    assert verdict["holds"] is False and verdict["verdict"].startswith("fails degree one")


def test_cli_tune_and_simulate_idapbc(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """tune --method idapbc prints the tuned IDA-PBC; simulate --method idapbc runs check ->
    tune -> simulate and converges (exit 0); the PID-PBC options are refused with it."""
    base = ("inertia_wheel_pendulum", "--q-star", "0", "0")
    code, out, _ = _main(capsys, "tune", *base, "--method", "idapbc", "--maxiter", "5")
    assert code == cli.EXIT_OK and "Tuned IDA-PBC" in out and "--method idapbc" in out
    code, out, err = _main(
        capsys, "simulate", *base, "--method", "idapbc", "--q0", "0.1", "0",
        "--t-final", "5", "--out", str(tmp_path), "-q", "--json",
    )  # fmt: skip
    assert code == cli.EXIT_OK, err
    summary = json.loads(out)
    assert summary["converged"] is True and "IDA-PBC tuned" in err
    code, _, err = _main(
        capsys, "simulate", *base, "--method", "idapbc", "--gains", "ke=1,ka=1,ku=1",
        "--out", str(tmp_path),
    )  # fmt: skip
    assert code == cli.EXIT_BAD_INPUT and "--gains" in err
    code, _, err = _main(capsys, "simulate", *base, "--out", str(tmp_path))
    assert code == cli.EXIT_BAD_INPUT and "required: --gains" in err


def test_cli_idapbc_outside_setting(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, _, err = _main(
        capsys, "tune", "spherical_pendulum_puck", "--q-star", "0", "0", "0", "0",
        "--method", "idapbc",
    )  # fmt: skip
    assert code == cli.EXIT_NOT_IN_CLASS and "IDA-PBC does not apply" in err
    assert "degree one" in err


def test_furuta_outside_the_class_gets_the_ida_path(capsys: pytest.CaptureFixture[str]) -> None:
    """The Furuta pendulum (tests/data/furuta.urdf, arm actuated) fails A3 of the PID-PBC
    class; find_actuations and check say the IDA-PBC holds, and its path check -> tune ->
    certify -> simulate converges from states of the tuned controller's region."""
    urdf = Path(__file__).parent / "data" / "furuta.urdf"
    by = {c.actuated: c for c in pp.find_actuations(urdf.read_text())}
    assert not by[("arm",)].in_class and by[("arm",)].first_failure == "A3"
    assert by[("arm",)].idapbc == "holds (q_r = pendulum)"
    code, out, _ = _main(capsys, "check", str(urdf), "--actuated", "arm")
    assert code == cli.EXIT_NOT_IN_CLASS
    assert "holds (q_r = pendulum)" in out and "--method idapbc" in out
    robot = pp.Robot.from_urdf(urdf.read_text(), actuated=["arm"])
    res = pp.tune_gains(robot, np.zeros(2), method="idapbc", seed=0, maxiter=5, samples=128)
    assert res.report.holds and res.decay_rate >= res.default_decay_rate * (1 - 1e-9)
    qs, vs = res.region.sample(2, seed=3)
    for q0, v0 in zip(qs, vs, strict=True):
        traj = pp.simulate(res.controller, q0, v0, t_final=5.0, solver=SOLVER)
        assert traj.converged, (q0, v0, traj.q[-1])
