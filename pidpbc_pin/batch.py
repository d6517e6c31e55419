"""Batches of independent closed-loop runs: :func:`simulate_many` and :class:`BatchResult`.

Everything users do after one simulation (basins of attraction, robustness to a plant that is
not the model, Monte-Carlo over noise seeds, gain sweeps) is many independent calls of
:func:`~pidpbc_pin.simulate`. :func:`simulate_many` makes them, with

- joblib's local worker processes by default (``n_jobs=-1``: all cores; ``n_jobs=1``: serial,
  in this process), or a Dask cluster (``backend=client`` or ``backend="dask"``);
- several runs per task (``chunk_size``) so that starting a task does not dominate short
  runs;
- the controller pickled once a batch and unpickled once per worker thread, which then
  reuses its copy for every run it makes (as the serial run reuses the caller's);
- results in input order and equal bit for bit to the serial runs: each run is the same
  deterministic computation on an exact copy of the controller (``PIDPBC`` and ``Robot``
  pickle their state exactly), whichever process makes it;
- memory bounded: unless ``keep_trajectories=True`` a worker sends back only one summary row
  per run (status, convergence, final error, settling time, peak torque, cost), never the
  trajectory,
  and a task's rows travel as columns (a float64 buffer, the statuses and messages);
- an error in one run (a configuration where the control law is singular, a bad per-run
  option) becomes that row's status ``"error"`` and message; arguments that are wrong for
  every run raise before any run starts;
- rows kept as they come back: when the batch itself fails (a worker process dies, the Dask
  cluster fails) the finished rows travel with the :class:`~pidpbc_pin.errors.BatchError`
  (``exc.partial``, the others marked ``"missing"``), or come back as the result with
  ``on_error="keep"``; Ctrl-C raises :class:`~pidpbc_pin.errors.BatchInterrupted` with them,
  and SIGTERM stops the local workers before the process exits; a joblib worker process
  also ends by itself within a second of its driver, however that ends. When a Dask
  cluster loses every copy of the controller, the batch sends it again (at most 3 times)
  with the tasks it cancelled.
"""

from __future__ import annotations

import functools
import inspect
import logging
import math
import os
import pickle
import signal
import sys
import threading
import time
import uuid
import warnings
from collections.abc import Callable, Generator, Iterable, Iterator, Mapping, Sequence
from contextlib import closing, contextmanager, suppress
from dataclasses import dataclass, replace
from typing import (
    TYPE_CHECKING,
    Any,
    NamedTuple,
    TypeAlias,
    Union,
    cast,
    overload,
)

import numpy as np
from numpy.typing import ArrayLike

from . import _progress, validation
from ._lazy import LazyModule, lazy_type
from .errors import BatchError, BatchInterrupted, ConfigurationError, PidPbcError
from .protocols import SeedLike
from .reports import Result, Table
from .robot import Robot, require_robot
from .simulation import STATUSES, Controller, Trajectory, simulate
from .simulation.options import (
    DEPRECATED,
    GROUPS,
    KEYWORDS,
    make_options,
    resolve,
    set_field,
    warn_deprecated,
)
from .simulation.options import given as field_given
from .simulation.trajectory import check_settling

if TYPE_CHECKING:
    import pandas as pd
    from dask.distributed import Client
else:
    pd = LazyModule("pandas", hint="pip install 'pidpbc_pin[pandas]'")
    Client = lazy_type("dask.distributed", "Client")

__all__ = [
    "BATCH_STATUSES",
    "BatchError",
    "BatchInterrupted",
    "BatchResult",
    "RunSummary",
    "simulate_many",
]

_log = logging.getLogger(__name__)

#: Possible values of a run's status: those of :data:`pidpbc_pin.simulation.STATUSES`,
#: ``"error"`` for a run that raised before or while running (its message says why), and
#: ``"missing"`` for a run whose result never came back because the batch stopped (a worker
#: died, Ctrl-C; its message says why; only in a partial result, see ``BatchResult.missing``).
BATCH_STATUSES = (*STATUSES, "error", "missing")
#: The status of a row without a result (the batch stopped before it came back).
MISSING = "missing"
#: What ``simulate_many(..., on_error=)`` accepts.
ON_ERROR = ("raise", "keep")

#: Keyword arguments of :func:`~pidpbc_pin.simulate`, passed on as given (each value is
#: whatever its keyword accepts; simulate() validates them).
Keywords: TypeAlias = "dict[str, Any]"
#: What ``simulate_many(..., backend=)`` accepts: None or "joblib" (local processes), "dask"
#: (the current ``dask.distributed`` Client) or a ``dask.distributed.Client``.
Backend: TypeAlias = Union[str, Client, None]  # noqa: UP007 - on 3.10 `|` refuses a lazy_type
#: What ``Physics(disturbance=)`` of ``simulate`` accepts: a constant (m,) or a function of t [s].
Disturbance: TypeAlias = "ArrayLike | Callable[[float], ArrayLike] | None"


# Per-run arguments of simulate_many -> the simulate() keyword each one feeds.
_PER_RUN = {"plants": "plant", "disturbances": "disturbance", "seeds": "seed"}
_RESERVED = ("ctrl", "q0", "v0")
_TASKS_PER_WORKER = 4  # default chunking: at least about this many tasks per worker ...
_MAX_CHUNK = 64  # ... and at most this many runs per task (progress, load balance)


# ---------------------------------------------------------------------------- result rows
@dataclass(frozen=True, repr=False)
class RunSummary:
    """One run of a batch: the row :class:`BatchResult` holds for it.

    Attributes:
        index: position of the run in the batch (input order).
        status: one of :data:`BATCH_STATUSES` (why the run ended).
        message: the outcome (``Trajectory.message``, or ``"ErrorType: ..."`` for ``"error"``).
        converged: ``Trajectory.converged`` of the run (its default tolerances); False for a
            run that stopped or raised.
        q0, v0: initial state (n,) [m]/[rad], [m/s]/[rad/s].
        final_error: :math:`q(t_{end}) - q^\\star(t_{end})` (n,) (NaN for ``"error"``).
        error_norm: Euclidean norm of ``final_error``.
        settling_time: ``Trajectory.settling_time(**settling)`` [s] on the recorded samples
            (``inf``: never settles; NaN for ``"error"``).
        peak_torque: :math:`\\max_k |\\tau_i(t_k)|` over the recorded samples (m,) [N]/[N m].
        t_end: last time reached [s]; nfev: vector-field evaluations.
        wall_time: wall-clock time of the whole ``simulate`` call [s] in its worker.
        cpu_time: CPU time of that call [s] in its worker (``time.process_time``): the cost
            of the run itself when other processes share the cores.
        trajectory: the :class:`~pidpbc_pin.Trajectory` when ``keep_trajectories=True``.
    """

    index: int
    status: str
    message: str
    q0: np.ndarray
    v0: np.ndarray
    final_error: np.ndarray
    error_norm: float
    settling_time: float
    peak_torque: np.ndarray
    t_end: float
    nfev: int
    wall_time: float
    cpu_time: float
    trajectory: Trajectory | None = None
    converged: bool = False

    @property
    def success(self) -> bool:
        """True when the run reached ``t_final`` without a stop event (not that it
        converged: :attr:`converged`)."""
        return self.status == "success"

    def __repr__(self) -> str:
        return (
            f"RunSummary(index={self.index}, status={self.status!r}, converged={self.converged}, "
            f"error_norm={self.error_norm:.3g}, settling_time={self.settling_time:.4g} s, "
            f"peak_torque={np.array2string(self.peak_torque, precision=4)})"
        )


# ---------------------------------------------------------------------------- result table
@dataclass(frozen=True, repr=False, eq=False)
class BatchResult(Result):
    """Result of :func:`simulate_many`: one row per run, in input order.

    Columns are NumPy arrays with one row per run (``len(result)`` rows). ``result[i]`` is
    the :class:`RunSummary` of run i; ``result[mask]``, ``result[2:5]`` or
    ``result[[0, 3]]`` a smaller :class:`BatchResult`. :meth:`to_pandas` gives a
    ``pandas.DataFrame``; ``print(result)`` a text summary; notebooks show an HTML table.

    Attributes:
        status, message: (N,) tuples of str (see :data:`BATCH_STATUSES`): why each run ended.
        converged: (N,) bool, ``Trajectory.converged`` of each run (final error and velocity
            within :data:`~pidpbc_pin.simulation.CONVERGENCE_Q_TOL` and
            :data:`~pidpbc_pin.simulation.CONVERGENCE_V_TOL` over the last
            :data:`~pidpbc_pin.simulation.SETTLE_FRACTION` of its last segment); False for
            a run that stopped or raised, and for every row when not given.
        q0, v0: initial states (N, n).
        final_error: (N, n); error_norm: (N,); settling_time: (N,) [s].
        peak_torque: (N, m) [N]/[N m], over the recorded samples.
        t_end: (N,) [s]; nfev: (N,) int; wall_time, cpu_time: (N,) [s] per run in its
            worker.
        trajectories: a tuple of N :class:`~pidpbc_pin.Trajectory` (``None`` for a run that
            raised) when ``keep_trajectories=True``, else ``None``.
        coordinate_names, actuated_names: column labels of q and tau.
        robot_name: the controller's robot.
        backend: where the runs were made (``"serial"``, ``"joblib"``, ``"dask"``).
        workers: number of worker processes (or Dask worker threads) used.
        chunk_size: runs per task.
        elapsed: wall-clock time of the whole batch [s].

    ``to_dict`` (every column, without the trajectories), ``to_json`` and the summaries come
    from :class:`~pidpbc_pin.reports.Result`.

    A partial result (``BatchError.partial``, or ``simulate_many(..., on_error="keep")``
    after a failure) has a row for every run too: the runs whose result never came back
    have status ``"missing"`` (the reason in their message), NaN values and ``nfev`` 0;
    :attr:`missing` lists them and the summary says how many.
    """

    status: tuple[str, ...]
    message: tuple[str, ...]
    q0: np.ndarray
    v0: np.ndarray
    final_error: np.ndarray
    error_norm: np.ndarray
    settling_time: np.ndarray
    peak_torque: np.ndarray
    t_end: np.ndarray
    nfev: np.ndarray
    wall_time: np.ndarray
    cpu_time: np.ndarray
    converged: np.ndarray = None  # type: ignore[assignment]  # None -> all False
    trajectories: tuple[Trajectory | None, ...] | None = None
    coordinate_names: tuple[str, ...] = ()
    actuated_names: tuple[str, ...] = ()
    robot_name: str = ""
    backend: str = "serial"
    workers: int = 1
    chunk_size: int = 1
    elapsed: float = float("nan")
    #: the array columns, in the order of :meth:`to_pandas` (after status and message)
    _COLUMNS = (
        "converged",
        *(k for k, v in __annotations__.items() if v == "np.ndarray" and k != "converged"),
    )
    #: how the batch was run
    _RUN = ("backend", "workers", "chunk_size", "elapsed")
    _FAILURES = 5  # failed runs whose messages the summary lists
    _ROWS = 10  # runs the summary's table shows
    _css = "pidpbc-batch"

    def __post_init__(self) -> None:
        # a table made without the column counts no run as converged (never the reverse)
        if self.converged is None and not hasattr(self.status, "__len__"):
            raise ConfigurationError(
                f"status must be a sequence of run statuses, got {type(self.status).__name__}"
            )
        conv = np.zeros(len(self.status), dtype=bool) if self.converged is None else self.converged
        object.__setattr__(self, "converged", np.asarray(conv, dtype=bool).reshape(-1))

    # ------------------------------------------------------------------ table protocol
    def __len__(self) -> int:
        return len(self.status)

    def __iter__(self) -> Iterator[RunSummary]:
        return (self._row(i) for i in range(len(self)))

    @overload
    def __getitem__(self, key: int | np.integer) -> RunSummary: ...

    @overload
    def __getitem__(self, key: slice | Sequence[int] | np.ndarray) -> BatchResult: ...

    def __getitem__(
        self, key: int | np.integer | slice | Sequence[int] | np.ndarray
    ) -> RunSummary | BatchResult:
        if isinstance(key, (int, np.integer)):
            return self._row(int(self._indices([int(key)])[0]))
        idx = self._indices(key)
        picked: dict[str, Any] = {name: getattr(self, name)[idx] for name in self._COLUMNS}
        for name in ("status", "message", "trajectories"):  # tuples (or None)
            rows = getattr(self, name)
            picked[name] = None if rows is None else tuple(rows[i] for i in idx)
        return replace(self, **picked)

    def _indices(self, key: object) -> np.ndarray:
        if isinstance(key, slice):
            return np.arange(len(self))[key]
        arr = np.asarray(key)
        if arr.dtype == bool:
            if arr.shape != (len(self),):
                raise IndexError(f"boolean mask has shape {arr.shape}; expected ({len(self)},)")
            return np.flatnonzero(arr)
        if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.integer):
            raise IndexError(
                f"index a batch with an int, a slice, integer indices or a boolean mask; got "
                f"{key!r}"
            )
        if arr.size and (arr.min() < -len(self) or arr.max() >= len(self)):
            raise IndexError(f"run indices out of range for a batch of {len(self)} runs")
        return arr % max(len(self), 1)

    def _row(self, i: int) -> RunSummary:
        columns = {name: getattr(self, name) for name in self._COLUMNS}
        return RunSummary(
            index=i,
            status=self.status[i],
            message=self.message[i],
            # a row of an (N, k) column, a Python scalar of an (N,) one
            **{name: col[i].item() if col.ndim == 1 else col[i] for name, col in columns.items()},
            trajectory=None if self.trajectories is None else self.trajectories[i],
        )

    # ------------------------------------------------------------------ queries
    @property
    def success(self) -> np.ndarray:
        """Boolean mask (N,) of the runs that reached ``t_final`` without a stop."""
        return np.array([s == "success" for s in self.status], dtype=bool)

    def counts(self) -> dict[str, int]:
        """Number of runs of each status present, in the order of :data:`BATCH_STATUSES`
        (why the runs ended; :attr:`n_converged` counts where they ended)."""
        return {s: self.status.count(s) for s in BATCH_STATUSES if s in self.status}

    @property
    def n_converged(self) -> int:
        """Number of runs that converged (the ``converged`` column)."""
        return int(np.count_nonzero(self.converged))

    @property
    def missing(self) -> np.ndarray:
        """Indices (k,) of the runs without a result (status ``"missing"``): the batch
        stopped before they came back. Empty for a complete batch."""
        return np.array([i for i, s in enumerate(self.status) if s == MISSING], dtype=np.int64)

    @property
    def complete(self) -> bool:
        """True when every run came back (no ``"missing"`` row)."""
        return MISSING not in self.status

    @property
    def runs_per_second(self) -> float:
        """Runs that came back over the wall-clock time of the whole batch [1/s]."""
        done = len(self) - self.status.count(MISSING)
        return done / self.elapsed if self.elapsed > 0 else float("nan")

    # ------------------------------------------------------------------ export
    def to_pandas(self) -> pd.DataFrame:
        """A ``pandas.DataFrame``, one row per run in input order (index ``run``).

        Columns: ``status``, ``converged``, ``message``, ``q0[joint]``, ``v0[joint]``,
        ``error[joint]``,
        ``error_norm``, ``settling_time``, ``peak_tau[joint]``, ``t_end``, ``nfev``,
        ``wall_time``, ``cpu_time``.

        Raises:
            ImportError: pandas is not installed (the message says how to install it).
        """
        try:
            import pandas as pd
        except ImportError as exc:
            raise ImportError(
                "BatchResult.to_pandas() needs pandas, which is not installed: "
                "pip install pandas (or read the columns, e.g. result.error_norm, directly)"
            ) from exc
        names = self.coordinate_names or tuple(f"q{i}" for i in range(self.q0.shape[1]))
        act = self.actuated_names or tuple(f"tau{i}" for i in range(self.peak_torque.shape[1]))
        cols: dict[str, object] = {"status": list(self.status), "converged": self.converged.copy()}
        cols["message"] = list(self.message)
        for key in self._COLUMNS[1:]:
            arr = getattr(self, key)
            if arr.ndim == 1:
                cols[key] = arr
            else:  # a column per joint: q0[joint], v0[...], error[...], peak_tau[...]
                labels = act if key == "peak_torque" else names
                short = {"final_error": "error", "peak_torque": "peak_tau"}.get(key, key)
                cols.update({f"{short}[{lab}]": arr[:, j] for j, lab in enumerate(labels)})
        return pd.DataFrame(cols, index=pd.RangeIndex(len(self), name="run"))

    # ------------------------------------------------------------------ Result hooks
    def _stats(self) -> list[tuple[str, str]]:
        ok = self.success  # the statistics say how far the runs that ran to the end got
        counts = ", ".join(f"{k} {v}" for k, v in self.counts().items())
        tasks = f"{self.workers} worker(s), {self.chunk_size} run(s) per task"
        rows = [
            ("converged", f"{self.n_converged} of {len(self)}"),
            ("runs", f"{len(self)}: {counts}"),
            ("backend", f"{self.backend}, {tasks}"),
            ("elapsed", f"{self.elapsed:.3g} s ({self.runs_per_second:.3g} runs/s)"),
        ]
        done = np.array([s != MISSING for s in self.status], dtype=bool)
        if np.any(done):
            wall, cpu = (np.median(c[done]) * 1e3 for c in (self.wall_time, self.cpu_time))
            rows.append(("cost per run (median)", f"wall {wall:.3g} ms, CPU {cpu:.3g} ms"))
        if np.any(ok):
            e, ts = self.error_norm[ok], self.settling_time[ok]
            fin = ts[np.isfinite(ts)]
            settled = f"median {np.median(fin):.4g} s" if fin.size else "none settled"
            peak = np.array2string(np.max(self.peak_torque[ok], axis=0), precision=4)
            error = f"median {np.median(e):.3g}, max {e.max():.3g}"
            rows += [
                ("|final error| (reached t_final)", error),
                ("settling time (reached t_final)", f"{settled}; {fin.size} of {ts.size} settle"),
                ("peak |tau| (reached t_final)", peak),
            ]
        return rows

    def _failures(self, failures: int) -> list[str]:
        # the runs that stopped first, then those that ran to the end but did not converge;
        # the missing ones (no result) on a line of their own
        lost = self.missing
        stopped = np.setdiff1d(np.flatnonzero(~self.success), lost)
        unsettled = np.flatnonzero(self.success & ~self.converged)
        bad = np.concatenate([stopped, unsettled])
        lines = [
            f"  run {i} ({self.status[i]}): {self.message[i]}"
            if self.status[i] != "success"
            else f"  run {i} (success, did not converge): reached t_end = "
            f"{self.t_end[i]:.4g} s with |final error| {self.error_norm[i]:.3g}"
            for i in bad[:failures]
        ]
        if bad.size > failures:
            lines.append(f"  ... and {bad.size - failures} more runs that did not converge")
        if lost.size:
            lines.append(
                f"  MISSING: {lost.size} of {len(self)} runs have no result (runs "
                f"{_ranges(lost)}): {self.message[lost[0]]}"
            )
        return lines

    def _title(self) -> str:
        return f"BatchResult for {self.robot_name!r}"

    def _lines(self, failures: int = _FAILURES) -> list[str]:
        return [f"  {k}: {v}" for k, v in self._stats()] + self._failures(failures)

    def _table(self) -> Table | None:
        if not len(self):
            return None
        head = ("run", "status", "converged", "|error|", "settling [s]", "peak |tau|", "wall [ms]")
        rows = tuple(
            (
                str(r.index),
                r.status,
                "yes" if r.converged else "no",
                f"{r.error_norm:.3g}",
                f"{r.settling_time:.4g}",
                np.array2string(r.peak_torque, precision=4),
                f"{r.wall_time * 1e3:.3g}",
            )
            for r in map(self._row, range(min(len(self), self._ROWS)))
        )
        return Table(head, rows)

    def _footer(self) -> list[str]:
        more = len(self) - self._ROWS
        return [f"... {more} more runs (to_pandas())"] if more > 0 else []

    def _repr_items(self) -> list[str]:
        counts = ", ".join(f"{k}={v}" for k, v in self.counts().items())
        return [
            repr(self.robot_name),
            f"N={len(self)}",
            f"converged={self.n_converged}",
            counts,
            f"backend={self.backend!r}",
        ]

    def _content(self) -> dict[str, object]:
        return {
            "actuated_names": self.actuated_names,
            "runs": len(self),
            "counts": self.counts(),
            "converged_runs": self.n_converged,
            **{name: getattr(self, name) for name in (*self._RUN, "status", "message")},
            **{name: getattr(self, name) for name in self._COLUMNS},
        }

    def summary(self, failures: int = _FAILURES) -> str:
        """A text summary: the converged runs counted, counts per status, cost, error and
        settling statistics of the runs that reached ``t_final``, the first ``failures`` runs
        that did not converge (with why), and the rows of the first runs."""
        return self._render(self._lines(failures))


def _ranges(indices: np.ndarray, shown: int = 4) -> str:
    """``"3-7, 12, 20-24, ..."``: sorted indices as ranges, the first ``shown`` of them."""
    spans = np.split(indices, np.flatnonzero(np.diff(indices) != 1) + 1)  # runs of +1 steps
    text = [f"{s[0]}" if s.size == 1 else f"{s[0]}-{s[-1]}" for s in spans[:shown]]
    return ", ".join(text) + (", ..." if len(spans) > shown else "")


# ---------------------------------------------------------------------------- the workers
class _Rows(NamedTuple):
    """What a worker sends back for one task: its runs' summary rows as columns.

    ``values`` holds, per run, ``final_error`` (n), ``peak_torque`` (m), then the
    :data:`_SCALARS` (``converged`` as 1.0 or 0.0): one float64 buffer a task, so that a row
    costs its message and about 100 bytes, whatever n and m.
    """

    run: np.ndarray
    status: tuple[str, ...]
    message: tuple[str, ...]
    values: np.ndarray
    nfev: np.ndarray
    trajectories: tuple[Trajectory | None, ...] | None = None


_SCALARS = ("error_norm", "settling_time", "t_end", "wall_time", "cpu_time", "converged")


#: One task: runs [(index, q0, v0, per-run keywords)] done one after the other by a worker.
_Chunk: TypeAlias = "list[tuple[int, np.ndarray, np.ndarray, Keywords]]"


def _summary(traj: Trajectory, settling: Keywords) -> list[float]:
    """final_error, peak_torque, error_norm, settling_time, t_end of a run (NaN for a torque
    column without a finite sample)."""
    err = np.asarray(traj.final_error(), dtype=float)
    tau = np.abs(np.asarray(traj.tau, dtype=float))
    finite = np.isfinite(tau)
    peak = np.where(finite.any(axis=0), np.where(finite, tau, -np.inf).max(axis=0), np.nan)
    ts = traj.settling_time(**settling) if traj.success else float("nan")
    return [*err, *peak, float(np.linalg.norm(err)), float(ts), traj.t_end]


def _run_chunk(
    ctrl: Controller, common: Keywords, jobs: _Chunk, keep: bool, settling: Keywords
) -> _Rows:
    """Run ``jobs`` [(index, q0, v0, per-run keywords)] one after the other; one row each.

    The trajectory is kept only when ``keep``, and then without its controller when that is
    ``ctrl`` (the caller has it), so that no copy of the robot travels back.
    """
    n, m = ctrl.robot.n, ctrl.robot.m
    rows: list[tuple[int, str, str, np.ndarray, int, Trajectory | None]] = []
    for index, q0, v0, extra in jobs:
        wall0, cpu0 = time.perf_counter(), time.process_time()
        try:
            traj = simulate(ctrl, q0, v0=v0, **_keywords(common, extra))
            status, message, nfev = traj.status, traj.message, int(traj.nfev)
            values, converged = _summary(traj, settling), traj.converged
        except Exception as exc:  # one bad run must not stop the batch: it is its row's status
            traj, status, message, nfev = None, "error", f"{type(exc).__name__}: {exc}", 0
            values, converged = [math.nan] * (n + m + 3), False
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        if traj is not None and keep and traj.controller is ctrl:
            traj.controller = None  # the caller has it: no copy of the robot travels back
        row = np.array([*values, wall, cpu, float(converged)])
        rows.append((index, status, message, row, nfev, traj if keep else None))
    run, statuses, messages, buffer, nfevs, trajectories = zip(*rows, strict=True)
    return _Rows(
        np.array(run, dtype=np.int64),
        statuses,
        messages,
        np.array(buffer, dtype=float),
        np.array(nfevs, dtype=np.int64),
        trajectories if keep else None,
    )


# ---------------------------------------------------------------------------- shipping
class _Shipped(NamedTuple):
    """The controller as it travels to the workers: its pickle, and a name of its own to each
    batch (a worker's copy serves one batch only: a controller that changes as it runs
    starts every batch as the caller's, not as a worker left it)."""

    token: str
    payload: bytes


def _ship(ctrl: Controller) -> _Shipped:
    """Pickle ``ctrl`` once for the whole batch (cloudpickle, as joblib and Dask do, so that
    a controller class defined in ``__main__`` or a notebook travels too)."""
    import cloudpickle

    try:
        payload = cloudpickle.dumps(ctrl, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as exc:
        raise ConfigurationError(
            f"ctrl ({type(ctrl).__name__}) cannot be pickled to reach the worker processes "
            f"({type(exc).__name__}: {exc}); run the batch serially with n_jobs=1"
        ) from exc
    return _Shipped(uuid.uuid4().hex, payload)


#: Each worker thread's own copies of the controllers it was sent, by token (most recent
#: last; older batches' copies are dropped). A ``Robot`` reuses one ``pin.Data`` and is not
#: thread-safe: threads never share one.
_LOCAL = threading.local()
_KEPT_CONTROLLERS = 2


def _received(shipped: _Shipped) -> Controller:
    """This thread's copy of the shipped controller: unpickled on the thread's first task of
    the batch, then reused (the serial run likewise reuses one controller for every run)."""
    cache: dict[str, Controller] = vars(_LOCAL).setdefault("controllers", {})  # this thread's
    ctrl = cache.pop(shipped.token, None)
    if ctrl is None:
        ctrl = pickle.loads(shipped.payload)
        while len(cache) >= _KEPT_CONTROLLERS:
            cache.pop(next(iter(cache)))
    cache[shipped.token] = ctrl
    return ctrl


#: How often a joblib worker process checks that the process driving the batch still runs [s].
_PARENT_POLL = 0.25
_WATCHED: list[int] = []  # the driver this worker process watches (once a process)


def _end_with_driver(driver: int) -> None:
    """End this process within :data:`_PARENT_POLL` s of ``driver``, its parent, however the
    driver ends (SIGKILL, SIGTERM between two batches, a crash): joblib's loky keeps idle
    worker processes for minutes, long after their driver is gone.

    Only in a process that ``driver`` started itself (not the driver, as with joblib's
    threading backend, nor a Dask worker): a daemon thread, started on the process's first
    task, that polls the parent's pid.
    """
    if _WATCHED or os.getpid() == driver or os.getppid() != driver:
        return
    _WATCHED.append(driver)

    def watch() -> None:
        while os.getppid() == driver:
            time.sleep(_PARENT_POLL)
        os._exit(1)  # the driver is gone: nobody will read this process's results

    threading.Thread(target=watch, name="pidpbc_pin-driver-watch", daemon=True).start()


def _run_shipped(
    shipped: _Shipped,
    common: Keywords,
    jobs: _Chunk,
    keep: bool,
    settling: Keywords,
    driver: int | None = None,
) -> _Rows:
    """:func:`_run_chunk` in a worker, on this thread's copy of the shipped controller; in
    a joblib worker process (``driver``: the pid of the process driving the batch), which
    ends when the driver does."""
    if driver is not None:
        _end_with_driver(driver)
    return _run_chunk(_received(shipped), common, jobs, keep, settling)


# ---------------------------------------------------------------------------- validation
def _vectors(x: ArrayLike, what: str, n: int, names: Sequence[str]) -> np.ndarray:
    """(n,) or (N, n) finite float64 -> (1 or N, n)."""
    try:
        arr = np.array(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{what} must be numbers, shape (N, {n}) or ({n},)") from exc
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != n:
        raise ConfigurationError(
            f"{what} has shape {np.shape(x)}; expected (N, {n}) or ({n},) for coordinates "
            f"{tuple(names)}"
        )
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        i, j = (int(b) for b in bad[0])
        raise ConfigurationError(f"{what}[{i}] has a non-finite entry at {names[j]!r}")
    return arr


def _per_run_list(value: object, what: str) -> list[object]:
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
        raise ConfigurationError(
            f"{what} must be a sequence with one entry per run, got {type(value).__name__}"
        )
    return list(value)


def _batch_size(sizes: Mapping[str, int]) -> int:
    """The common number of runs N of the per-run arguments (1 when none fixes it)."""
    # a single state (q0s or v0s with one row) goes to every run; a per-run list fixes N
    fixed = {k: v for k, v in sizes.items() if k not in ("q0s", "v0s") or v != 1}
    distinct = sorted(set(fixed.values()))
    if len(distinct) > 1:
        given = ", ".join(f"{k} has {v}" for k, v in fixed.items())
        raise ConfigurationError(
            f"the per-run arguments disagree on the number of runs: {given}; give each "
            "either one entry per run or (q0s, v0s only) a single state for every run"
        )
    return distinct[0] if distinct else 1


#: simulate()'s keywords after (ctrl, q0, v0), the deprecated ones included.
_ACCEPTED = {*KEYWORDS, *DEPRECATED}


def _check_keywords(keys: Iterable[str], what: str) -> None:
    for key in keys:
        if key in _RESERVED:
            raise ConfigurationError(
                f"{what} cannot set {key!r}: simulate_many passes ctrl, q0 (from q0s) and v0 "
                "(from v0s) itself"
            )
        if key not in _ACCEPTED:
            raise ConfigurationError(
                f"{what} has {key!r}, which simulate() does not accept; it accepts "
                + ", ".join(sorted(_ACCEPTED))
            )


def _spawn_seeds(seed: int, N: int) -> list[int]:
    """N independent seeds derived from one (NumPy's SeedSequence spawning)."""
    seed = validation.seed(seed, "seeds")
    return [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(N)]


def _is_one_seed(value: object) -> bool:
    """``seeds=`` as one seed for the whole batch (spawned N times), not one per run."""
    return isinstance(value, (int, np.integer, np.random.Generator, np.random.SeedSequence))


@dataclass
class _Plan:
    """The validated batch: N runs, their initial states and per-run keywords."""

    q0s: np.ndarray
    v0s: np.ndarray
    extras: list[Keywords]
    common: Keywords
    settling: Keywords
    keep: bool = False  # keep_trajectories

    @property
    def N(self) -> int:
        return self.q0s.shape[0]


def _plan(
    ctrl: Controller,
    q0s: ArrayLike,
    v0s: ArrayLike | None,
    per_run: Mapping[str, object],
    options: object,
    common: Keywords,
    settling: Mapping[str, object] | None,
) -> _Plan:
    """Validate every argument and broadcast the per-run ones to N runs."""
    robot = getattr(ctrl, "robot", None)
    if robot is None or not hasattr(robot, "n"):
        raise ConfigurationError(
            f"ctrl must be a controller with a .robot (e.g. a pidpbc_pin.PIDPBC), got "
            f"{type(ctrl).__name__}"
        )
    n, names = robot.n, tuple(robot.coordinate_names)
    _check_keywords(common, "the common keywords")
    q = _vectors(q0s, "q0s", n, names)
    v = np.zeros((1, n)) if v0s is None else _vectors(v0s, "v0s", n, names)
    given = {_PER_RUN[arg]: arg for arg, value in per_run.items() if value is not None}
    for key, arg in given.items():
        if key in common or (key in DEPRECATED and field_given(common, key)):
            raise ConfigurationError(f"{key!r} is given both as {arg}= and as a common keyword")
    one_seed = _is_one_seed(per_run.get("seeds"))  # spawned N times once N is known
    lists = {
        arg: _per_run_list(value, arg)
        for arg, value in {**per_run, "options": options}.items()
        if value is not None and not (arg == "seeds" and one_seed)
    }
    sizes = {"q0s": q.shape[0], "v0s": v.shape[0], **{k: len(x) for k, x in lists.items()}}
    N = _batch_size(sizes)
    if N == 0:
        empty = ", ".join(f"{k} has 0" for k, v in sizes.items() if v == 0)
        raise ConfigurationError(
            f"a batch needs at least one run; {empty} entries (give q0s as (N, {n}) with "
            "N >= 1, or one configuration for a single run)"
        )
    if one_seed:  # N independent seeds spawned from it
        lists["seeds"] = list(_spawn_seeds(cast(int, per_run["seeds"]), N))
    extras: list[Keywords] = [{} for _ in range(N)]
    for arg, values in lists.items():
        for i, val in enumerate(values):
            if arg == "options":
                extras[i].update(_run_options(val, i, set(given)))
            elif arg == "plants":
                extras[i][_PER_RUN[arg]] = require_robot(val, f"plants[{i}] must be")
            else:
                extras[i][_PER_RUN[arg]] = val
    for i, keywords in enumerate((common, *extras)):
        # Every seed as the integer it stands for, here and in input order: a Generator is
        # drawn from once per run that names it (whichever worker gets a copy of it), and a
        # bad seed is refused before any run starts.
        if keywords.get("seed") is not None:
            what = f"the seed of run {i - 1}" if i else "seed"
            keywords["seed"] = validation.seed(keywords["seed"], what)
        # plant= the controller's own robot (simulate()'s default) would reach a worker as
        # a copy, not as the robot of its copy of the controller; simulate() takes the plant
        # for the model only when it *is* that robot, so the run would differ in the last
        # bits from the one made in this process: drop it.
        if keywords.get("plant") is robot:
            del keywords["plant"]
    # the states of the N runs: a single state (one row) repeated N times, N rows as they are
    return _Plan(np.resize(q, (N, n)), np.resize(v, (N, n)), extras, common, _settling(settling))


def _run_options(val: object, i: int, given: set[str]) -> Mapping[str, Any]:
    """``options[i]``, checked: simulate() keywords that no per-run argument (``given``:
    the keywords they set) sets too; its deprecated keywords warn."""
    if not isinstance(val, Mapping):
        raise ConfigurationError(
            f"options[{i}] must be a dict of simulate() keywords, got {type(val).__name__}"
        )
    _check_keywords(val, f"options[{i}]")
    clash = {k for k in given if k in val or (k in DEPRECATED and field_given(val, k))}
    if clash:
        raise ConfigurationError(
            f"options[{i}] sets {sorted(clash)}, also given by a per-run argument"
        )
    old = [key for key in val if key in DEPRECATED]
    if old:  # they go into the run's groups (_keywords), checked in its own run
        warn_deprecated(old, stacklevel=4)
    return val


#: The keywords of Trajectory.settling_time, with their defaults.
_SETTLING = {
    k: p.default for k, p in inspect.signature(Trajectory.settling_time).parameters.items()
}
del _SETTLING["self"]


def _settling(settling: Mapping[str, object] | None) -> Keywords:
    """The validated settling keywords (default ``{"band": 0.02}``), a copy."""
    if settling is None:
        return {"band": 0.02}
    if not isinstance(settling, Mapping):
        raise ConfigurationError(
            "settling must be a dict of Trajectory.settling_time keywords, got "
            f"{type(settling).__name__}"
        )
    unknown = set(settling) - set(_SETTLING)
    if unknown:
        raise ConfigurationError(
            f"settling has {sorted(unknown)}; Trajectory.settling_time accepts "
            + ", ".join(sorted(_SETTLING))
        )
    kw = {**_SETTLING, **settling}
    check_settling(kw["band"], kw["absolute"], kw["reference"], "settling ")
    return dict(settling)


#: simulate()'s arguments after (ctrl, q0, v0), with their defaults.
_SIMULATE_DEFAULTS = {
    p.name: p.default
    for p in inspect.signature(simulate).parameters.values()
    if p.name not in _RESERVED and p.default is not inspect.Parameter.empty
}


def _keywords(common: Keywords, extra: Keywords) -> Keywords:
    """One run's simulate() keywords: the common ones, then the run's own. A group given
    per run (``options[i]``) refines the common one field by field (its fields away from
    their defaults replace the common ones); a per-run disturbance (``disturbances=``), or a
    deprecated keyword in ``options[i]``, is set in the run's group (a bad value fails
    that run only)."""
    kw = dict(common)
    for key, value in extra.items():
        group = kw.get(key)
        if key in DEPRECATED:
            kw = set_field(kw, key, value)
        elif key in GROUPS and isinstance(value, GROUPS[key]) and isinstance(group, GROUPS[key]):
            changed = {f: getattr(value, f) for f in DEPRECATED if field_given({key: value}, f)}
            kw[key] = replace(group, **changed)
        else:
            kw[key] = value
    return kw


def _validate_run(ctrl: Controller, plan: _Plan, i: int, extra: Keywords) -> None:
    """simulate()'s own validation of run i's arguments (nothing is integrated)."""
    kw = {**_SIMULATE_DEFAULTS, **_keywords(plan.common, extra)}
    t_final, setpoints = kw.pop("t_final"), kw.pop("setpoints")
    make_options(ctrl, plan.q0s[i], plan.v0s[i], t_final, setpoints, kw)


def _validate_common(ctrl: Controller, plan: _Plan) -> None:
    """Raise, before any run starts, what is wrong for every run.

    The common keywords are validated once by simulate()'s own checks, at the first run's
    initial state. Only when that fails and the runs have keywords of their own (which may
    make the combination valid, e.g. a per-run ``control_period`` with a common
    ``measurement_noise``) is every run checked, and the batch goes ahead if one is valid:
    the others then fail into their own rows.
    """
    try:
        _validate_run(ctrl, plan, 0, {})
    except PidPbcError:
        for i, extra in enumerate(plan.extras if any(plan.extras) else ()):
            with suppress(PidPbcError):
                _validate_run(ctrl, plan, i, extra)
                return  # a valid run: the batch goes ahead, the others fail in their rows
        raise


# ---------------------------------------------------------------------------- backends
#: Where the tasks' rows come from, as they come back (any order).
_Source: TypeAlias = "Generator[_Rows, None, None]"


def _joblib_rows(shipped: _Shipped, plan: _Plan, chunks: list[_Chunk], workers: int) -> _Source:
    """The tasks' rows from joblib's local worker processes, as they come (any order)."""
    from joblib import Parallel, delayed

    # Every task carries the controller's pickle (bytes, a few tens of kB); a worker process
    # unpickles it on its first task only and reuses that copy for the others.
    parallel = Parallel(n_jobs=workers, return_as="generator_unordered")
    me, run = os.getpid(), delayed(_run_shipped)
    results = parallel(run(shipped, plan.common, c, plan.keep, plan.settling, me) for c in chunks)
    try:
        for rows in results:  # noqa: UP028 - `yield from` would close it outside the filter
            yield rows
    finally:
        # Stopped between two results (Ctrl-C, SIGTERM): closing the generator makes joblib
        # kill its worker processes now rather than whenever the generator is collected.
        # (An error inside the generator, a worker's death included, has done so already.)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # joblib's note that some tasks went unused
            results.close()


#: Times a Dask batch sends its controller again after the cluster lost every copy of it.
_RESHIPMENTS = 3


def _dask_rows(shipped: _Shipped, plan: _Plan, chunks: list[_Chunk], client: Client) -> _Source:
    """The tasks' rows from a Dask cluster, as they come (any order); closed early, the
    tasks still pending are cancelled."""
    from dask.distributed import CancelledError, as_completed

    # The controller's pickle goes to every worker once, not with every task; each worker
    # thread unpickles its own copy on its first task. Scattered data is not made again when
    # every worker holding it is lost: the scheduler forgets it and cancels the tasks that
    # need it. Those come back cancelled here, and are sent again with a new copy.
    ship = functools.partial(client.scatter, shipped, broadcast=True, hash=False)

    def submit(remote: Any, chunk: _Chunk) -> Any:
        args = (remote, plan.common, chunk, plan.keep, plan.settling)
        return client.submit(_run_shipped, *args, pure=False)

    remote, shipment = ship(), 0  # the current copy, and how many were sent before it
    pending = {submit(remote, c): (k, shipment) for k, c in enumerate(chunks)}
    # this client's loop, default client or not; a task's future is dropped once its rows
    # are here, so that a result lost with its worker afterwards is not made again
    done = as_completed(list(pending), loop=client.loop)
    try:
        for future in done:
            k, sent_with = pending.pop(future)
            try:
                rows = future.result()
            except CancelledError:
                if sent_with == shipment:  # the first task to find the current copy lost
                    if shipment >= _RESHIPMENTS:
                        raise
                    remote, shipment = ship(), shipment + 1
                again = submit(remote, chunks[k])
                pending[again] = (k, shipment)
                done.add(again)
                continue
            yield rows
    finally:
        client.cancel([*pending, remote])


def _dask_client(backend: object) -> Client:
    """The dask.distributed Client of ``backend="dask"`` (the current one) or a Client."""
    try:
        from dask.distributed import Client, default_client
    except ImportError as exc:
        raise ConfigurationError(
            "backend='dask' or a Dask client needs dask.distributed, which is not installed: "
            "pip install 'pidpbc_pin[dask]'"
        ) from exc
    try:
        client = backend if isinstance(backend, Client) else default_client()
    except ValueError as exc:
        raise ConfigurationError(
            "backend='dask' uses the current dask.distributed Client, and none is running: "
            "start one (client = dask.distributed.Client(...)) or pass backend=client"
        ) from exc
    if client.status in ("closing", "closed"):
        raise ConfigurationError(
            f"the Dask client is {client.status}: start a new one "
            "(client = dask.distributed.Client(...)) for the batch"
        )
    return client


def _backend(backend: object, n_jobs: object, N: int) -> tuple[str, Client | None, int]:
    """(kind, client or None, workers) for ``backend`` and ``n_jobs``."""
    # a Client of dask.distributed: the package is imported only when it is one
    if backend == "dask" or type(backend).__module__.startswith("distributed"):
        client = _dask_client(backend)
        return "dask", client, max(1, sum(client.nthreads().values()))
    if backend not in (None, "joblib"):
        raise ConfigurationError(
            f"backend must be None or 'joblib' (local processes), 'dask' (the current "
            f"dask.distributed Client) or a dask.distributed.Client; got {backend!r}"
        )
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, (int, np.integer)) or n_jobs == 0:
        raise ConfigurationError(
            f"n_jobs must be a nonzero integer (-1: all cores, 1: serial), got {n_jobs!r}"
        )
    all_but = max(1, (os.cpu_count() or 1) + 1 + int(n_jobs))  # n_jobs = -k: all but k - 1
    workers = min(N, int(n_jobs) if n_jobs > 0 else all_but)
    return ("serial", None, 1) if workers == 1 else ("joblib", None, workers)


def _chunk_size(chunk_size: object, N: int, workers: int) -> int:
    """Runs per task: ``chunk_size``, or N / (4 x workers) rounded up, within [1, 64]."""
    if chunk_size is None:
        return min(_MAX_CHUNK, max(1, math.ceil(N / (_TASKS_PER_WORKER * workers))))
    size = validation.integer("chunk_size", chunk_size)
    if size < 1:
        raise ConfigurationError(f"chunk_size must be an integer >= 1, got {chunk_size!r}")
    return size


# ---------------------------------------------------------------------------- entry point
def simulate_many(
    ctrl: Controller,
    q0s: ArrayLike,
    v0s: ArrayLike | None = None,
    *,
    plants: Sequence[Robot] | None = None,
    disturbances: Sequence[Disturbance] | None = None,
    seeds: SeedLike | Sequence[SeedLike] = None,
    options: Sequence[Mapping[str, Any]] | None = None,
    n_jobs: int = -1,
    backend: Backend = None,
    chunk_size: int | None = None,
    keep_trajectories: bool = False,
    progress: bool | None = False,
    settling: Mapping[str, object] | None = None,
    on_error: str = "raise",
    **kwargs: Any,
) -> BatchResult:
    """Run independent closed loops ``simulate(ctrl, q0s[i], v0=v0s[i], **kwargs, ...)``.

    Each run i is the closed loop of :func:`~pidpbc_pin.simulate` (eq. (1) [lagr] with the
    controller's torque) from :math:`(q_0^{(i)}, \\dot q_0^{(i)})`, with the keywords
    ``kwargs`` common to all runs and the run's own variations. The runs are made on joblib's
    local worker processes, or on a Dask cluster, several per task; the table comes back in
    input order, and each row is equal bit for bit to the serial run (``n_jobs=1``).

    **Broadcasting.** ``q0s`` is (N, n), or one configuration (n,) for every run; ``v0s``
    likewise (default zero). ``plants``, ``disturbances``, ``seeds`` and ``options`` have
    one entry per run. Every argument with more than one entry must have the same number N
    (a :class:`~pidpbc_pin.ConfigurationError` names each argument and its size); with
    none of them N = 1. A variation shared by every run is a common keyword instead
    (``plant=robot``, ``physics=Physics(disturbance=...)``, ``t_final=...``).

    Args:
        ctrl: the controller (a :class:`~pidpbc_pin.PIDPBC` or any controller
            :func:`~pidpbc_pin.simulate` accepts); it must pickle (PIDPBC and Robot do) to
            reach worker processes.
        q0s: initial configurations (N, n) or (n,) [m]/[rad], order
            ``ctrl.robot.coordinate_names``.
        v0s: initial velocities (N, n) or (n,) [m/s]/[rad/s]; default zero.
        plants: per-run plants, one :class:`~pidpbc_pin.Robot` per run (``simulate(...,
            plant=)``: the motion of run i comes from ``plants[i]``).
        disturbances: per-run ``Physics(disturbance=)`` values (set in the common
            ``physics=`` group, or its defaults).
        seeds: per-run ``simulate(..., seed=)`` values, or one seed (an int, a
            ``numpy.random.Generator`` or a ``numpy.random.SeedSequence``) from which N
            independent seeds are spawned (``numpy.random.SeedSequence(s).spawn(N)``, s the
            integer it stands for: :func:`~pidpbc_pin.validation.seed`; a Generator is drawn
            from once per call). Every seed, common or per run, is resolved to its integer
            in this process, in input order, before the runs start.
        options: per-run dicts of further ``simulate`` keywords (e.g.
            ``{"feedback": Feedback(z1_0=...)}``, ``{"setpoints": [...]}``), over the common
            ones; a group refines the common one field by field (its fields away from
            their defaults replace the common ones).
        n_jobs: joblib worker processes: -1 all cores, -k all but k - 1, 1 serial in this
            process (no worker). Not used with a Dask backend (the cluster's threads are).
        backend: ``None`` or ``"joblib"``: local processes (joblib's loky); ``"dask"``: the
            current ``dask.distributed`` Client; or a ``dask.distributed.Client``.
        chunk_size: runs per task; default N / (4 x workers) rounded up, at most 64: each
            worker gets at least about 4 tasks (load balanced, progress seen) and the
            per-task cost (scheduling the task, sending its rows back) is shared by many
            runs.
        keep_trajectories: also return every :class:`~pidpbc_pin.Trajectory` (memory grows
            with N x samples); by default workers return only the summary rows.
        progress: a tqdm progress bar counting the runs on stderr: True, False (the
            default), or None (shown when stderr is a terminal and the batch has more than
            one task).
        settling: keywords of :meth:`~pidpbc_pin.Trajectory.settling_time` for the
            settling-time column (default ``{"band": 0.02}``).
        on_error: what a failure of the batch itself does (a worker process that dies, a
            Dask cluster that fails; not a run that raises, which fails its own row):
            ``"raise"`` (default) a :class:`~pidpbc_pin.errors.BatchError` carrying the
            partial result, ``"keep"`` return that partial result. Ctrl-C raises
            :class:`~pidpbc_pin.errors.BatchInterrupted` either way.
        kwargs: ``simulate`` keywords common to all runs (``t_final``, ``setpoints``,
            ``solver=Solver(n_out=..., rtol=...)``...); the keywords deprecated in
            ``simulate`` warn here, once, and are moved into their groups.

    Returns:
        A :class:`BatchResult`, one row per run in input order. A run that raised (a start
        where the control law is singular, a bad per-run option) has status ``"error"``
        and the exception in its message; the batch goes on. With ``on_error="keep"``, after
        a failure of the batch: the partial result, the runs that did not come back with
        status ``"missing"`` (``result.missing``; ``result.q0[result.missing]`` starts them
        again).

    Faults of the batch itself:

    - a worker process that dies (joblib's ``TerminatedWorkerError``: the other workers
      are stopped too), a Dask task that fails or is lost too often, anything else that
      goes wrong outside the runs: :class:`~pidpbc_pin.errors.BatchError` (or the partial
      result, ``on_error="keep"``); the rows that came back before are in ``exc.partial``;
    - Ctrl-C (``KeyboardInterrupt``) on this process: the local workers are stopped, the
      Dask tasks cancelled, and :class:`~pidpbc_pin.errors.BatchInterrupted` carries the
      rows that came back before;
    - SIGTERM on this process (when it has SIGTERM's default action and the batch runs in
      the main thread): the workers are stopped likewise, then the process exits with
      status 143 (``SystemExit``); the default action would end it at once and leave the
      worker processes running;
    - the driver killed outright (SIGKILL, or SIGTERM between two batches): each joblib
      worker process sees its driver gone and ends within a second;
    - a Dask worker lost: the scheduler makes its tasks again elsewhere; if no copy of the
      controller is left on the cluster, the batch sends it again (at most 3 times) with
      the tasks that needed it; the rows are equal bit for bit either way.

    The rows come back a task at a time (``chunk_size`` runs; one at a time serially), so
    a fault loses at most the tasks under way.

    Raises:
        ConfigurationError: shapes, sizes or types of the batch arguments, no runs at all,
            unknown keywords, a bad ``n_jobs``, ``backend``, ``chunk_size``, ``settling``
            or ``on_error``, Dask asked for but not installed or not running, a closed
            Dask client, a common keyword that
            :func:`~pidpbc_pin.simulate` rejects for every run, a controller that cannot be
            pickled for worker processes (all raised before any run starts).
        SimulationError: a common set point that cannot be assigned (before any run).
        BatchError: the batch failed (a :class:`~pidpbc_pin.SimulationError`; see above),
            with ``on_error="raise"``.
        BatchInterrupted: Ctrl-C during the batch (a ``KeyboardInterrupt``).

    Example:
        >>> import numpy as np, pidpbc_pin as pp
        >>> robot = pp.load_model("cart_pendulum_incline")
        >>> ctrl = pp.PIDPBC(robot, pp.SEC_6_2.gains, [0.0, 0.0], cancel_potential=False)
        >>> q0s = [[0.3, -0.6], [0.1, 0.4]]
        >>> runs = pp.simulate_many(ctrl, q0s, t_final=2.0, solver=pp.Solver(n_out=2), n_jobs=1)
        >>> len(runs), runs.counts()
        (2, {'success': 2})
    """
    if not (isinstance(on_error, str) and on_error in ON_ERROR):
        raise ConfigurationError(f"on_error must be 'raise' or 'keep', got {on_error!r}")
    plan = _plan(
        ctrl,
        q0s,
        v0s,
        {"plants": plants, "disturbances": disturbances, "seeds": seeds},
        options,
        resolve(kwargs, stacklevel=2, complete=False),  # old keywords warn here, once
        settling,
    )
    kind, client, workers = _backend(backend, n_jobs, plan.N)
    _validate_common(ctrl, plan)
    size = _chunk_size(chunk_size, plan.N, workers)
    jobs = [(i, plan.q0s[i], plan.v0s[i], plan.extras[i]) for i in range(plan.N)]
    chunks = [jobs[k : k + size] for k in range(0, plan.N, size)]
    shipped = None if kind == "serial" else _ship(ctrl)  # pickled once, before any run
    plan.keep = bool(keep_trajectories)
    rows: list[_Rows] = []  # the tasks' rows, as they come back
    how = {"backend": kind, "workers": workers, "chunk_size": size}

    def table(why: str = "") -> BatchResult:
        return _table(ctrl, plan, rows, why, elapsed=time.perf_counter() - t0, **how)

    if progress is None:  # shown when stderr is a terminal and the batch has more than one task
        progress = len(chunks) > 1 and bool(getattr(sys.stderr, "isatty", lambda: False)())
    shown = validation.flag("progress", progress)  # checked before the batch, not a fault of it
    t0 = time.perf_counter()
    try:
        with _sigterm_exits(), _progress.bar(shown, "simulate_many", plan.N, "run"):
            if shipped is None:  # one run a call, so that Ctrl-C keeps every run done before
                run = functools.partial(_run_chunk, ctrl, plan.common)
                results: _Source = (run([job], plan.keep, plan.settling) for job in jobs)
            elif client is None:
                results = _joblib_rows(shipped, plan, chunks, workers)
            else:
                results = _dask_rows(shipped, plan, chunks, client)
            # whatever stops the batch, `rows` holds every task that came back before; a
            # stop between two results closes the source (joblib kills its workers now,
            # Dask's pending tasks are cancelled)
            with closing(results):
                for part in results:
                    rows.append(part)
                    _progress.advance(len(part.run))
    except KeyboardInterrupt as exc:
        why = "the batch was interrupted (KeyboardInterrupt) before this run came back"
        raise BatchInterrupted(table(why)) from exc
    except Exception as exc:
        first = str(exc).strip().splitlines()
        reason = f"{type(exc).__name__}: {first[0]}" if first else type(exc).__name__
        partial = table(f"the batch stopped before this run came back ({reason})")
        if on_error == "keep":
            return partial
        raise BatchError(partial, reason) from exc
    result = table()
    _log.info(
        "simulate_many: %d runs on %s (%d workers, %d runs a task) in %.2f s: %s",
        plan.N,
        *how.values(),
        result.elapsed,
        result.counts(),
    )
    return result


@contextmanager
def _sigterm_exits() -> Iterator[None]:
    """SIGTERM during the batch raises ``SystemExit(143)`` (128 + SIGTERM) in this thread.

    SIGTERM's default action ends the process at once, and the joblib worker processes it
    leaves behind go on for minutes; raised as an exception, it stops the batch as Ctrl-C
    does (joblib kills its workers, Dask's tasks are cancelled) and the process then exits
    through its usual clean-up. Only while SIGTERM has its default action (a handler of the
    program's own is left alone) and in the main thread (the only one that may set signal
    handlers); the default comes back after the batch.
    """
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
    ):
        yield
        return

    def exit_now(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, exit_now)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _table(
    ctrl: Controller, plan: _Plan, parts: list[_Rows], why: str = "", **how: Any
) -> BatchResult:
    """The batch's table from the tasks' rows, in input order whatever order they came in;
    a run that no part holds is ``"missing"``, with the message ``why``, NaN values, nfev 0
    (``how``: backend, workers, chunk_size, elapsed)."""
    robot, N = ctrl.robot, plan.N
    n, m = robot.n, robot.m
    values = np.full((N, n + m + len(_SCALARS)), np.nan)
    values[:, -1] = 0.0  # not converged
    nfev, status, message = np.zeros(N, dtype=np.int64), [MISSING] * N, [why] * N
    trajs: list[Trajectory | None] = [None] * N
    for p in parts:
        values[p.run], nfev[p.run] = p.values, p.nfev
        for k, i in enumerate(p.run.tolist()):
            status[i], message[i] = p.status[k], p.message[k]
            trajs[i] = t = p.trajectories[k] if p.trajectories else None
            if t is not None and t.controller is None:  # workers send it without: ctrl is it
                t.controller = ctrl
    scalar = {name: values[:, n + m + k].copy() for k, name in enumerate(_SCALARS)}
    scalar["converged"] = scalar["converged"] > 0.5
    return BatchResult(
        status=tuple(status),
        message=tuple(message),
        q0=plan.q0s,
        v0=plan.v0s,
        final_error=values[:, :n].copy(),
        peak_torque=values[:, n : n + m].copy(),
        nfev=nfev,
        **scalar,
        trajectories=tuple(trajs) if plan.keep else None,
        coordinate_names=tuple(robot.coordinate_names),
        actuated_names=tuple(getattr(robot, "actuated_joints", ())),
        robot_name=str(getattr(robot, "name", "")),
        **how,
    )
