"""The ``pidpbc`` command.

::

    pidpbc check URDF --actuated J [J ...] [--samples N] [--seed S] [--tol RTOL] [--json]
    pidpbc check URDF --all-actuations [--max-actuated K] [--samples N] [--seed S] [--json]
    pidpbc tune URDF [--actuated J ...] --q-star Q [Q ...] (or: --q-star nearest [--near Q ...]) \\
        [--domain J=LO:HI ...] [--objective decay|region] [--samples N] [--seed S] [--json]
    pidpbc simulate URDF --actuated J [J ...] --gains ke=..,ka=..,ku=..,KP=..,KI=..,KD=.. \\
        --q-star Q [Q ...] (or: --q-star nearest [--near Q ...]) --q0 Q [Q ...] --t-final T \\
        --out DIR [--tol RTOL] [--equilibrium-tol RTOL] [--json]
    pidpbc equilibria URDF [--actuated J ...] [--q-a Q ...] [--near Q ...] [--json]
    pidpbc demo [--out DIR]
    pidpbc --version

``python -m pidpbc_pin`` is the same command. Every sub-command takes ``-v`` (the library's
log records of level INFO on stderr, ``-vv`` DEBUG) and ``-q`` (no progress bar; ``-qq``
errors only): the library logs through ``logging.getLogger("pidpbc_pin")``, and the command
shows its records as ``pidpbc: LEVEL: message``. Progress bars (tqdm, on stderr) are drawn
when stderr is a terminal. ``--json`` prints a machine-readable summary on stdout (``tune``:
the :class:`~pidpbc_pin.TuningResult`; ``simulate``: status, convergence, final error,
settling time, the files written and the exit status); other text then goes to stderr.

``--q-star nearest`` is the assignable equilibrium (grad V_u(q_u*) = 0) nearest to q = 0, or to
the guess ``--near`` (n numbers, or the s unactuated ones with q_a* = 0): ``--near 3.14 0``
picks a pendulum's upright state; the pick and its type (minimum, maximum or saddle of V_u)
are printed. ``pidpbc equilibria`` lists them all.

``URDF`` is a path to a ``.urdf`` file or the name of a bundled model (``pidpbc check
cart_pendulum_incline``). Exit codes: 0 success (``check``: in class), 1 not in class
(``check``'s verdict, or a robot that ``simulate`` cannot control because it fails an
assumption; ``check --all-actuations``: no choice in class; ``tune``: no gains meet the
conditions; ``equilibria``: none found) / ``simulate`` or ``demo``: a run did not converge
(``Trajectory.converged``: it stopped early, or it reached ``--t-final`` farther from q* than
the tolerance), 2 bad input (the error's message on stderr, no traceback), 130 interrupted by
Ctrl-C (one line on stderr). Files are written to a temporary name and renamed when complete:
an interrupted run never leaves a truncated one.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import math
import os
import sys
import time
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from . import __version__, errors, models
from ._files import atomic_path
from .analysis import tuning
from .analysis.actuations import find_actuations
from .analysis.equilibria import equilibria, nearest_equilibrium
from .analysis.tune_ida import IdaTuningResult
from .assumptions import check_assumptions
from .controller import PIDPBC, Gains
from .errors import UsageError as _Usage
from .errors import full_precision
from .ida import IDAPBC
from .ida.verdict import ida_verdict
from .reports import jsonable
from .robot import Robot
from .scenarios import SEC_6_2
from .simulation import Feedback, Trajectory, simulate
from .viz import meshcat as viz_meshcat
from .viz import plots

if TYPE_CHECKING:
    from tqdm import tqdm

__all__ = ["main"]

_log = logging.getLogger("pidpbc_pin.cli")

EXIT_OK, EXIT_NOT_IN_CLASS, EXIT_BAD_INPUT = 0, 1, 2
#: Exit status of ``simulate`` and ``demo`` when a run did not converge (the value of
#: :data:`EXIT_NOT_IN_CLASS`: 1 is "the answer is no" for every command).
EXIT_NOT_CONVERGED = EXIT_NOT_IN_CLASS
#: Exit status after Ctrl-C (128 + SIGINT, as shells report it).
EXIT_INTERRUPTED = 130

# The defaults the options print in --help are the library's own; they are written here
# rather than imported so that ``pidpbc --help`` loads no Pinocchio (the tests check that
# each equals the constant or default it copies).
#: ``--samples`` of check, tune and demo (``check_assumptions(samples=...)``).
DEFAULT_SAMPLES = 256
#: ``--seed`` of check and tune.
DEFAULT_SEED = 0
#: ``--tol`` of check and simulate (``pidpbc_pin.assumptions.TOL_EXACT``).
DEFAULT_TOLERANCE = 1e-8
#: The ``--tol`` a CAD export with centres of mass microns off their axes needs.
CAD_TOLERANCE = 1e-3
#: ``--equilibrium-tol`` of simulate (``pidpbc_pin.controller.EQUILIBRIUM_TOLERANCE``).
DEFAULT_EQUILIBRIUM_TOLERANCE = 1e-8
#: Cap on the sets of actuated joints of ``check --all-actuations``
#: (``pidpbc_pin.analysis.actuations.MAX_SUBSETS``).
MAX_SUBSETS = 4096
#: ``--maxiter`` of tune (``tune_gains(maxiter=...)``).
DEFAULT_MAXITER = 30
#: ``--starts`` of equilibria (``pidpbc_pin._equilibrium.STARTS``).
DEFAULT_STARTS = 64
#: ``--t-final`` of simulate [s].
DEFAULT_T_FINAL = 10.0
#: Values of ``--inertia-check`` (``Robot.from_urdf(inertia_check=...)``; the first is the
#: default, ``pidpbc_pin._urdf.INERTIA_CHECKS``).
INERTIA_CHECKS = ("error", "warn", "off")
#: Convergence tolerances of simulate's exit status: |q - q*| [rad]/[m], |qdot| [rad/s]/[m/s]
#: and the final share of the last segment they must hold over
#: (``pidpbc_pin.simulation.CONVERGENCE_Q_TOL``, ``CONVERGENCE_V_TOL``, ``SETTLE_FRACTION``).
CONVERGENCE_Q_TOL, CONVERGENCE_V_TOL, SETTLE_FRACTION = 1e-3, 1e-2, 0.1
#: The progress bar of ``simulate`` and ``demo``: tqdm's, laid out as "label [bar] pct
#: t = ..." (a simulated time, not a count of items).
PROGRESS_FORMAT = "{desc} [{bar:30}] {percentage:3.0f}% t = {n:.2f} / {total:g} s"
#: (columns, rows) of the progress bar's terminal when it reports none.
TERMINAL_SIZE = (80, 24)
#: Logging levels of -v/-q: the count of -v minus the count of -q, clamped to [-2, 2],
#: plus 2 indexes this.
VERBOSITY_LEVELS = (logging.ERROR, logging.WARNING, logging.WARNING, logging.INFO, logging.DEBUG)
#: Help of ``--actuated`` (check, tune, simulate, equilibria).
ACTUATED_HELP = "actuated joints (default: the URDF's <transmission> elements)"
#: The exit statuses, as ``pidpbc --help`` lists them.
EXIT_STATUS_HELP = """\
exit status:
  0    success (check: in class; simulate, demo: every run converged)
  1    the answer is no: not in class (check; simulate's robot), no actuation in
       class (check --all-actuations), no gains meet the conditions (tune), no
       equilibrium found (equilibria), a run did not converge (simulate, demo)
  2    bad input (the reason on one line of stderr, no traceback)
  130  interrupted by Ctrl-C (files already written are complete)
"""
#: Longest error message printed on one line of stderr [characters].
MESSAGE_WIDTH = 300


# ---------------------------------------------------------------------------- helpers
class _Progress(contextlib.AbstractContextManager["_Progress"]):
    """The progress of a simulation as a tqdm bar on stderr, ``progress(t, t_final)`` of
    :func:`~pidpbc_pin.simulate`: shown only when ``enabled`` and stderr is a terminal (logs
    and pipes get no carriage-return noise). Use it as a context manager: the bar's line is
    ended on the way out, also when Ctrl-C interrupts the run."""

    def __init__(self, label: str, enabled: bool) -> None:
        self.label = label
        self.enabled = enabled and _stderr_is_a_terminal()
        self._bar: tqdm[None] | None = None
        self._opened = False  # the bar's constructor was entered (it draws the first line)

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.close()
        elif self._opened:  # Ctrl-C inside tqdm's constructor, after its first draw
            print(file=sys.stderr, flush=True)  # the line ended

    def __call__(self, t: float, t_final: float) -> None:
        if not self.enabled:
            return
        if self._bar is None:
            from tqdm import tqdm

            self._opened = True
            self._bar = tqdm(
                total=t_final,
                desc=self.label,
                bar_format=PROGRESS_FORMAT,
                file=sys.stderr,
                **_terminal_size(),
            )
        self._bar.update(min(t, t_final) - self._bar.n)


def _stderr_is_a_terminal() -> bool:
    return bool(getattr(sys.stderr, "isatty", lambda: False)())


def _terminal_size() -> dict[str, int]:
    """``ncols`` and ``nrows`` of tqdm: the size of the terminal on stderr, each replaced by
    :data:`TERMINAL_SIZE`'s when it reports 0 (a new pseudo-terminal is 0 x 0, where tqdm
    would trim the bar to nothing and hide it as out of the screen)."""
    try:
        columns, rows = os.get_terminal_size(sys.stderr.fileno())
    except (AttributeError, OSError, ValueError):
        columns, rows = 0, 0
    return {"ncols": columns or TERMINAL_SIZE[0], "nrows": rows or TERMINAL_SIZE[1]}


class _Handler(logging.Handler):
    """The library's log records on stderr as ``pidpbc: LEVEL: message``, written through
    tqdm so that a bar being drawn is not torn (and to the stderr of the moment)."""

    def emit(self, record: logging.LogRecord) -> None:
        from tqdm import tqdm

        try:
            text = f"pidpbc: {record.levelname.lower()}: {record.getMessage()}"
            tqdm.write(text, file=sys.stderr)
        except Exception:  # noqa: BLE001 - logging's contract: never raise from emit
            self.handleError(record)


@contextlib.contextmanager
def _logging(args: argparse.Namespace) -> Iterator[None]:
    """The "pidpbc_pin" logger at the level of -v/-q while a command runs (WARNING by
    default; -v INFO, -vv DEBUG; -qq ERROR), its records on stderr; restored after."""
    logger = logging.getLogger("pidpbc_pin")
    saved, handler = logger.level, _Handler()
    logger.setLevel(VERBOSITY_LEVELS[max(0, min(4, 2 + args.verbose - args.quiet))])
    logger.addHandler(handler)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(saved)


def _load_robot(urdf: str, actuated: Sequence[str] | None, inertia_check: str) -> Robot:
    """``URDF``, ``--actuated`` and ``--inertia-check``: a bundled model (re-actuated when
    asked), or a file (its load notes on stderr)."""
    bundled = models.bundled_models()
    if urdf in bundled and not os.path.exists(urdf):
        robot = models.load_model(urdf)
        if actuated and tuple(actuated) != robot.actuated_joints:
            robot = Robot.from_urdf(
                robot.urdf_xml or models.urdf_path(urdf).read_text(),
                actuated,
                gravity=robot.gravity,
                springs=robot.springs,
                name=robot.name,
            )
        return robot
    if not os.path.isfile(urdf):
        what = "a directory" if os.path.isdir(urdf) else "no such file"
        raise _Usage(
            f"URDF file not found: {urdf!r} ({what}); it is not the name of a bundled model "
            "either: " + ", ".join(bundled)
        )
    robot = Robot.from_urdf(urdf, actuated, inertia_check=inertia_check)
    for note in robot.load_notes:  # what loading changed (namespace, world link...)
        print(f"pidpbc: note: {note}", file=sys.stderr)
    return robot


def _output_dir(path: str) -> Path:
    """Create the output directory before any work is done (bad input exits early)."""
    if not path.strip():
        raise _Usage(f"--out is empty ({path!r}); give an output directory")
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _Usage(f"cannot create the output directory {path!r}: {exc.strerror}") from exc
    if not os.access(out, os.W_OK | os.X_OK):
        raise _Usage(f"the output directory {path!r} is not writable")
    return out


def _parse_gains(text: str) -> Gains:
    values: dict[str, float] = {}
    for item in filter(str.strip, text.split(",")):
        if "=" not in item:
            raise _Usage(f"--gains expects name=value pairs separated by commas, got {item!r}")
        key, val = (x.strip() for x in item.split("=", 1))
        if key not in ("ke", "ka", "ku", "KP", "KI", "KD"):
            raise _Usage(f"unknown gain {key!r} in --gains; expected ke, ka, ku, KP, KI, KD")
        if key in values:
            raise _Usage(f"gain {key} is given twice in --gains ({text!r}); give each once")
        if not val:
            raise _Usage(f"gain {key} has no value in --gains ({item.strip()!r}); give a number")
        try:
            values[key] = float(val)
        except ValueError as exc:
            raise _Usage(f"gain {key} = {val!r} is not a number") from exc
    if missing := [k for k in ("ke", "ka", "ku") if k not in values]:
        raise _Usage("--gains must give " + ", ".join(missing))
    return Gains(**values)


def _vector(values: Sequence[float], n: int, what: str) -> np.ndarray:
    """The n numbers of option ``what``."""
    arr = np.asarray(values, dtype=float)
    if arr.shape != (n,):
        raise _Usage(f"{what} has {arr.size} numbers; expected {n}")
    return arr


def _q_star(
    values: Sequence[str], robot: Robot, near: Sequence[float] | None
) -> tuple[np.ndarray | Literal["nearest"], np.ndarray | None]:
    """``--q-star`` and ``--near``: (n numbers or the word ``nearest``, the guess (n,) or None).

    ``--near`` takes n numbers, or the s unactuated ones (q_a* = 0), and only goes with
    ``--q-star nearest``.
    """
    if len(values) == 1 and values[0].strip().lower() == "nearest":
        return "nearest", None if near is None else _guess(near, robot)
    if near is not None:
        raise _Usage(
            "--near is the guess of --q-star nearest; with --q-star given as numbers it has "
            "no use: drop --near, or give --q-star nearest --near " + " ".join(map(str, near))
        )
    try:
        numbers = [float(v) for v in values]
    except ValueError as exc:
        raise _Usage(
            f"--q-star expects {robot.n} numbers or the word 'nearest', got {' '.join(values)!r}"
        ) from exc
    return _vector(numbers, robot.n, "--q-star"), None


def _guess(near: Sequence[float], robot: Robot) -> np.ndarray:
    """``--near``: n numbers, or s numbers completed with q_a = 0."""
    if len(near) == robot.s:
        return np.concatenate([np.asarray(near, dtype=float), np.zeros(robot.m)])
    if len(near) != robot.n:
        raise _Usage(
            f"--near has {len(near)} numbers; expected {robot.n} (q in the order "
            f"{', '.join(robot.coordinate_names)}) or {robot.s} (q_u only)"
        )
    return np.asarray(near, dtype=float)


def _resolved_q_star(args: argparse.Namespace, robot: Robot) -> np.ndarray:
    """``--q-star`` (and ``--near``) as numbers: ``nearest`` resolved by
    :func:`~pidpbc_pin.nearest_equilibrium`, the pick printed (on stderr with ``--json``)."""
    q_star, guess = _q_star(args.q_star, robot, args.near)
    if not isinstance(q_star, str):
        return q_star
    start = np.zeros(robot.n) if guess is None else guess
    picked = nearest_equilibrium(robot, start)
    print(
        f"{robot.name}: q* = nearest assignable equilibrium from the guess "
        f"{full_precision(start)}: q* = {full_precision(picked.q_star)}, {picked.phrase} "
        f"(|grad V_u(q_u*)| = {picked.residual:.3g})",
        file=sys.stderr if getattr(args, "json", False) else sys.stdout,
    )
    return np.array(picked.q_star)


def _write_outputs(traj: Trajectory, out: Path, stem: str) -> list[Path]:
    """The trajectory (NPZ and CSV) first, then the plots (PNG) and the HTML animation.

    Every file goes to a temporary name and is renamed when complete, so an interrupted run
    leaves no truncated file. A figure or animation that cannot be made (missing meshes,
    no meshcat) is reported on one line of stderr; the data written stay.
    """
    written: list[Path] = []
    for suffix, write in ((".npz", traj.save_npz), (".csv", traj.to_csv)):
        path = out / f"{stem}{suffix}"
        with atomic_path(path, argument="--out") as tmp:
            write(tmp)
        written.append(path)
    try:
        for name, plot in (
            ("trajectory", plots.plot_trajectory),
            ("lyapunov", plots.plot_lyapunov),
        ):
            written.append(Path(plots.save_figure(plot(traj), out / f"{stem}_{name}.png")))
    except (errors.PidPbcError, ImportError) as exc:
        _log.warning("no plots: %s", exc)  # pidpbc: warning: ... on stderr; -qq hides it
    try:
        written.append(Path(viz_meshcat.save_html(traj, out / f"{stem}.html")))
    except (errors.PidPbcError, ImportError) as exc:
        _log.warning("no HTML animation: %s", _one_line(exc))
    return written


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= MESSAGE_WIDTH else text[: MESSAGE_WIDTH - 3] + "..."


def _summary(traj: Trajectory) -> str:
    """Two lines: why the run ended, its settling time and final error; whether it converged
    (``Trajectory.convergence()``: "converged: ..." or "did not converge: ..." with the final
    error, the final velocity and the tolerances)."""
    ts = traj.segments()[-1].settling_time(reference="peak")
    return (
        f"status {traj.status}; settling time (2 % of peak error, last set point) {ts:.3f} s; "
        f"final error {_errors(traj, traj.final_error())}\n{traj.convergence().reason}"
    )


def _errors(traj: Trajectory, err: np.ndarray) -> str:
    """``pole +1.00e-05, cart -2.00e-06``: an error per coordinate."""
    return ", ".join(f"{c} {e:+.2e}" for c, e in zip(traj.coordinate_names, err, strict=True))


# ---------------------------------------------------------------------------- commands
def _cmd_check(args: argparse.Namespace) -> int:
    if args.all_actuations:
        return _check_all_actuations(args)
    if args.max_actuated is not None:
        raise _Usage("--max-actuated goes with --all-actuations")
    robot = _load_robot(args.urdf, args.actuated, args.inertia_check)
    report = check_assumptions(robot, samples=args.samples, seed=args.seed, tolerance=args.tol)
    ida, line = ida_verdict(robot, samples=args.samples, seed=args.seed)
    if args.json:
        out = report.to_dict()
        out["idapbc"] = {"holds": ida is not None and ida.holds, "verdict": line}
        print(json.dumps(jsonable(out), indent=2))
    else:
        print(f"{report}\nIDA-PBC (total energy shaping, at q = 0): {line}")
        if ida is not None and ida.holds and not report.in_class:
            print("  its path: pidpbc tune/simulate ... --method idapbc")
    return EXIT_OK if report.in_class else EXIT_NOT_IN_CLASS


def _check_all_actuations(args: argparse.Namespace) -> int:
    """``check --all-actuations``: every admissible set of actuated joints."""
    if args.actuated:
        raise _Usage("--all-actuations tries every set of actuated joints: drop --actuated")
    base: Any = args.urdf  # a path or a bundled model's name, else a Robot loaded here
    if os.path.exists(base) and not os.path.isfile(base):
        raise _Usage(f"URDF file not found: {base!r} (a directory)")
    if args.inertia_check != INERTIA_CHECKS[0] and os.path.isfile(base):
        base = _any_actuation(base, args.inertia_check)
    table = find_actuations(
        base, max_actuated=args.max_actuated, samples=args.samples, seed=args.seed
    )
    print(json.dumps(table.to_dict(), indent=2) if args.json else table)
    return EXIT_OK if table.in_class else EXIT_NOT_IN_CLASS


def _any_actuation(urdf: str, inertia_check: str) -> Robot:
    """The URDF loaded with ``inertia_check`` and its transmissions' actuation, else the
    first movable joint actuated (``find_actuations`` tries every set from it)."""
    try:
        return Robot.from_urdf(urdf, inertia_check=inertia_check)
    except errors.ActuationError as exc:
        if len(exc.valid_joints) < 2:
            raise
        return Robot.from_urdf(urdf, [exc.valid_joints[0]], inertia_check=inertia_check)


def _parse_domain(items: Sequence[str] | None) -> dict[str, tuple[float, float]] | None:
    """``J=LO:HI`` items -> {joint: (lo, hi)}."""
    out: dict[str, tuple[float, float]] = {}
    for item in items or ():
        name, sep, rng = item.partition("=")
        lo, sep2, hi = rng.partition(":")
        if not (sep and sep2 and name):
            raise _Usage(f"--domain expects JOINT=LO:HI, got {item!r}")
        if name in out:
            raise _Usage(f"--domain gives joint {name!r} twice")
        try:
            out[name] = (float(lo), float(hi))
        except ValueError as exc:
            raise _Usage(f"--domain {item!r}: LO and HI must be numbers") from exc
    return out or None


def _cmd_tune(args: argparse.Namespace) -> int:
    robot = _load_robot(args.urdf, args.actuated, args.inertia_check)
    q_star = _resolved_q_star(args, robot)
    try:
        res = _tuned(args, robot, q_star)
    except errors.GainError as exc:
        print(f"pidpbc: no gains: {exc}", file=sys.stderr)
        return EXIT_NOT_IN_CLASS
    if res is None:
        return EXIT_NOT_IN_CLASS
    if args.json:
        print(json.dumps(res.to_dict(), indent=2))
        return EXIT_OK
    print(f"{res}\n")
    if isinstance(res, IdaTuningResult):
        print(
            f"simulate: pidpbc simulate ... --method idapbc --seed {res.seed} (it tunes with the "
            "objective region)"
        )
        return EXIT_OK
    box = " ".join(
        f"{c}={float(a)!r}:{float(b)!r}"
        for c, a, b in zip(robot.coordinate_names, *res.domain, strict=True)
    )
    search = res.domain_search
    print(f"domain used ({'given' if search is None else 'found, none given'}): --domain {box}")
    for d in () if search is None else search.sides:
        print(f"  {d.coordinate} {d.side} {d.bound:.6g} stops at {d.reason}: {d.detail}")
    print(f"--gains {res.gains_text()}")
    return EXIT_OK


def _tuned(
    args: argparse.Namespace, robot: Robot, q_star: np.ndarray
) -> tuning.TuningResult | IdaTuningResult | None:
    """:func:`~pidpbc_pin.tune_gains` with the options of ``tune`` (``simulate --method
    idapbc``: their defaults, objective region). ``--method idapbc`` checks the IDA-PBC
    conditions at q* first: None (the failed condition on stderr) when they fail."""
    ida = args.method == "idapbc"
    if ida:
        if args.no_cancel:
            raise _Usage("--no-cancel is a PID-PBC option (Prop. 4): drop it with --method idapbc")
        rep, line = ida_verdict(robot, q_star, samples=64, seed=0)
        if rep is None or not rep.holds:
            print(f"pidpbc: IDA-PBC does not apply at q*: {line}", file=sys.stderr)
            return None
    return tuning.tune_gains(
        robot,
        q_star,
        domain=_parse_domain(getattr(args, "domain", None)),
        objective=getattr(args, "objective", "region"),
        cancel_potential=not args.no_cancel,
        samples=getattr(args, "samples", DEFAULT_SAMPLES),
        seed=args.seed,
        maxiter=getattr(args, "maxiter", DEFAULT_MAXITER),
        # a bar unless -q, on a terminal; the IDA-PBC's search counts no steps
        progress=not (args.quiet or ida) and _stderr_is_a_terminal(),
        method=args.method,
    )


def _cmd_simulate(args: argparse.Namespace) -> int:
    """``pidpbc simulate``: the inputs checked (and the output directory made) first, then
    the controller (``--gains``, or tuned with ``--method idapbc``), the run, its files and
    its summary."""
    robot = _load_robot(args.urdf, args.actuated, args.inertia_check)
    ida = args.method == "idapbc"
    if ida and (args.gains is not None or args.filtered):
        raise _Usage("--gains and --filtered are PID-PBC options: drop them with --method idapbc")
    if not ida and args.gains is None:
        raise _Usage(
            "the following arguments are required: --gains (or --method idapbc, which tunes "
            "its own)"
        )
    gains = None if ida else _parse_gains(args.gains)
    out = _output_dir(args.out)
    q0 = None if args.q0 is None else _vector(args.q0, robot.n, "--q0")
    v0 = np.zeros(robot.n) if args.v0 is None else _vector(args.v0, robot.n, "--v0")
    setpoints = [(t_s, _vector(q, robot.n, "--setpoint q*")) for t_s, *q in args.setpoint or []]
    note = sys.stderr if args.json else None
    ctrl: PIDPBC | IDAPBC
    if gains is None:
        res = _tuned(args, robot, _resolved_q_star(args, robot))
        if res is None:
            return EXIT_NOT_IN_CLASS
        assert isinstance(res, IdaTuningResult)
        ctrl = res.controller
        print(
            f"{robot.name}: IDA-PBC tuned (seed {res.seed}): decay rate {res.decay_rate:.4g} "
            f"1/s, q_r = {robot.coordinate_names[ctrl.r]} in "
            f"[{ctrl.interval[0]:.4g}, {ctrl.interval[1]:.4g}]",
            file=note,
        )
    else:
        ctrl = _pidpbc(args, robot, gains, note)
    with _Progress("simulate", not args.quiet) as progress:
        traj = simulate(
            ctrl,
            np.array(ctrl.q_star) if q0 is None else q0,
            v0,
            t_final=args.t_final,
            setpoints=setpoints,
            feedback=Feedback(control_period=args.control_period),
            progress=progress,
        )
    files = _write_outputs(traj, out, robot.name)
    code = EXIT_OK if traj.converged else EXIT_NOT_CONVERGED
    if args.json:
        print(json.dumps(_simulate_json(traj, files, args.t_final, code), indent=2))
        return code
    print(f"{robot.name}: {_summary(traj)}")
    if traj.message:
        print(traj.message)
    for f in files:
        print(f"wrote {f}")
    return code


def _pidpbc(args: argparse.Namespace, robot: Robot, gains: Gains, note: Any) -> PIDPBC:
    """The PID-PBC of ``simulate``: its gains' warning on one line of stderr, the pick of
    ``--q-star nearest`` printed on ``note``."""
    q_star, guess = _q_star(args.q_star, robot, args.near)
    kw: dict[str, Any] = {"derivative_filter": tuple(args.filtered)} if args.filtered else {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", errors.GainWarning)
        ctrl = PIDPBC(
            robot,
            gains,
            q_star,
            cancel_potential=not args.no_cancel,
            derivative="filtered" if args.filtered else "exact",
            equilibrium_tol=args.equilibrium_tol,  # None: the controller's default
            assumption_tol=args.tol,
            q_star_guess=guess,
            **kw,
        )
    for w in caught:  # the gains' warning on one line of stderr; any other as Python shows it
        if issubclass(w.category, errors.GainWarning):
            _log.warning("%s", " ".join(str(w.message).split()))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if isinstance(q_star, str):
        print(f"{robot.name}: {ctrl.equilibrium_note}", file=note)
    return ctrl


def _simulate_json(
    traj: Trajectory, files: Sequence[Path], t_final: float, code: int
) -> dict[str, Any]:
    """``simulate --json``: the run's outcome as the two summary lines give it (``convergence``:
    the fields of :class:`~pidpbc_pin.simulation.trajectory.Convergence` and its ``reason``),
    and the files written (JSON numbers; NaN and infinities as null)."""
    conv = traj.convergence()
    return jsonable(
        {
            "command": "simulate",
            "robot": traj.robot_name,
            "coordinate_names": traj.coordinate_names,
            "status": traj.status,
            "success": traj.success,
            "message": traj.message,
            "converged": bool(traj.converged),
            "convergence": {**dataclasses.asdict(conv), "reason": conv.reason},
            "t_final": t_final,
            "t_end": traj.t_end,
            "q_star": traj.q_star[-1],
            "final_error": dict(zip(traj.coordinate_names, traj.final_error(), strict=True)),
            "settling_time": traj.segments()[-1].settling_time(reference="peak"),
            "settling_time_definition": "2 % of the peak error, last set point [s]",
            "files": [str(f) for f in files],
            "exit_status": code,
        }
    )


def _cmd_equilibria(args: argparse.Namespace) -> int:
    """``pidpbc equilibria``: the assignable equilibria and their type, or the one nearest to
    ``--near``."""
    robot = _load_robot(args.urdf, args.actuated, args.inertia_check)
    q_a = None if args.q_a is None else _vector(args.q_a, robot.m, "--q-a")
    tol = DEFAULT_EQUILIBRIUM_TOLERANCE if args.equilibrium_tol is None else args.equilibrium_tol
    if args.near is not None:
        if q_a is not None:
            raise _Usage("--q-a and --near both give q_a*: give q_a* inside --near")
        entry = nearest_equilibrium(robot, _guess(args.near, robot), equilibrium_tol=tol)
        print(json.dumps(entry.to_dict(), indent=2) if args.json else entry)
        return EXIT_OK
    table = equilibria(robot, q_a, equilibrium_tol=tol, starts=args.starts)
    print(json.dumps(table.to_dict(), indent=2) if args.json else table)
    return EXIT_OK if len(table) else EXIT_NOT_IN_CLASS


def _cmd_demo(args: argparse.Namespace) -> int:
    """The paper's Sec. 6.2 example end to end, on the bundled inclined cart-pendulum."""
    out = _output_dir(args.out)
    sc = SEC_6_2
    robot, g = sc.robot(), sc.gains
    print("== Assumption report (Romero et al. 2018, A1-A4, A6, A8, A9)")
    print(check_assumptions(robot, samples=args.samples, seed=0))
    print(
        f"\n== Sec. 6.2: gains ke = {g.ke:g}, ka = {g.ka:g}, ku = {g.ku:g}, KP = {g.KP:g}, "
        f"KI = {g.KI:g}, KD = {g.KD:g};"
    )
    ((t_s, q_s),) = sc.setpoints
    print(
        f"   q(0) = ({math.degrees(sc.q0[0]):g} deg, {sc.q0[1]:g} m); q_a* = {sc.q_star[1]:g} m "
        f"on (0, {t_s:g}) s, {q_s[1]:g} m on ({t_s:g}, {sc.t_final:g}) s"
    )
    status = EXIT_OK
    for cancel, stem in ((False, "demo_prop4"), (True, "demo_prop3")):
        ctrl = sc.controller(robot, cancel_potential=cancel)
        if not cancel:
            print(f"\n{ctrl.check_gains(samples=args.samples, domain=dict(sc.operating_range))}")
        label = "with cancellation (Prop. 3)" if cancel else "without cancellation of V_a (Prop. 4)"
        t0 = time.perf_counter()
        with _Progress(f"simulate {stem}", not args.quiet) as progress:
            traj = sc.simulate(ctrl, progress=progress)
        wall = time.perf_counter() - t0
        print(f"\n-- {label}: {traj.status} (wall time {wall:.2f} s)")
        for i, part in enumerate(traj.segments()):
            ts = part.settling_time(reference="peak")
            print(
                f"   segment {i + 1} (q_a* = {part.q_star[-1, robot.s]:+.2f} m, t in "
                f"[{part.t[0]:.0f}, {part.t[-1]:.0f}] s): settling time (2 % of peak error) "
                f"{ts:.3f} s; final error {_errors(traj, part.final_error())}"
            )
        print(f"   {traj.convergence().reason}")
        if not traj.success:
            print(f"   {traj.message}")
        if not traj.converged:
            status = EXIT_NOT_CONVERGED
        for f in _write_outputs(traj, out, stem):
            print(f"   wrote {f}")
    return status


# ---------------------------------------------------------------------------- entry point
def _short(x: float) -> str:
    """A tolerance as the help texts print it: 1e-8, not 1e-08."""
    mantissa, _, exponent = f"{x:.0e}".partition("e")
    return f"{mantissa}e{int(exponent)}"


def _tolerance(text: str) -> float:
    """argparse type of --tol / --equilibrium-tol: a number in (0, 1)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1), got {text!r}")
    return value


def _count(default: float, what: str, kind: type = int) -> dict[str, Any]:
    """A number option of type ``kind``, its default in its help."""
    return {"type": kind, "default": default, "help": f"{what} ({default:g})"}


def _option(metavar: Any, what: str, kind: Any = float, **more: Any) -> dict[str, Any]:
    """An option taking values of type ``kind`` (``more``: further ``add_argument`` keywords,
    e.g. ``nargs="+"`` for one or more)."""
    return {"type": kind, "metavar": metavar, "help": what, **more}


def _counter(what: str) -> dict[str, Any]:
    """A flag counted by its repetitions (``-vv``), 0 when absent."""
    return {"action": "count", "default": 0, "help": what}


#: Every argument of the sub-commands, by its first name: ``add_argument``'s keywords (a
#: sub-command of :data:`_COMMANDS` may give its own help text).
_ARGS: dict[str, dict[str, Any]] = {
    "urdf": {"help": "URDF file, or the name of a bundled model"},
    "--actuated": {"nargs": "+", "metavar": "J", "help": ACTUATED_HELP},
    "--q-star": {
        "nargs": "+",
        "required": True,
        "metavar": "Q",
        "help": "equilibrium (q_u*, q_a*) [rad, m], or 'nearest': the assignable "
        "equilibrium nearest to q = 0 (or to --near)",
    },
    "--near": _option(
        "Q",
        "with --q-star nearest: the guess, n numbers or the unactuated ones (e.g. --near "
        "3.14 0 for a pendulum's upright state)",
        nargs="+",
    ),
    "--samples": _count(DEFAULT_SAMPLES, "sampled configurations"),
    "--seed": _count(DEFAULT_SEED, "seed of the samples"),
    "--tol": {"type": _tolerance, "metavar": "RTOL"},
    "--equilibrium-tol": {
        "type": _tolerance,
        "metavar": "RTOL",
        "help": "relative tolerance on grad V_u(q_u*) = 0 (default "
        f"{_short(DEFAULT_EQUILIBRIUM_TOLERANCE)})",
    },
    "--method": {"choices": tuning.METHODS, "default": tuning.METHODS[0]},
    "--no-cancel": {"action": "store_true", "help": "do not cancel V_a (Prop. 4; needs A8)"},
    "--inertia-check": {
        "choices": INERTIA_CHECKS,
        "default": INERTIA_CHECKS[0],
        "help": "a moving link's non-physical inertia (triangle inequality, indefinite): "
        "error, or load it with a warning (planar models with unused axes) or a note",
    },
    "--json": {"action": "store_true"},
    "--all-actuations": {
        "action": "store_true",
        "help": f"check every admissible set of actuated joints (at most {MAX_SUBSETS})",
    },
    "--max-actuated": _option(
        "K", "with --all-actuations: largest number of actuated joints (n - 1)", int
    ),
    "--domain": {
        "nargs": "+",
        "metavar": "J=LO:HI",
        "help": "box where A5 and A7 must hold, per joint (default: found, the largest box "
        "around q* within the joint limits where gains exist, halved on the sides A5 or A7 "
        "stop)",
    },
    "--objective": {
        "choices": ("decay", "region"),
        "default": "decay",
        "help": "maximise the decay rate (default) or the certified region",
    },
    "--maxiter": _count(DEFAULT_MAXITER, "generations of the search"),
    "--gains": {
        "help": "ke=..,ka=..,ku=..,KP=..,KI=..,KD=.. (ke, ka, ku required; KP and KI "
        "default to 1, KD to 0; 'pidpbc tune' prints such a line); required with "
        "--method pidpbc"
    },
    "--q0": _option("Q", "initial q (default q*)", nargs="+"),
    "--v0": _option("V", "initial qdot (default 0)", nargs="+"),
    "--t-final": _count(DEFAULT_T_FINAL, "duration [s]", float),
    "--setpoint": _option(
        "X", "T Q1 .. Qn: new q* from time T [s] on (repeatable)", nargs="+", action="append"
    ),
    "--filtered": _option(
        ("A", "B"), "filtered derivative of eq. (17) [appdif] with constants a, b [1/s]", nargs=2
    ),
    "--control-period": _option(
        "DT", "sampled-data control period [s] (default: continuous control)"
    ),
    "--out": {"required": True, "help": "output directory"},
    "--q-a": _option("Q", "q_a* of the list (0)", nargs="+"),
    "--starts": _count(DEFAULT_STARTS, "starts of the multi-start root find"),
    # -v/-q: the level of the library's log records on stderr (``logging``), and the
    # progress bars (shown on a terminal unless -q)
    "-v": _counter(
        "more log records on stderr: -v the steps of the long calls (INFO), -vv all (DEBUG)"
    ),
    "-q": _counter("no progress bar; -qq also no warnings (errors only)"),
}
#: The long names of the short options of :data:`_ARGS`.
_LONG_NAMES = {"-v": "--verbose", "-q": "--quiet"}
#: The sub-commands (each runs ``_cmd_<name>``): ``add_parser``'s keywords, their arguments
#: (keys of :data:`_ARGS`) in the order of their help, and their own help text (or
#: keywords) of some.
_COMMANDS: dict[str, tuple[dict[str, Any], str, dict[str, Any]]] = {
    "check": (
        {"help": "test assumptions A1-A4, A6, A8, A9 on a URDF (and IDA-PBC's)"},
        "urdf --actuated --samples --seed --json --tol --all-actuations --max-actuated "
        "--inertia-check -v -q",
        {
            "--json": "print the report as JSON",
            "--tol": "relative tolerance of the identities A2-A4, A6, A8 (default "
            f"{_short(DEFAULT_TOLERANCE)}; CAD exports with centres of mass microns off their "
            f"axes need about {_short(CAD_TOLERANCE)})",
        },
    ),
    "tune": (
        {"help": "tune PID-PBC gains (A5, A7 on a domain, max decay rate), or IDA-PBC's"},
        "urdf --actuated --q-star --near --domain --objective --no-cancel --method --samples "
        "--seed --maxiter --json --inertia-check -v -q",
        {
            "--method": "pidpbc (default) or idapbc: total energy shaping (pp.IDAPBC) for one "
            "unactuated coordinate, its free parameters tuned (seeded)",
            "--seed": f"seed of the samples and search ({DEFAULT_SEED})",
            "--json": "print the result as JSON",
        },
    ),
    "simulate": (
        {
            "help": "simulate the PID-PBC (or IDA-PBC) and write plots, HTML, data",
            "epilog": "exit status: 0 when the run converged: max |q - q*| <= "
            f"{_short(CONVERGENCE_Q_TOL)} [rad, m] and max |qdot| <= "
            f"{_short(CONVERGENCE_V_TOL)} [rad/s, m/s] over the last {SETTLE_FRACTION:.0%} of "
            "the last set point's stretch; 1 when it did not ('did not converge' with the "
            "final error and the tolerance: it stopped early, or reached --t-final too far "
            "from q*), or the robot is outside the class; 2 bad input; 130 interrupted. The "
            "files are written in every case.",
        },
        "urdf --actuated --gains --q-star --near --tol --equilibrium-tol --q0 --v0 --t-final "
        "--setpoint --no-cancel --filtered --control-period --out --json --method --seed -v -q "
        "--inertia-check",
        {
            "--tol": f"relative tolerance of the class check (default {_short(DEFAULT_TOLERANCE)})",
            "--json": "print a JSON summary on stdout (status, converged, final error, "
            "settling time, files written) instead of the text",
            "--method": "pidpbc (default, with --gains) or idapbc: check -> tune (seeded, "
            "--seed) -> simulate an IDA-PBC (pp.IDAPBC)",
            "--seed": f"with --method idapbc: seed of its tuning ({DEFAULT_SEED})",
        },
    ),
    "equilibria": (
        {"help": "list the assignable equilibria q* and their type (hanging, upright)"},
        "urdf --actuated --inertia-check --q-a --near --equilibrium-tol --starts --json -v -q",
        {
            "--near": "print only the equilibrium nearest to this q (n numbers, or the "
            "unactuated ones)",
            "--json": "print the list as JSON",
        },
    ),
    "demo": (
        {
            "help": "the paper's Sec. 6.2 example end to end",
            "epilog": "exit status: 0 when both runs (Prop. 3 and Prop. 4) converged (as for "
            "'pidpbc simulate'), 1 when one did not, 2 bad input, 130 interrupted.",
        },
        "--out --samples -v -q",
        {
            "--out": {"required": False, "default": "out", "help": "output directory (out/)"},
            "--samples": f"samples for the checks ({DEFAULT_SAMPLES})",
        },
    ),
}


def build_parser() -> argparse.ArgumentParser:
    """The ``pidpbc`` parser: the sub-commands of :data:`_COMMANDS` (``check``, ``tune``,
    ``simulate``, ``equilibria``, ``demo``)."""
    # a bad argument: argparse's usage and one line on stderr, exit status 2 (EXIT_BAD_INPUT)
    p = argparse.ArgumentParser(
        prog="pidpbc",
        description="PID passivity-based control of underactuated robots\n"
        "(Romero, Donaire, Ortega 2018) on any URDF.",
        epilog=EXIT_STATUS_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--version",
        action="version",
        version=f"%(prog)s {__version__}",
        help="print the version of pidpbc_pin and exit",
    )
    sub = p.add_subparsers(dest="command", required=True)
    for name, (options, arguments, helps) in _COMMANDS.items():
        c = sub.add_parser(name, **options)
        for key in arguments.split():
            names = (key, _LONG_NAMES[key]) if key in _LONG_NAMES else (key,)
            own = helps.get(key, {})
            kw: dict[str, Any] = _ARGS[key] | ({"help": own} if isinstance(own, str) else own)
            c.add_argument(*names, **kw)
        c.set_defaults(func=globals()[f"_cmd_{name}"])  # looked up on each call
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command; returns the exit code (0, 1, 2, or 130 after Ctrl-C)."""
    try:
        args = build_parser().parse_args(argv)
        with _logging(args):
            return int(args.func(args))
    except errors.NotInClassError as exc:
        print(f"pidpbc: not in class: {exc}", file=sys.stderr)
        return EXIT_NOT_IN_CLASS
    except BrokenPipeError:
        # the reader of stdout went away (``pidpbc check ... | head``): stop quietly
        # (exit status 1, as Python itself uses on a broken pipe: the output is incomplete)
        with contextlib.suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_NOT_IN_CLASS
    except (errors.PidPbcError, OSError) as exc:
        print(f"pidpbc: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (KeyboardInterrupt, SystemError) as exc:
        # Ctrl-C inside compiled code (the Numba torque kernel) surfaces as a SystemError
        # ("returned a result with an exception set") caused by the KeyboardInterrupt
        if not _caused_by_interrupt(exc):
            raise
        # a progress bar's line was ended by its context manager on the way out
        print("pidpbc: interrupted (Ctrl-C); files already written are complete", file=sys.stderr)
        return EXIT_INTERRUPTED


def _caused_by_interrupt(exc: BaseException | None) -> bool:
    """Whether ``exc`` is a KeyboardInterrupt or was raised by one (its cause or context)."""
    seen: list[BaseException] = []  # exceptions compare by identity
    while exc is not None and exc not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.append(exc)
        exc = exc.__cause__ or exc.__context__
    return False


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
