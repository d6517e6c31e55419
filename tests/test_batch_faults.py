"""simulate_many when the batch itself fails: nothing finished is lost, nothing hangs.

Real faults, no mocks: a joblib worker process that kills itself at a chosen run, every worker
of a real Dask ``LocalCluster`` killed under a batch, SIGINT and SIGTERM sent to a driver
process running a batch on joblib's loky workers. The rows that come back are compared with
the serial runs exactly (``np.array_equal``): a fault may lose rows, never change one.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin.errors import BatchError, BatchInterrupted, ConfigurationError, SimulationError

SHORT = {"t_final": 1.5, "solver": pp.Solver(n_out=7)}
ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent


# ---------------------------------------------------------------------------- run functions
class KillOnce:
    """A zero disturbance (m,) that, on its first call in a process, SIGKILLs the processes
    ``pids`` and then its own process, unless ``marker`` exists (it makes it first, so the
    run made again elsewhere, or in the reference run, goes through)."""

    def __init__(self, marker: str, m: int = 1, pids: tuple[int, ...] = ()) -> None:
        self.marker, self.m, self.pids = marker, m, tuple(pids)
        self.checked = False

    def __call__(self, t: float) -> np.ndarray:
        if not self.checked:
            self.checked = True
            if not os.path.exists(self.marker):
                Path(self.marker).touch()
                for pid in self.pids:
                    if pid != os.getpid():
                        os.kill(pid, signal.SIGKILL)
                os.kill(os.getpid(), signal.SIGKILL)
        return np.zeros(self.m)


class Touch:
    """A zero disturbance (m,) that makes the file ``path`` on its first call: the run has
    started."""

    def __init__(self, path: str, m: int = 1) -> None:
        self.path, self.m = path, m
        self.touched = False

    def __call__(self, t: float) -> np.ndarray:
        if not self.touched:
            self.touched = True
            Path(self.path).touch()
        return np.zeros(self.m)


def _disturbances(tmp_path: Path, N: int, kill_at: int, pids: tuple[int, ...] = ()) -> list:
    """Run ``kill_at`` kills its worker (and ``pids``) once; the others are plain zeros."""
    return [
        KillOnce(str(tmp_path / "killed"), pids=pids) if i == kill_at else np.zeros(1)
        for i in range(N)
    ]


def _q0s(N: int) -> np.ndarray:
    return np.column_stack([np.linspace(-0.3, 0.8, N), np.linspace(-0.5, 0.5, N)])


COLUMNS = ("final_error", "error_norm", "settling_time", "peak_torque", "t_end", "nfev")


def _same_rows(a: pp.BatchResult, b: pp.BatchResult, rows) -> None:
    rows = np.asarray(rows, dtype=int)
    assert [a.status[i] for i in rows] == [b.status[i] for i in rows]
    assert [a.message[i] for i in rows] == [b.message[i] for i in rows]
    for name in COLUMNS:
        assert np.array_equal(getattr(a, name)[rows], getattr(b, name)[rows], equal_nan=True)


def _assert_partial(partial: pp.BatchResult, reference: pp.BatchResult, lost: int) -> None:
    """``partial`` has every run in input order, ``lost`` among the missing ones, and its
    finished rows equal to the reference."""
    N = len(reference)
    assert len(partial) == N and np.array_equal(partial.q0, reference.q0)
    missing = partial.missing
    assert lost in missing and not partial.complete
    done = np.setdiff1d(np.arange(N), missing)
    assert done.size > 0
    _same_rows(partial, reference, done)
    assert all(partial.status[i] == "missing" for i in missing)
    assert all("TerminatedWorkerError" in partial.message[i] for i in missing)
    assert np.all(np.isnan(partial.error_norm[missing])) and np.all(partial.nfev[missing] == 0)
    assert partial.counts()["missing"] == missing.size
    text = partial.summary()
    assert f"MISSING: {missing.size} of {N} runs have no result" in text


# ---------------------------------------------------------------------------- bad batches
def test_no_runs_is_a_configuration_error(ctrl):
    with pytest.raises(ConfigurationError, match="at least one run; q0s has 0"):
        pp.simulate_many(ctrl, np.zeros((0, 2)), n_jobs=1, **SHORT)
    with pytest.raises(ConfigurationError, match="at least one run; options has 0"):
        pp.simulate_many(ctrl, [0.1, 0.0], options=[], n_jobs=1, **SHORT)


def test_on_error_must_be_raise_or_keep(ctrl):
    with pytest.raises(ConfigurationError, match="on_error must be 'raise' or 'keep'"):
        pp.simulate_many(ctrl, [0.1, 0.0], n_jobs=1, on_error="ignore", **SHORT)


def test_partial_rows_and_their_summary(ctrl):
    # a complete batch has nothing missing; the error's classes are the family's
    runs = pp.simulate_many(ctrl, _q0s(3), n_jobs=1, **SHORT)
    assert runs.complete and runs.missing.size == 0 and "MISSING" not in runs.summary()
    assert issubclass(BatchError, SimulationError) and issubclass(BatchError, RuntimeError)
    assert issubclass(BatchInterrupted, KeyboardInterrupt)
    assert not issubclass(BatchInterrupted, Exception)  # except Exception does not stop Ctrl-C


class InterruptAt:
    """A zero disturbance (m,) that raises KeyboardInterrupt on its first call, as Ctrl-C
    arriving during that run would."""

    def __init__(self, m: int = 1) -> None:
        self.m = m

    def __call__(self, t: float) -> np.ndarray:
        raise KeyboardInterrupt


def test_ctrl_c_in_a_serial_batch_keeps_every_run_finished_before(ctrl):
    N = 6
    dist = [InterruptAt() if i == 4 else np.zeros(1) for i in range(N)]
    reference = pp.simulate_many(ctrl, _q0s(N)[:4], disturbances=dist[:4], n_jobs=1, **SHORT)
    with pytest.raises(BatchInterrupted, match="interrupted with 4 of 6 runs done") as info:
        # one task of 6 runs: the rows still come back one by one
        pp.simulate_many(ctrl, _q0s(N), disturbances=dist, n_jobs=1, chunk_size=6, **SHORT)
    partial = info.value.partial
    assert list(partial.missing) == [4, 5] and list(info.value.missing) == [4, 5]
    assert isinstance(info.value.__cause__, KeyboardInterrupt)
    _same_rows(partial, reference, range(4))
    assert "KeyboardInterrupt" in partial.message[4]


# ---------------------------------------------------------------------------- joblib
@pytest.fixture(scope="module")
def killed_reference(ctrl, tmp_path_factory):
    """The serial runs of the killing batch, the killer disarmed (its marker made)."""
    where = tmp_path_factory.mktemp("reference")
    (where / "killed").touch()
    N = 12
    return pp.simulate_many(
        ctrl, _q0s(N), disturbances=_disturbances(where, N, 6), n_jobs=1, **SHORT
    )


def test_a_killed_joblib_worker_raises_batch_error_with_the_finished_rows(
    ctrl, tmp_path, killed_reference
):
    N = len(killed_reference)
    with pytest.raises(BatchError, match=r"TerminatedWorkerError.*\.partial") as info:
        pp.simulate_many(
            ctrl,
            _q0s(N),
            disturbances=_disturbances(tmp_path, N, 6),
            n_jobs=2,
            chunk_size=1,
            **SHORT,
        )
    assert (tmp_path / "killed").exists()  # the worker did die
    exc = info.value
    assert exc.reason.startswith("TerminatedWorkerError")
    assert isinstance(exc.__cause__, Exception)
    assert type(exc.__cause__).__name__ == "TerminatedWorkerError"
    _assert_partial(exc.partial, killed_reference, 6)
    assert np.array_equal(exc.missing, exc.partial.missing)


def test_a_killed_joblib_worker_with_on_error_keep_returns_the_finished_rows(
    ctrl, tmp_path, killed_reference
):
    N = len(killed_reference)
    runs = pp.simulate_many(
        ctrl,
        _q0s(N),
        disturbances=_disturbances(tmp_path, N, 6),
        n_jobs=2,
        chunk_size=2,
        keep_trajectories=True,
        on_error="keep",
        **SHORT,
    )
    _assert_partial(runs, killed_reference, 6)
    assert 7 in runs.missing  # run 6's task (runs 6 and 7) died with its worker
    assert all((t is None) == (i in runs.missing) for i, t in enumerate(runs.trajectories))
    # the missing runs start again from the partial result's own columns
    again = pp.simulate_many(ctrl, runs.q0[runs.missing], n_jobs=1, **SHORT)
    assert again.complete and len(again) == runs.missing.size


# ---------------------------------------------------------------------------- Dask
@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("dask.distributed", reason="pip install 'pidpbc_pin[dask]'")
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        yield cluster


def test_a_closed_dask_client_is_a_configuration_error(ctrl, cluster):
    distributed = pytest.importorskip("dask.distributed")
    client = distributed.Client(cluster, set_as_default=False)
    client.close()
    with pytest.raises(ConfigurationError, match="the Dask client is closed"):
        pp.simulate_many(ctrl, _q0s(2), backend=client, **SHORT)


@pytest.mark.slow
def test_dask_losing_every_worker_that_holds_the_controller_sends_it_again(
    ctrl, cluster, tmp_path, killed_reference
):
    distributed = pytest.importorskip("dask.distributed")
    N = len(killed_reference)
    with distributed.Client(cluster, set_as_default=False) as client:
        before = tuple(client.run(os.getpid).values())
        assert len(before) == 2
        # run 6 kills both workers: no copy of the controller is left on the cluster
        runs = pp.simulate_many(
            ctrl,
            _q0s(N),
            disturbances=_disturbances(tmp_path, N, 6, pids=before),
            backend=client,
            chunk_size=1,
            **SHORT,
        )
        assert (tmp_path / "killed").exists()
        client.wait_for_workers(2, timeout=60)
        after = tuple(client.run(os.getpid).values())
    assert not set(before) & set(after)  # both workers were replaced
    assert runs.complete and len(runs) == N
    _same_rows(runs, killed_reference, np.arange(N))


# ---------------------------------------------------------------------------- signals
DRIVER = textwrap.dedent(
    """
    import json, signal, sys
    import numpy as np
    import pidpbc_pin as pp
    sys.path.insert(0, {tests!r})
    from test_batch_faults import Touch

    signal.signal(signal.SIGINT, signal.default_int_handler)
    robot = pp.load_model(pp.SEC_6_2.model)
    ctrl = pp.PIDPBC(robot, pp.SEC_6_2.gains, [0.0, 0.0], cancel_potential=False)
    N = 400
    q0s = np.column_stack([np.linspace(-0.3, 0.8, N), np.zeros(N)])
    dist = [Touch({started!r} + "/" + str(i)) for i in range(N)]
    try:
        pp.simulate_many(ctrl, q0s, disturbances=dist, n_jobs=2, chunk_size=1,
                         t_final=10.0, n_out=3)
    except pp.BatchInterrupted as exc:
        with open({out!r}, "w") as f:
            json.dump({{"status": exc.partial.status,
                        "missing": exc.partial.missing.tolist()}}, f)
        sys.exit(3)
    sys.exit(0)
    """
)


def _descendants(pid: int) -> set[int]:
    """Process ids of every descendant of ``pid`` (psutil, else /proc)."""
    try:
        import psutil
    except ImportError:
        parents: dict[int, int] = {}
        for entry in Path("/proc").iterdir():
            if entry.name.isdigit():
                try:
                    stat = (entry / "stat").read_text()
                except OSError:
                    continue
                parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
        found, frontier = set(), {pid}
        while frontier:
            frontier = {p for p, pp_ in parents.items() if pp_ in frontier} - found
            found |= frontier
        return found
    try:
        return {p.pid for p in psutil.Process(pid).children(recursive=True)}
    except psutil.NoSuchProcess:
        return set()


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for pid in pids:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        try:  # a zombie (exited, not yet reaped by its parent) is gone too
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            state = "R"
        if state != "Z":
            alive.add(pid)
    return alive


def _driver_under_way(tmp_path: Path, runs_started: int) -> tuple[subprocess.Popen, set[int]]:
    """A driver process in the middle of a batch on two loky workers: ``runs_started`` runs
    have started; its descendant processes."""
    started = tmp_path / "started"
    started.mkdir()
    script = tmp_path / "driver.py"
    script.write_text(
        DRIVER.format(tests=str(TESTS), started=str(started), out=str(tmp_path / "out.json"))
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(TESTS)])}
    proc = subprocess.Popen([sys.executable, str(script)], env=env, cwd=tmp_path)
    deadline = time.monotonic() + 120
    while len(list(started.iterdir())) < runs_started:
        assert proc.poll() is None, "the driver ended before the batch was under way"
        assert time.monotonic() < deadline, "the batch did not start"
        time.sleep(0.05)
    workers = _descendants(proc.pid)
    assert len(workers) >= 2  # the two loky workers (and loky's resource tracker)
    return proc, workers


def _gone_within(workers: set[int], seconds: float) -> float:
    t0 = time.monotonic()
    while _alive(workers):
        assert time.monotonic() - t0 < seconds, f"workers {_alive(workers)} still alive"
        time.sleep(0.05)
    return time.monotonic() - t0


@pytest.mark.slow
def test_sigterm_on_the_driver_stops_its_workers(tmp_path):
    proc, workers = _driver_under_way(tmp_path, 4)
    proc.send_signal(signal.SIGTERM)
    try:
        assert proc.wait(timeout=30) == 128 + signal.SIGTERM  # SystemExit(143)
    finally:
        proc.kill()
    _gone_within(workers, 5.0)


@pytest.mark.slow
def test_workers_end_with_a_driver_killed_outright(tmp_path):
    # SIGKILL leaves the driver no chance to stop them: each worker watches its driver
    proc, workers = _driver_under_way(tmp_path, 4)
    proc.kill()
    assert proc.wait(timeout=30) == -signal.SIGKILL
    _gone_within(workers, 5.0)


@pytest.mark.slow
def test_ctrl_c_on_the_driver_keeps_the_finished_rows_and_stops_the_workers(tmp_path):
    proc, workers = _driver_under_way(tmp_path, 8)  # at most 2 under way: >= 6 finished
    proc.send_signal(signal.SIGINT)
    try:
        assert proc.wait(timeout=30) == 3  # caught BatchInterrupted, wrote the rows
    finally:
        proc.kill()
    _gone_within(workers, 5.0)
    out = json.loads((tmp_path / "out.json").read_text())
    status, missing = out["status"], set(out["missing"])
    assert len(status) == 400
    done = [s for i, s in enumerate(status) if i not in missing]
    assert len(done) >= 6 and all(s != "missing" for s in done)
    assert all(status[i] == "missing" for i in missing) and missing
