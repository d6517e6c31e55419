"""The ``pidpbc`` command: exit codes, messages and files, on good and bad input.

Most cases call :func:`pidpbc_pin.cli.main` in-process (capsys holds stdout and stderr); a
few run the installed console script as a subprocess, to see what a shell sees: the exit
status, the messages, and no traceback. Exit codes (README): 0 success (``check``: in
class), 1 not in class or a simulation that stopped early, 2 bad input.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin import cli
from pidpbc_pin.simulation import Trajectory

PAPER_GAINS = pp.SEC_6_2.cli_gains()  # Sec. 6.2
Q0_PAPER = tuple(map(repr, pp.SEC_6_2.q0))  # (20 deg, -0.6 m)
#: The CLI's trajectory must be the API's bit for bit (same calls, same defaults).
TOL_SAME_RUN = 1e-12

#: A Furuta pendulum: the arm's inertia m_aa depends on the pendulum angle (A3 fails).
FURUTA_URDF = (Path(__file__).parent / "data" / "furuta.urdf").read_text()


def run_main(capsys, *args: str) -> tuple[int, str, str]:
    """``pidpbc ARGS`` in-process: (exit code, stdout, stderr); argparse exits count too."""
    try:
        code = cli.main(list(args))
    except SystemExit as exc:  # argparse usage errors
        code = int(exc.code)
    out, err = capsys.readouterr()
    return code, out, err


def console_command() -> list[str]:
    """The installed ``pidpbc`` script next to this interpreter, else ``python -m``."""
    script = Path(sys.executable).with_name("pidpbc")
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    found = shutil.which("pidpbc")
    return [found] if found else [sys.executable, "-m", "pidpbc_pin.cli"]


def run_console(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        console_command() + list(args), cwd=cwd, capture_output=True, text=True, timeout=300
    )


@pytest.fixture(scope="module")
def double_pendulum_urdf() -> str:
    robot = pp.Robot.from_example_robot_data("double_pendulum", actuated=["joint1"])
    assert robot.source and os.path.isfile(robot.source)
    return robot.source


@pytest.fixture
def cart_pole_file(tmp_path) -> Path:
    """A user's URDF file (the bundled cart-pole's text, which has <transmission>s)."""
    path = tmp_path / "my_cart_pole.urdf"
    path.write_text(pp.load_model("cart_pole").urdf_xml, encoding="utf-8")
    return path


# ---------------------------------------------------------------------------- check
def test_check_bundled_model_in_class(capsys):
    code, out, err = run_main(capsys, "check", "cart_pendulum_incline", "--samples", "64")
    assert code == cli.EXIT_OK, err
    assert "Assumptions of Romero et al. 2018 for robot 'cart_pendulum_incline'" in out
    assert "In class (A1-A4, A6): yes." in out
    assert "Evidence on 64 seeded samples (seed 0)" in out
    for name in ("A1", "A2", "A3", "A4", "A6", "A8", "A9"):
        assert re.search(rf"^{name}\s+(yes|NO)\s", out, re.M), name
    assert err == ""


def test_check_urdf_file_with_and_without_actuated(capsys, cart_pole_file):
    code, out, _ = run_main(
        capsys, "check", str(cart_pole_file), "--actuated", "cart", "--samples", "32"
    )
    assert code == cli.EXIT_OK
    assert "q = (q_u, q_a) = (pole, cart)" in out
    # without --actuated the URDF's <transmission> elements say which joints are driven
    code2, out2, _ = run_main(capsys, "check", str(cart_pole_file), "--samples", "32")
    assert code2 == cli.EXIT_OK and "q = (q_u, q_a) = (pole, cart)" in out2


def test_check_json_parses_and_carries_the_options(capsys):
    code, out, _ = run_main(
        capsys, "check", "overhead_crane", "--json", "--samples", "40", "--seed", "3"
    )
    assert code == cli.EXIT_OK
    report = json.loads(out)
    assert report["robot"] == "overhead_crane" and report["in_class"] is True
    assert report["samples"] == 40 and report["seed"] == 3
    assert report["coordinate_names"] == ["sway1", "sway2", "bridge", "trolley"]
    assert [r["name"] for r in report["results"]] == ["A1", "A2", "A3", "A4", "A6", "A8", "A9"]
    a6 = next(r for r in report["results"] if r["name"] == "A6")
    assert a6["holds"] and a6["residual"] <= a6["tolerance"]


def test_check_out_of_class_example_robot_data_exits_1(capsys, double_pendulum_urdf):
    code, out, err = run_main(
        capsys, "check", double_pendulum_urdf, "--actuated", "joint1", "--samples", "64"
    )
    assert code == cli.EXIT_NOT_IN_CLASS, err
    assert re.search(r"^A3\s+NO\s", out, re.M)
    assert "In class (A1-A4, A6): no (fails A3" in out
    assert "m_aa varies with 'joint2'" in out
    code, out, _ = run_main(
        capsys, "check", double_pendulum_urdf, "--actuated", "joint2", "--samples", "64", "--json"
    )
    assert code == cli.EXIT_NOT_IN_CLASS
    report = json.loads(out)
    a2 = next(r for r in report["results"] if r["name"] == "A2")
    assert not report["in_class"] and not a2["holds"] and a2["residual"] > a2["tolerance"]
    assert len(a2["worst_q"]) == 2


def test_check_out_of_class_urdf_as_a_shell_sees_it(tmp_path):
    path = tmp_path / "furuta.urdf"
    path.write_text(FURUTA_URDF, encoding="utf-8")
    proc = run_console("check", str(path), "--actuated", "arm", "--samples", "64", cwd=tmp_path)
    assert proc.returncode == cli.EXIT_NOT_IN_CLASS, proc.stderr
    assert "In class (A1-A4, A6): no (fails A3)." in proc.stdout
    assert "m_aa varies with 'pendulum'" in proc.stdout
    assert "Traceback" not in proc.stderr


# ---------------------------------------------------------------------------- bad input
def _sim(*extra: str, gains: str = PAPER_GAINS, q_star: tuple[str, ...] = ("0", "0")):
    """Arguments of a short ``simulate`` of the cart-pendulum, with ``extra`` appended."""
    return (
        "simulate",
        "cart_pendulum_incline",
        "--gains",
        gains,
        "--q-star",
        *q_star,
        "--t-final",
        "0.5",
        "--quiet",
        "--out",
        "{tmp}/o",
        *extra,
    )


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ("check", "{tmp}/missing.urdf"),
            r"URDF file not found: '.*missing\.urdf' \(no such file\)",
        ),
        (
            ("check", "cart_pendulum"),
            r"not the name of a bundled model either: .*cart_pendulum_incline",
        ),
        (("check", "{tmp}/broken.urdf"), r"malformed XML"),
        (
            ("check", "cart_pendulum_incline", "--actuated", "cart_slide"),
            r"unknown actuated joint 'cart_slide'; valid joints are: 'cart', 'pendulum'",
        ),
        (
            ("check", "{tmp}/my_cart_pole.urdf", "--actuated", "cart", "pole"),
            r"every joint is actuated",
        ),
        (
            ("check", "cart_pendulum_incline", "--samples", "0"),
            r"samples must be a positive integer",
        ),
        (_sim(gains="ke=5,ka=50"), r"--gains must give ku"),
        (_sim(gains="ke=5,ka=50,ku=minus500"), r"gain ku = 'minus500' is not a number"),
        (_sim(gains="ke=5,ka=50,ku=-500,Kp=1"), r"unknown gain 'Kp' in --gains"),
        (
            _sim(gains="ke=5,ka50,ku=-500"),
            r"--gains expects name=value pairs separated by commas, got 'ka50'",
        ),
        (_sim(gains="ke=5,ka=50,ku=50"), r"gains ka and ku must differ"),
        (_sim(gains="ke=5,ka=50,ku=-500,KP=-1"), r"gain KP must be positive definite"),
        (_sim(q_star=("0", "0", "0")), r"--q-star has 3 numbers; expected 2"),
        (_sim("--q0", "0.1"), r"--q0 has 1 numbers; expected 2"),
        (_sim("--setpoint", "0.2", "-0.3"), r"--setpoint q\* has 1 numbers; expected 2"),
        (
            _sim(q_star=("0.3", "0")),
            r"not an assignable equilibrium .* nearest assignable q_u\* = \[0\.0\], "
            r"i\.e\. q\* = \[0\.0, 0\.0\]",
        ),
        (
            _sim("--setpoint", "2", "0", "0"),
            r"setpoints\[0\] time 2(\.0)? s is not inside \(0, t_final = 0\.5\) s",
        ),
        (_sim("--out", "{tmp}/a_file"), r"cannot create the output directory '.*a_file'"),
    ],
)
def test_bad_input_exits_2_with_the_reason(capsys, tmp_path, cart_pole_file, args, message):
    (tmp_path / "broken.urdf").write_text("<robot name='x'><link name='a'>", encoding="utf-8")
    (tmp_path / "a_file").write_text("not a directory", encoding="utf-8")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in args]
    code, out, err = run_main(capsys, *argv)
    assert code == cli.EXIT_BAD_INPUT, (argv, out, err)
    assert err.startswith("pidpbc: error: "), err
    assert re.search(message, err), err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir()), "wrote outputs"


@pytest.mark.parametrize(
    "args, message",
    [
        ((), r"the following arguments are required: command"),
        (("launch",), r"invalid choice: 'launch'"),
        (("check", "cart_pole", "--samples", "many"), r"argument --samples: invalid int value"),
        (
            ("simulate", "cart_pole", "--q-star", "0", "0", "--out", "o"),
            r"the following arguments are required: --gains",
        ),
    ],
)
def test_usage_errors_exit_2(capsys, args, message):
    code, _, err = run_main(capsys, *args)
    assert code == cli.EXIT_BAD_INPUT
    assert re.search(message, err), err
    assert "Traceback" not in err


def test_bad_input_as_a_shell_sees_it(tmp_path):
    (tmp_path / "broken.urdf").write_text("<robot><link", encoding="utf-8")
    proc = run_console("check", "broken.urdf", cwd=tmp_path)
    assert proc.returncode == cli.EXIT_BAD_INPUT
    assert proc.stderr.startswith("pidpbc: error: malformed XML") and "broken.urdf" in proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    proc = run_console(
        "simulate",
        "cart_pendulum_incline",
        "--gains",
        "ke=5,ka=50,ku=oops",
        "--q-star",
        "0",
        "0",
        "--out",
        "o",
        cwd=tmp_path,
    )
    assert proc.returncode == cli.EXIT_BAD_INPUT
    assert "gain ku = 'oops' is not a number" in proc.stderr and "Traceback" not in proc.stderr


# ---------------------------------------------------------------------------- simulate
def _npz(out: Path, stem: str) -> Trajectory:
    return Trajectory.load_npz(out / f"{stem}.npz")


def test_simulate_writes_plots_animation_and_data(capsys, tmp_path):
    out = tmp_path / "run"
    code, stdout, err = run_main(
        capsys,
        "simulate",
        "cart_pendulum_incline",
        "--gains",
        PAPER_GAINS,
        "--q-star",
        "0",
        "0",
        "--q0",
        *Q0_PAPER,
        "--t-final",
        "3.0",
        "--setpoint",
        "1.5",
        "0",
        "-0.3",
        "--no-cancel",
        "--quiet",
        "--out",
        str(out),
    )
    # 1.5 s after the set-point change the cart is still ~1 cm off: written, but exit 1
    assert code == cli.EXIT_NOT_CONVERGED, err
    assert "did not converge: final error" in stdout
    stem = "cart_pendulum_incline"
    names = [
        f"{stem}_trajectory.png",
        f"{stem}_lyapunov.png",
        f"{stem}.html",
        f"{stem}.npz",
        f"{stem}.csv",
    ]
    for name in names:
        assert f"wrote {out / name}" in stdout
        assert (out / name).stat().st_size > 0, name
    assert "status success" in stdout and "final error pendulum" in stdout
    for name in names[:2]:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    html = (out / f"{stem}.html").read_text(encoding="utf-8")
    assert html.lstrip().lower().startswith("<!doctype html") or "<html" in html[:200]
    assert "<script" in html

    traj = _npz(out, stem)
    assert traj.coordinate_names == ("pendulum", "cart")
    assert traj.t[0] == 0.0 and traj.t[-1] == pytest.approx(3.0)
    assert np.allclose(traj.q[0], [float(x) for x in Q0_PAPER])
    assert traj.setpoint_times == (1.5,) and traj.success
    assert np.allclose(traj.q_star[-1], [0.0, -0.3]) and np.allclose(traj.q_star[0], [0.0, 0.0])
    with open(out / f"{stem}.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    assert rows[0][:3] == ["t", "q[pendulum]", "q[cart]"]
    assert len(rows) - 1 == len(traj.t)
    assert float(rows[-1][1]) == traj.q[-1, 0]


@pytest.mark.parametrize(
    "options, kwargs",
    [
        ((), {}),
        (("--no-cancel",), {"cancel_potential": False}),
        (("--filtered", "50", "60"), {"derivative": "filtered", "derivative_filter": (50.0, 60.0)}),
        (("--control-period", "0.01"), {}),
    ],
    ids=["default", "no-cancel", "filtered", "sampled"],
)
def test_simulate_options_reach_the_controller(capsys, tmp_path, options, kwargs):
    gains = dict(ke=1.0, ka=2.0, ku=17.0, KP=4.0, KI=1.6, KD=0.4)
    text = ",".join(f"{k}={v:g}" for k, v in gains.items())
    q_star, q0 = [0.0, 0.0, 0.5, 0.3], [0.0, 0.0, 0.0, 0.0]
    code, _, err = run_main(
        capsys,
        "simulate",
        "overhead_crane",
        "--gains",
        text,
        "--q-star",
        *map(str, q_star),
        "--q0",
        *map(str, q0),
        "--t-final",
        "1.0",
        *options,
        "--quiet",
        "--out",
        str(tmp_path),
    )
    cli_run = _npz(tmp_path, "overhead_crane")
    ctrl = pp.PIDPBC(pp.load_model("overhead_crane"), pp.Gains(**gains), q_star, **kwargs)
    period = float(options[1]) if options[:1] == ("--control-period",) else None
    api_run = pp.simulate(ctrl, q0, t_final=1.0, feedback=pp.Feedback(control_period=period))
    # one second is too short for the crane to converge: the exit status says so
    assert not api_run.converged
    assert code == cli.EXIT_NOT_CONVERGED, err
    assert cli_run.t.shape == api_run.t.shape
    assert np.allclose(cli_run.q, api_run.q, rtol=0, atol=TOL_SAME_RUN)
    assert np.allclose(cli_run.tau, api_run.tau, rtol=0, atol=TOL_SAME_RUN)
    assert (cli_run.z2 is None) == (ctrl.derivative == "exact")
    assert cli_run.control_period == period
    # the run moved the crane (a default q0 = q* would not)
    assert np.abs(cli_run.q[-1, 2:]).max() > 0.05


def test_simulation_that_stops_early_exits_1_and_still_writes(capsys, tmp_path):
    # k_a = 100 drives det K(q_u) to zero within a fraction of a second (A5 fails)
    code, out, _ = run_main(
        capsys,
        "simulate",
        "cart_pendulum_incline",
        "--gains",
        "ke=5,ka=100,ku=-500,KP=1,KI=2,KD=0.1",
        "--q-star",
        "0",
        "0",
        "--q0",
        *Q0_PAPER,
        "--t-final",
        "2",
        "--quiet",
        "--out",
        str(tmp_path),
    )
    assert code == cli.EXIT_NOT_IN_CLASS
    assert "status singular_gain" in out and "A5 fails along the motion" in out
    traj = _npz(tmp_path, "cart_pendulum_incline")
    assert traj.status == "singular_gain" and traj.t[-1] < 2.0


def test_simulate_robot_outside_the_class_exits_1(capsys, tmp_path, double_pendulum_urdf):
    code, out, err = run_main(
        capsys,
        "simulate",
        double_pendulum_urdf,
        "--actuated",
        "joint1",
        "--gains",
        "ke=1,ka=1,ku=2",
        "--q-star",
        "0",
        "0",
        "--t-final",
        "1",
        "--quiet",
        "--out",
        str(tmp_path / "o"),
    )
    assert code == cli.EXIT_NOT_IN_CLASS
    assert err.startswith("pidpbc: not in class: assumption A3 fails"), err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


# ---------------------------------------------------------------------------- demo
@pytest.mark.slow
def test_demo_runs_end_to_end(tmp_path):
    proc = run_console("demo", "--out", "out", "--quiet", "--samples", "64", cwd=tmp_path)
    assert proc.returncode == cli.EXIT_OK, proc.stderr
    assert "Traceback" not in proc.stderr
    text = proc.stdout
    assert "In class (A1-A4, A6): yes." in text
    assert "A5 and A7 (Prop. 3, Lyapunov stability): yes." in text
    segments = re.findall(
        r"segment (\d) \(q_a\* = ([+-]\d\.\d\d) m.*?settling time \(2 % of peak error\) "
        r"([\d.]+|inf) s; final error pendulum ([+-][\d.e+-]+), cart ([+-][\d.e+-]+)",
        text,
    )
    assert len(segments) == 4, text  # two set points, two variants
    for _, _, ts, e_u, e_a in segments:
        assert 0.0 < float(ts) < 5.0 and math.isfinite(float(ts))
        assert abs(float(e_u)) < 1e-4 and abs(float(e_a)) < 1e-4
    assert [s[1] for s in segments] == ["+0.00", "-0.30", "+0.00", "-0.30"]
    out = tmp_path / "out"
    for stem in ("demo_prop3", "demo_prop4"):
        for suffix in ("_trajectory.png", "_lyapunov.png", ".html", ".npz", ".csv"):
            assert (out / f"{stem}{suffix}").stat().st_size > 0, stem + suffix
        traj = Trajectory.load_npz(out / f"{stem}.npz")
        assert traj.success and traj.t[-1] == pytest.approx(10.0)
        assert np.abs(traj.final_error()).max() < 1e-4


# ---------------------------------------------------------------------------- the parser
HELP_DIR = Path(__file__).parent / "data" / "cli_help"


def _arguments(parser) -> list[dict]:
    """What argparse renders from each action of ``parser``."""
    rows = []
    for a in parser._actions:
        choices = a.choices
        rows.append(
            {
                "options": list(a.option_strings),
                "dest": a.dest,
                "kind": type(a).__name__,
                "nargs": a.nargs,
                "default": a.default,
                "type": getattr(a.type, "__name__", None),
                "choices": None if choices is None or isinstance(choices, dict) else list(choices),
                "required": a.required,
                "help": a.help,
                "metavar": list(a.metavar) if isinstance(a.metavar, tuple) else a.metavar,
            }
        )
    return rows


def _parser_parts(monkeypatch):
    """(structure, help texts) of ``cli.build_parser()`` at 80 columns."""
    import argparse

    monkeypatch.setenv("COLUMNS", "80")
    p = cli.build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help for c in sub._choices_actions}
    structure = {"prog": p.prog, "description": p.description, "commands": {}}
    texts = {"pidpbc": p.format_help()}
    for name, sp in sub.choices.items():
        structure["commands"][name] = {
            "help": helps[name],
            "func": sp.get_default("func").__name__,
            "arguments": _arguments(sp),
        }
        texts[name] = sp.format_help()
    return structure, texts


def test_parser_is_the_recorded_one(monkeypatch):
    """Every sub-command, option, default, type, metavar and help string as recorded in
    tests/data/cli_help/structure.json (written by the parser before it was split into one
    builder a sub-command)."""
    structure, _ = _parser_parts(monkeypatch)
    recorded = json.loads((HELP_DIR / "structure.json").read_text())
    assert list(structure["commands"]) == list(recorded["commands"])
    for name, spec in recorded["commands"].items():
        assert structure["commands"][name] == spec, name
    assert structure == recorded


@pytest.mark.skipif(
    not (3, 10) <= sys.version_info[:2] <= (3, 12),
    reason="the recorded texts are argparse's layout of Python 3.10-3.12",
)
def test_help_texts_are_the_recorded_ones(monkeypatch):
    _, texts = _parser_parts(monkeypatch)
    for name, text in texts.items():
        assert text == (HELP_DIR / f"{name}.txt").read_text(), name


def test_defaults_the_cli_prints_are_the_librarys():
    """The CLI writes its defaults out (``pidpbc --help`` loads no Pinocchio); each must equal
    the constant or the default argument it copies."""
    import inspect

    from pidpbc_pin import assumptions, controller
    from pidpbc_pin.analysis import actuations, tuning
    from pidpbc_pin.simulation import engine

    def default(fn, name):
        return inspect.signature(fn).parameters[name].default

    assert cli.DEFAULT_SAMPLES == default(assumptions.check_assumptions, "samples")
    assert cli.DEFAULT_SAMPLES == default(tuning.tune_gains, "samples")
    assert cli.DEFAULT_SAMPLES == default(controller.PIDPBC.check_gains, "samples")
    assert cli.DEFAULT_SEED == default(assumptions.check_assumptions, "seed")
    assert cli.DEFAULT_SEED == default(tuning.tune_gains, "seed")
    assert cli.DEFAULT_MAXITER == default(tuning.tune_gains, "maxiter")
    assert cli.DEFAULT_TOLERANCE == assumptions.TOL_EXACT
    assert cli.DEFAULT_EQUILIBRIUM_TOLERANCE == controller.EQUILIBRIUM_TOLERANCE
    assert cli.MAX_SUBSETS == actuations.MAX_SUBSETS
    assert cli.DEFAULT_T_FINAL == default(engine.simulate, "t_final")


@pytest.mark.parametrize(
    ("value", "text"), [(1e-8, "1e-8"), (1e-3, "1e-3"), (2e-12, "2e-12"), (5.0, "5e0")]
)
def test_tolerances_print_without_a_padded_exponent(value, text):
    assert cli._short(value) == text


def test_no_part_of_the_parser_is_over_80_code_lines():
    import ast
    import io
    import tokenize

    source = Path(cli.__file__).read_text()
    code = set()
    skip = (tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT)
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type not in skip and tok.type != tokenize.ENDMARKER:
            code.update(range(tok.start[0], tok.end[0] + 1))
    lengths = {}
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef):
            lines = set(range(node.lineno, node.end_lineno + 1)) & code
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                lines -= set(range(first.lineno, first.end_lineno + 1))
            lengths[node.name] = len(lines)
    assert lengths["build_parser"] <= 80
    too_long = {name: n for name, n in lengths.items() if n > 80}
    assert not too_long, too_long
