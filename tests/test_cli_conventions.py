"""The ``pidpbc`` command keeps the conventions of command-line tools: ``--version``,
``python -m pidpbc_pin``, help text for every option, the exit statuses in ``--help``,
``--json`` summaries, ``-v``/``-q`` as logging levels, tqdm progress on a terminal."""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

import pidpbc_pin as pp
from pidpbc_pin import cli

REPO = Path(__file__).resolve().parents[1]
PAPER_GAINS = pp.SEC_6_2.cli_gains()


def run_main(capsys, *args: str) -> tuple[int, str, str]:
    try:
        code = cli.main(list(args))
    except SystemExit as exc:  # argparse's --help, --version and usage errors
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def _env() -> dict[str, str]:
    """This source tree first on the path of a child interpreter."""
    path = os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return {**os.environ, "PYTHONPATH": path}


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _simulate_args(tmp_path: Path, *extra: str) -> list[str]:
    return [
        "simulate",
        "cart_pendulum_incline",
        "--gains",
        PAPER_GAINS,
        "--q-star",
        "0",
        "0",
        "--q0",
        "0.1",
        "-0.2",
        "--t-final",
        "0.5",
        "--out",
        str(tmp_path / "o"),
        *extra,
    ]


# ---------------------------------------------------------------------------- version
def test_version_prints_the_package_version_and_exits_0(capsys):
    code, out, err = run_main(capsys, "--version")
    assert code == cli.EXIT_OK, err
    assert out == f"pidpbc {pp.__version__}\n"


def test_python_dash_m_is_the_command():
    proc = subprocess.run(
        [sys.executable, "-m", "pidpbc_pin", "--version"],
        capture_output=True,
        text=True,
        env=_env(),
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == f"pidpbc {pp.__version__}\n"
    proc = subprocess.run(
        [sys.executable, "-m", "pidpbc_pin", "check", "no_such_robot"],
        capture_output=True,
        text=True,
        env=_env(),
        timeout=120,
    )
    assert proc.returncode == cli.EXIT_BAD_INPUT
    assert proc.stderr.startswith("pidpbc: error: URDF file not found: 'no_such_robot'")
    assert "Traceback" not in proc.stderr


# ---------------------------------------------------------------------------- help
def test_every_option_of_every_command_has_help_text():
    missing = []
    for name, sub in _subcommands(cli.build_parser()).items():
        for action in sub._actions:
            if not (action.help and action.help.strip()) or action.help == argparse.SUPPRESS:
                missing.append((name, action.option_strings or action.dest))
    assert not missing, missing


@pytest.mark.parametrize("command", ["tune", "simulate", "equilibria", "check"])
def test_actuated_has_help_everywhere(command):
    sub = _subcommands(cli.build_parser())[command]
    (actuated,) = [a for a in sub._actions if "--actuated" in a.option_strings]
    assert "actuated joints" in actuated.help and "<transmission>" in actuated.help


def test_help_lists_every_exit_status(capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    code, out, _ = run_main(capsys, "--help")
    assert code == 0
    epilog = out[out.index("exit status:") :]
    for status, words in (
        (cli.EXIT_OK, "success"),
        (cli.EXIT_NOT_IN_CLASS, "not in class"),
        (cli.EXIT_NOT_CONVERGED, "did not converge"),
        (cli.EXIT_BAD_INPUT, "bad input"),
        (cli.EXIT_INTERRUPTED, "interrupted"),
    ):
        line = next(x for x in epilog.splitlines() if x.strip().startswith(str(status)))
        assert line, status
        assert words in epilog, words
    assert max(len(x) for x in out.splitlines()) <= 80


# ---------------------------------------------------------------------------- --json
def test_simulate_json_is_a_complete_machine_readable_summary(capsys, tmp_path):
    code, out, err = run_main(capsys, *_simulate_args(tmp_path, "--json", "-q"))
    summary = json.loads(out)  # stdout holds the JSON and nothing else
    assert code == summary["exit_status"]
    traj = pp.Trajectory.load_npz(tmp_path / "o" / "cart_pendulum_incline.npz")
    assert summary["status"] == traj.status == "success"
    assert summary["converged"] is traj.converged
    assert code == (cli.EXIT_OK if traj.converged else cli.EXIT_NOT_CONVERGED)
    assert summary["coordinate_names"] == ["pendulum", "cart"]
    assert summary["final_error"] == dict(
        zip(traj.coordinate_names, traj.final_error().tolist(), strict=True)
    )
    ts = traj.segments()[-1].settling_time(reference="peak")
    assert summary["settling_time"] == (ts if ts == ts and abs(ts) != float("inf") else None)
    assert summary["convergence"]["reason"] == traj.convergence().reason
    assert summary["t_final"] == 0.5 and summary["t_end"] == pytest.approx(0.5)
    written = [Path(f) for f in summary["files"]]
    assert {f.name for f in written} >= {"cart_pendulum_incline.npz", "cart_pendulum_incline.csv"}
    assert all(f.is_file() for f in written)
    assert "wrote" not in out and "Traceback" not in err


def test_simulate_json_of_a_run_that_stops_reports_it(capsys, tmp_path):
    args = _simulate_args(tmp_path, "--json", "-q")
    args[args.index("--gains") + 1] = "ke=5,ka=100,ku=-500,KP=1,KI=2,KD=0.1"  # det K -> 0
    args[args.index("--t-final") + 1] = "2"
    q0 = args.index("--q0")
    args[q0 + 1 : q0 + 3] = map(repr, pp.SEC_6_2.q0)  # (20 deg, -0.6 m)
    code, out, _ = run_main(capsys, *args)
    summary = json.loads(out)
    assert code == cli.EXIT_NOT_CONVERGED == summary["exit_status"]
    assert summary["status"] == "singular_gain" and summary["converged"] is False
    assert summary["success"] is False and "A5" in summary["message"]


def test_tune_json_has_the_gains_and_the_evidence(capsys):
    code, out, _ = run_main(
        capsys,
        "tune",
        "cart_pendulum_incline",
        "--q-star",
        "0",
        "0",
        "--domain",
        "pendulum=-0.5:0.5",
        "cart=-1:1",
        "--samples",
        "32",
        "--maxiter",
        "2",
        "--json",
        "-q",
    )
    assert code == cli.EXIT_OK
    result = json.loads(out)
    assert set(result["gains"]) == {"ke", "ka", "ku", "KP", "KI", "KD"}
    for key in ("decay_rate", "poles", "gain_report", "region", "samples", "seed", "domain"):
        assert key in result, key
    assert result["samples"] == 32 and result["seed"] == 0


# ---------------------------------------------------------------------------- -v / -q
@pytest.mark.parametrize(
    ("flags", "level"),
    [
        ((), logging.WARNING),
        (("-v",), logging.INFO),
        (("-vv",), logging.DEBUG),
        (("-v", "-v", "-v"), logging.DEBUG),
        (("-q",), logging.WARNING),
        (("-qq",), logging.ERROR),
    ],
)
def test_verbosity_sets_the_library_logger_level_for_the_command(monkeypatch, flags, level):
    seen = {}

    def command(args):
        seen["level"] = logging.getLogger("pidpbc_pin").level
        return cli.EXIT_OK

    monkeypatch.setattr(cli, "_cmd_check", command)
    before = logging.getLogger("pidpbc_pin").level
    assert cli.main(["check", "cart_pole", *flags]) == cli.EXIT_OK
    assert seen["level"] == level
    assert logging.getLogger("pidpbc_pin").level == before  # restored after the command


def test_verbose_shows_the_library_records(capsys):
    code, _, err = run_main(capsys, "check", "cart_pendulum_incline", "--samples", "16", "-vv")
    assert code == cli.EXIT_OK
    assert "pidpbc: debug: check_assumptions: 'cart_pendulum_incline' in class: True" in err
    code, _, err = run_main(capsys, "check", "cart_pendulum_incline", "--samples", "16")
    assert code == cli.EXIT_OK and err == ""  # WARNING by default: no record of a good run


def test_warnings_show_by_default_and_double_quiet_hides_them(capsys, monkeypatch):
    def command(args):
        cli._log.warning("no plots: a reason")  # a warning of the command
        return cli.EXIT_OK

    monkeypatch.setattr(cli, "_cmd_check", command)
    for flags, shown in (((), True), (("-q",), True), (("-qq",), False)):
        code, out, err = run_main(capsys, "check", "cart_pole", *flags)
        assert code == cli.EXIT_OK and out == ""
        assert (err == "pidpbc: warning: no plots: a reason\n") is shown, (flags, err)
        assert shown or err == ""


def test_quiet_still_accepts_the_long_option(capsys, tmp_path):
    code, out, err = run_main(capsys, *_simulate_args(tmp_path, "--quiet"))
    assert code in (cli.EXIT_OK, cli.EXIT_NOT_CONVERGED), err
    assert "wrote" in out


# ---------------------------------------------------------------------------- progress
class _Terminal:
    """A stderr that says it is a terminal and keeps what is written."""

    def __init__(self) -> None:
        self.parts: list[str] = []

    def write(self, text: str) -> int:
        self.parts.append(text)
        return len(text)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return True


def test_simulate_draws_a_tqdm_bar_on_a_terminal_and_none_with_quiet(monkeypatch, tmp_path):
    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    code = cli.main(_simulate_args(tmp_path))
    assert code in (cli.EXIT_OK, cli.EXIT_NOT_CONVERGED)
    text = "".join(term.parts)
    assert "simulate [" in text and "100% t = 0.50 / 0.5 s" in text, text
    assert text.endswith("\n")  # the bar's line ended before the command returned
    term.parts.clear()
    cli.main(_simulate_args(tmp_path, "-q"))
    assert "simulate [" not in "".join(term.parts)


def test_no_bar_when_stderr_is_not_a_terminal(capsys, tmp_path):
    code, _, err = run_main(capsys, *_simulate_args(tmp_path))
    assert code in (cli.EXIT_OK, cli.EXIT_NOT_CONVERGED)
    assert "simulate [" not in err and "\r" not in err


def test_tune_asks_for_a_bar_on_a_terminal_only(monkeypatch):
    seen = {}

    def fake(*args, progress=False, **kwargs):
        seen["progress"] = progress
        raise pp.GainError("no gains here")

    monkeypatch.setattr("pidpbc_pin.analysis.tuning.tune_gains", fake)
    argv = ["tune", "cart_pendulum_incline", "--q-star", "0", "0"]
    monkeypatch.setattr(cli, "_stderr_is_a_terminal", lambda: True)
    assert cli.main(argv) == cli.EXIT_NOT_IN_CLASS and seen["progress"] is True
    assert cli.main([*argv, "-q"]) == cli.EXIT_NOT_IN_CLASS and seen["progress"] is False
    monkeypatch.setattr(cli, "_stderr_is_a_terminal", lambda: False)
    assert cli.main(argv) == cli.EXIT_NOT_IN_CLASS and seen["progress"] is False
