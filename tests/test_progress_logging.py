"""Long calls show a tqdm bar on stderr when asked (``progress=True``), none by default, and
the library reports through ``logging.getLogger("pidpbc_pin")`` (its children, one per
module), never ``print``."""

from __future__ import annotations

import ast
import logging
from pathlib import Path

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import _progress
from pidpbc_pin.errors import ConfigurationError

PACKAGE = Path(pp.__file__).parent
DOMAIN = {"pendulum": (-0.5, 0.5), "cart": (-1.0, 1.0)}
#: Small budgets: the bars and records are under test, not the results.
TUNE = dict(domain=DOMAIN, samples=32, maxiter=2, popsize=4, region_samples=64)


@pytest.fixture(scope="module")
def robot():
    return pp.load_model("cart_pendulum_incline")


@pytest.fixture(scope="module")
def ctrl(robot):
    return pp.PIDPBC(robot, pp.SEC_6_2.gains, [0.0, 0.0], cancel_potential=False)


def _bar_lines(err: str, desc: str) -> list[str]:
    """The states of the bar ``desc`` that tqdm drew on stderr (carriage returns split)."""
    return [s for s in err.replace("\r", "\n").split("\n") if s.startswith(f"{desc}:")]


# ---------------------------------------------------------------------------- bars
def test_tune_gains_counts_its_evaluations_on_a_bar(robot, capsys):
    res = pp.tune_gains(robot, [0.0, 0.0], progress=True, **TUNE)
    lines = _bar_lines(capsys.readouterr().err, "tune_gains")
    assert lines, "no tune_gains bar"
    # tqdm's last state counts every objective evaluation of the search
    assert f"{res.evaluations}evaluation" in lines[-1].replace(" ", ""), lines[-1]


def test_region_of_attraction_counts_its_minimisations(ctrl, capsys):
    pp.region_of_attraction(ctrl, DOMAIN, samples=128, progress=True)
    lines = _bar_lines(capsys.readouterr().err, "region_of_attraction")
    assert lines and "minimisation" in lines[-1], lines
    count = int(lines[-1].split(":")[1].split("minimisation")[0])
    assert count >= 1  # the binding samples are refined (refine=True)
    pp.region_of_attraction(ctrl, DOMAIN, samples=128, progress=True, refine=False)
    lines = _bar_lines(capsys.readouterr().err, "region_of_attraction")
    assert lines and int(lines[-1].split(":")[1].split("minimisation")[0]) == 0


def test_basin_map_and_simulate_many_count_their_runs(ctrl, capsys):
    pp.basin_map(ctrl, {"pendulum": [0.1, 0.2, 0.3]}, 0.3, n_jobs=1, progress=True)
    lines = _bar_lines(capsys.readouterr().err, "simulate_many")
    assert lines and "3/3" in lines[-1], lines
    pp.simulate_many(ctrl, [[0.1, 0.0], [0.2, 0.0]], t_final=0.3, n_jobs=1, progress=True)
    lines = _bar_lines(capsys.readouterr().err, "simulate_many")
    assert lines and "2/2" in lines[-1], lines


def test_compare_counts_its_stages(ctrl, robot, capsys):
    lqr = pp.LQR(robot, [0.0, 0.0])
    sc = pp.Scenarios(
        q0=[0.1, 0.0],
        t_final=0.5,
        horizon="fixed",
        region_samples=64,
        mass_length=0.0,
        noise=None,
        saturation=None,
        domain=DOMAIN,
    )
    pp.compare([ctrl, lqr], sc, progress=True)
    lines = _bar_lines(capsys.readouterr().err, "compare")
    # per controller: nominal runs, certified region, robustness runs (no grid: no basin)
    assert lines and "6/6" in lines[-1], lines


@pytest.mark.parametrize(
    "call",
    [
        lambda robot, ctrl: pp.tune_gains(robot, [0.0, 0.0], **TUNE),
        lambda robot, ctrl: pp.region_of_attraction(ctrl, DOMAIN, samples=128),
        lambda robot, ctrl: pp.basin_map(ctrl, {"pendulum": [0.1, 0.2]}, 0.3, n_jobs=1),
        lambda robot, ctrl: pp.simulate_many(ctrl, [[0.1, 0.0]] * 2, t_final=0.3, n_jobs=1),
    ],
    ids=["tune_gains", "region_of_attraction", "basin_map", "simulate_many"],
)
def test_no_bar_by_default(robot, ctrl, capsys, call):
    call(robot, ctrl)
    assert capsys.readouterr().err == ""


def test_an_inner_call_does_not_tick_the_outer_bar(ctrl, capsys):
    """``tune_gains`` computes a region for its result: that call's minimisations must not
    be counted as evaluations (the inner call runs with no bar current)."""
    with _progress.bar(True, "outer", unit="step"):
        pp.region_of_attraction(ctrl, DOMAIN, samples=128)
        _progress.advance()
    lines = _bar_lines(capsys.readouterr().err, "outer")
    assert lines and lines[-1].replace(" ", "").startswith("outer:1step"), lines


def test_progress_must_be_a_flag(ctrl):
    with pytest.raises(ConfigurationError, match="progress must be True or False"):
        pp.region_of_attraction(ctrl, DOMAIN, samples=16, progress="yes")
    with pytest.raises(ConfigurationError, match="progress must be True or False"):
        pp.basin_map(ctrl, {"pendulum": [0.1]}, 0.3, n_jobs=1, progress=1)


def test_a_bar_is_closed_when_the_call_raises(ctrl, capsys):
    with pytest.raises(ConfigurationError):
        pp.region_of_attraction(ctrl, {"pendulum": (0.2, 0.5)}, samples=16, progress=True)
    err = capsys.readouterr().err
    assert err.endswith("\n")  # the bar's line is ended
    assert _progress._CURRENT.get() is None


# ---------------------------------------------------------------------------- logging
def test_long_calls_log_their_start_and_end(ctrl, caplog):
    with caplog.at_level(logging.DEBUG, logger="pidpbc_pin"):
        pp.region_of_attraction(ctrl, DOMAIN, samples=64)
    records = [r for r in caplog.records if r.name == "pidpbc_pin.analysis.region"]
    messages = [r.getMessage() for r in records]
    assert "region_of_attraction: started" in messages
    done = [r for r in records if r.getMessage().startswith("region_of_attraction: done in")]
    assert len(done) == 1 and done[0].levelno == logging.INFO


def test_batches_basins_and_checks_log_what_they_found(robot, ctrl, caplog):
    with caplog.at_level(logging.DEBUG, logger="pidpbc_pin"):
        pp.basin_map(ctrl, {"pendulum": [0.1, 0.2]}, 0.3, n_jobs=1)
        pp.check_assumptions(robot, samples=16)
    by_name = {r.name: r.getMessage() for r in caplog.records}
    assert by_name["pidpbc_pin.batch"].startswith("simulate_many: 2 runs on serial")
    assert by_name["pidpbc_pin.analysis.basin"].startswith("basin_map: 2 points")
    assert "in class: True" in by_name["pidpbc_pin.assumptions"]
    assert all(r.name.startswith("pidpbc_pin") for r in caplog.records)


def test_nothing_is_logged_at_warning_by_a_good_call(ctrl, caplog):
    with caplog.at_level(logging.WARNING, logger="pidpbc_pin"):
        pp.region_of_attraction(ctrl, DOMAIN, samples=64)
    assert not caplog.records


def test_the_package_logger_has_a_null_handler_and_no_other():
    logger = logging.getLogger("pidpbc_pin")
    assert any(isinstance(h, logging.NullHandler) for h in logger.handlers)
    assert all(isinstance(h, logging.NullHandler) for h in logger.handlers)


def _prints(path: Path) -> list[tuple[int, str]]:
    """(line, innermost enclosing function) of every call of the builtin ``print``."""
    found: list[tuple[int, str]] = []

    class Finder(ast.NodeVisitor):
        def __init__(self) -> None:
            self.stack = ["<module>"]

        def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
            self.stack.append(node.name)
            self.generic_visit(node)
            self.stack.pop()

        visit_AsyncFunctionDef = visit_FunctionDef

        def visit_Call(self, node: ast.Call) -> None:
            if isinstance(node.func, ast.Name) and node.func.id == "print":
                found.append((node.lineno, self.stack[-1]))
            self.generic_visit(node)

    Finder().visit(ast.parse(path.read_text(encoding="utf-8")))
    return found


def test_the_library_never_prints():
    """Only the commands print: ``pidpbc`` (cli.py) and ``python -m pidpbc_pin.models``
    (its ``main``, which lists the files it wrote)."""
    offenders = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel == "cli.py":
            continue
        calls = _prints(path)
        if rel == "models.py":
            calls = [c for c in calls if c[1] != "main"]
        if calls:
            offenders[rel] = calls
    assert not offenders, offenders


def test_the_print_finder_finds_a_print(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    print('x')\n\nprint('y')\n", encoding="utf-8")
    assert _prints(probe) == [(2, "f"), (4, "<module>")]


def test_a_generator_seed_and_a_bar_together(robot, capsys):
    """The two conventions of this release in one call (progress on stderr, seed recorded)."""
    res = pp.tune_gains(robot, [0.0, 0.0], seed=np.random.default_rng(2), progress=True, **TUNE)
    assert isinstance(res.seed, int) and _bar_lines(capsys.readouterr().err, "tune_gains")
