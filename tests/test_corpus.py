"""The fuzz corpus of issue 9, kept: every bad input gets a named error, never a traceback.

Three parts:

- ``tests/data/corpus/cases.py``: the corpus's API cases, each must raise its
  ``PidPbcError`` subclass with a message naming the argument, the value and what is
  accepted; and its CLI cases, each must exit 2 with one line, no traceback;
- a walk over every public function and class of ``pidpbc_pin`` and ``pidpbc_pin.viz``
  (``__all__``) that substitutes each garbage value of ``tests/data/corpus/garbage.py``
  (None, 'abc', NaN, a list of lists, 10**400, True) for one argument at a time of a valid
  call (and for all required arguments at once): whatever is raised must be a
  ``PidPbcError`` (accepting is allowed), within ``CALL_TIME_LIMIT`` CPU seconds a call.

Cases whose validation lives in a module still to refuse them (``where`` in the table,
``OTHER_OWNERS`` below for the walk) are reported as expected failures naming the call and
what it raised.
"""

from __future__ import annotations

import importlib.util
import inspect
import re
import signal
import typing
from pathlib import Path

import matplotlib
import numpy as np
import pytest

import pidpbc_pin as pp
import pidpbc_pin.viz as viz
from pidpbc_pin import cli

matplotlib.use("Agg")

CORPUS = Path(__file__).parent / "data" / "corpus"
#: CPU seconds any one call of the walk may take (a hang is a failure); counted on the
#: process's CPU clock (ITIMER_PROF), so a busy machine does not turn a slow call into a hang
CALL_TIME_LIMIT = 10.0
#: wall-clock seconds a call may take: the backstop for a call blocked without using the CPU
CALL_WALL_LIMIT = 120.0
#: modules whose argument validation is tested strictly here
OWN = ("controller", "discrete", "files", "cli", "viz", "robot", "assumptions", "simulation")
#: public names whose argument validation lives in modules still to refuse all garbage
OTHER_OWNERS: dict[str, str] = {}


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"corpus_{name}", CORPUS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


CASES = _load("cases")
GARBAGE = _load("garbage")


@pytest.fixture(scope="module")
def world():
    robot = pp.SEC_6_2.robot()
    gains = pp.SEC_6_2.gains
    ctrl = pp.SEC_6_2.controller(robot)
    traj = pp.simulate(ctrl, [0.1, 0.0], t_final=0.1, solver=pp.Solver(n_out=11))
    basin = pp.basin_map(ctrl, {"pendulum": [0.0, 0.1], "cart": [0.0, 0.1]}, 0.1, n_jobs=1)
    region = pp.region_of_attraction(ctrl, samples=16, seed=0)
    scenarios = pp.Scenarios(
        q0=[0.1, 0.0], t_final=0.1, region_samples=16, mass_length=0.0, noise=None, saturation=None
    )
    return {
        "robot": robot,
        "gains": gains,
        "ctrl": ctrl,
        "traj": traj,
        "basin": basin,
        "region": region,
        "scenarios": scenarios,
    }


class _Timeout(BaseException):
    """A call of the walk ran past CALL_TIME_LIMIT."""


def _bounded(fn, *args, **kwargs):
    """fn(*args, **kwargs) with a SIGPROF after CALL_TIME_LIMIT seconds of CPU and a SIGALRM
    after CALL_WALL_LIMIT seconds of wall clock."""

    def alarm(signum, frame):
        raise _Timeout()

    old_prof = signal.signal(signal.SIGPROF, alarm)
    old_alarm = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_PROF, CALL_TIME_LIMIT)
    signal.setitimer(signal.ITIMER_REAL, CALL_WALL_LIMIT)
    try:
        return fn(*args, **kwargs)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.signal(signal.SIGALRM, old_alarm)
        signal.signal(signal.SIGPROF, old_prof)


# ---------------------------------------------------------------------------- the table
@pytest.mark.parametrize("case", CASES.API_CASES, ids=[c[0] for c in CASES.API_CASES])
def test_api_case_gets_its_named_error(case, world, tmp_path):
    from pidpbc_pin.viz.meshcat import save_html
    from pidpbc_pin.viz.plots import plot_positions, save_figure

    ident, where, call, error, message = case
    ns = {
        "pp": pp,
        "np": np,
        "tmp": tmp_path,
        "xml": world["robot"].urdf_xml,
        "save_figure": save_figure,
        "save_html": save_html,
        "plot": lambda: plot_positions(world["traj"]),
        "ctrl_traj": lambda: world["traj"],
        **world,
    }
    expected = getattr(pp, error)
    try:
        _bounded(eval, call, ns)  # noqa: S307 - expressions of the corpus table
    except expected as exc:
        if re.search(message, str(exc)):
            return
        outcome = f"{type(exc).__name__} with another message: {exc}"
    except _Timeout:
        outcome = f"no answer within {CALL_TIME_LIMIT:g} s of CPU"
    except BaseException as exc:  # noqa: BLE001 - the point is to see what came
        outcome = f"{type(exc).__name__}: {exc}"
    else:
        outcome = "accepted silently"
    if where not in OWN:
        pytest.xfail(f"{where}: {call} -> {outcome}")
    pytest.fail(f"{ident}: {call} -> {outcome}; expected {error} matching {message!r}")


@pytest.mark.parametrize("case", CASES.CLI_CASES, ids=[c[0] for c in CASES.CLI_CASES])
def test_cli_case_exits_2_with_one_line(case, tmp_path, capsys):
    ident, _, argv, message = case
    (tmp_path / "a_file").write_text("not a directory", encoding="utf-8")
    args = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    try:
        code = cli.main(args)
    except SystemExit as exc:
        code = int(exc.code)
    out, err = capsys.readouterr()
    assert code == cli.EXIT_BAD_INPUT, (ident, code, out, err)
    assert err.startswith("pidpbc: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    assert re.search(message, err), (ident, err)
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


# ---------------------------------------------------------------------------- the walk
def _public() -> list[tuple[str, object]]:
    out = []
    for module in (pp, viz):
        for name in module.__all__:
            obj = getattr(module, name)
            if not callable(obj) or (inspect.isclass(obj) and issubclass(obj, BaseException)):
                continue
            if inspect.isclass(obj) and getattr(obj, "_is_protocol", False):
                continue  # typing.Protocol: a type to implement, not to call
            if obj is typing.Any:
                continue
            out.append((name, obj))
    return out


def _calls(name: str, obj, valid: dict) -> list[tuple[str, tuple, dict]]:
    sig = inspect.signature(obj)
    kinds = (
        inspect.Parameter.POSITIONAL_ONLY,
        inspect.Parameter.POSITIONAL_OR_KEYWORD,
        inspect.Parameter.KEYWORD_ONLY,
    )
    params = [p for p in sig.parameters.values() if p.kind in kinds and not p.name.startswith("_")]
    required = [p for p in params if p.default is p.empty and p.kind != p.KEYWORD_ONLY]
    calls = []
    for gid, g in GARBAGE.GARBAGE.items():
        calls.append((f"{name}({', '.join([gid] * len(required))})", (g,) * len(required), {}))
        if name in valid:
            for p in params:
                kw = dict(valid[name])
                kw[p.name] = g
                calls.append((f"{name}(..., {p.name}={gid})", (), kw))
    return calls


@pytest.mark.parametrize("name", [n for n, _ in _public()])
def test_garbage_gets_only_named_errors(name, world, tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    monkeypatch.chdir(tmp_path)  # a garbage path must not write into the source tree
    obj = dict(_public())[name]
    fixtures = dict(world, fig=viz.plot_positions(world["traj"]), tmp=tmp_path)
    valid = GARBAGE.valid_calls(fixtures)
    bad = []
    for label, args, kw in _calls(name, obj, valid):
        try:
            _bounded(obj, *args, **kw)
        except pp.PidPbcError:
            pass
        except _Timeout:
            bad.append(f"{label}: no answer within {CALL_TIME_LIMIT:g} s of CPU")
        except BaseException as exc:  # noqa: BLE001 - the point is to see what came
            bad.append(f"{label}: {type(exc).__name__}: {str(exc)[:120]}")
        finally:
            plt.close("all")
    if bad and name in OTHER_OWNERS:
        pytest.xfail(f"{OTHER_OWNERS[name]}: {len(bad)} calls: " + " | ".join(bad))
    assert not bad, "\n".join(bad)
