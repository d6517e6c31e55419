"""Cost of ``simulate_many``: serial vs joblib processes vs a Dask cluster, and 10^4 runs.

A grid of ``--grid`` x ``--grid`` initial configurations (pendulum angle x cart position) of
the inclined cart-pendulum of Romero et al. 2018, Sec. 6.2, with the paper's gains
(k_e = 5, k_a = 50, k_u = -500, K_P = 1, K_I = 2, K_D = 0.1, no cancellation of V_a),
each run ``--t-final`` s long with ``--n-out`` recorded samples (summary rows only), made

1. serially in this process (``n_jobs=1``): the cost of a run, per outcome;
2. on ``--workers`` joblib worker processes (``n_jobs=workers``), default chunking, and with
   one run per task (``chunk_size=1``) to show what the chunking saves;
3. on a ``dask.distributed.LocalCluster`` of ``--workers`` single-threaded worker
   processes on loopback (skipped with a note when dask is not installed).

What the script prints, besides runs per second and the speed-up over serial:

- **start-up** of each parallel backend, on its own: its first small batch on fresh worker
  processes (start the workers, import the package, load Numba's cached kernels, unpickle
  the controller), less what those runs cost serially; for Dask the cluster's start too.
  Wall time, and on idle cores the process tree's CPU time over the cores.
- **per-task overhead**: ``--tasks`` tasks of one very short run each; the CPU time of the
  whole process tree (this process, the worker processes and, for Dask, the scheduler and
  the nannies) beyond the runs' own CPU time, a task.
- **sizes on the wire**: the controller's pickle (sent once a batch, unpickled once a worker
  thread) and a summary row (a task's rows travel as columns).
- **background**: the CPU the idle backend spends a second (a Dask cluster's heartbeats and
  monitors), measured apart: it goes on for the whole batch.
- **10^4 runs projected**: start-up + 10^4 / measured rate (the wall clock of this machine,
  shared with other work), and on idle cores: start-up + 10^4 c / (min(workers, cores) - b),
  c the process tree's CPU time a run beyond the background b. The second is the figure of
  the aim (<= 2 min on 2 cores); the load average and the cores the batch actually got say
  how far the first is from it.

It checks that every backend returned the same table as the serial run, bit for bit.

Usage::

    python benchmarks/bench_batch.py            # 20 x 20 grid, 10 s runs, 2 workers
    python benchmarks/bench_batch.py --quick    # 6 x 6 grid: a minute's check
"""

from __future__ import annotations

import argparse
import os
import pickle
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from _baseline import beside

import pidpbc_pin as pp
from pidpbc_pin import batch

GAINS = pp.SEC_6_2.gains  # the paper's Sec. 6.2 gains
#: the README's gain-check domain of the pendulum [rad], and a cart range [m]
PENDULUM = (-0.35, 0.87)
CART = (-1.0, 1.0)
PROJECTED_RUNS = 10_000
#: a very short run: what a task costs beyond its runs
TINY = {"t_final": 1e-3, "solver": pp.Solver(n_out=2)}


def grid(k: int) -> np.ndarray:
    """(k^2, 2) initial configurations (pendulum, cart) on a k x k grid."""
    th, x = np.meshgrid(np.linspace(*PENDULUM, k), np.linspace(*CART, k), indexing="ij")
    return np.column_stack([th.ravel(), x.ravel()])


def same(a: pp.BatchResult, b: pp.BatchResult) -> bool:
    cols = ("final_error", "error_norm", "settling_time", "peak_torque", "t_end", "nfev")
    return a.status == b.status and all(
        np.array_equal(getattr(a, c), getattr(b, c), equal_nan=True) for c in cols
    )


def tree_cpu() -> float:
    """CPU time [s] of this process and all its descendants so far (psutil), or of this
    process alone when psutil is missing."""
    try:
        import psutil
    except ImportError:  # pragma: no cover - psutil comes with dask
        return time.process_time()
    me = psutil.Process()
    total = sum(me.cpu_times()[:2])
    for child in me.children(recursive=True):
        try:
            total += sum(child.cpu_times()[:2])
        except psutil.Error:
            continue
    return total


def timed(run: Callable[[], pp.BatchResult]) -> tuple[pp.BatchResult, float]:
    """(result, CPU time of the process tree during the call [s])."""
    c0 = tree_cpu()
    res = run()
    return res, tree_cpu() - c0


def background(seconds: float = 2.0) -> float:
    """CPU seconds a second the process tree spends while no batch runs (a Dask cluster's
    heartbeats and monitors; about zero for idle joblib workers)."""
    c0 = tree_cpu()
    time.sleep(seconds)
    return (tree_cpu() - c0) / seconds


def measure(
    label: str,
    run: Callable[..., pp.BatchResult],
    q0s: np.ndarray,
    startup: tuple[float, float],
    reference: pp.BatchResult | None,
    idle_rate: float = 0.0,
) -> dict[str, Any]:
    """One batch. On idle cores, 10^4 runs take T = start-up + 10^4 c / (cores - b): c the
    process tree's CPU time a run without the background b [CPU s/s], which goes on during
    T whatever the machine's load (measured apart, it does not scale with this run's wall
    time on a shared machine)."""
    res, cpu = timed(lambda: run(q0s))
    rate = res.runs_per_second
    per_run = (cpu - idle_rate * res.elapsed) / len(res)
    cores = min(res.workers, os.cpu_count() or 1)
    row = {
        "label": label,
        "result": res,
        "rate": rate,
        "startup": startup,
        "cpu_run": per_run,
        "projected": startup[0] + PROJECTED_RUNS / rate,
        "idle": startup[1] + PROJECTED_RUNS * per_run / (cores - idle_rate),
        "cores": cpu / res.elapsed,
        "same": True if reference is None else same(reference, res),
    }
    print(
        f"  {label:<34} {res.elapsed:7.2f} s  {rate:6.1f} runs/s  chunk {res.chunk_size:3d}  "
        f"CPU/run {1e3 * per_run:5.1f} ms  cores used {row['cores']:.2f}  equal to serial: "
        f"{row['same']}",
        flush=True,
    )
    return row


def startup(
    run: Callable[..., pp.BatchResult], warm: np.ndarray, serial_cost: float, cores: int
) -> tuple[float, float]:
    """Start-up of a fresh backend: its first batch (wall time, and on idle cores the
    process tree's CPU time shared by the cores), less what its runs cost serially [s]."""
    c0, t0 = tree_cpu(), time.perf_counter()
    res = run(warm)
    wall, cpu = time.perf_counter() - t0, tree_cpu() - c0
    first = 1e3 * float(np.max(res.wall_time))
    print(
        f"  start-up: first batch {wall:.2f} s wall, {cpu:.2f} s CPU (its slowest run "
        f"{first:.0f} ms in a worker: imports, Numba's cached kernels; {1e3 * serial_cost:.0f} "
        "ms of runs)"
    )
    return max(0.0, wall - serial_cost), max(0.0, cpu - serial_cost) / cores


def overhead(
    label: str, run: Callable[..., pp.BatchResult], tasks: int, idle_rate: float = 0.0
) -> float:
    """CPU time [s] of the process tree a task beyond its run's own (and the background),
    chunk_size=1."""
    q0s = np.tile([0.2, -0.6], (tasks, 1))
    res, cpu = timed(lambda: run(q0s, chunk_size=1, **TINY))
    extra = (cpu - idle_rate * res.elapsed - float(np.sum(res.cpu_time))) / tasks
    wall = res.elapsed / tasks
    print(
        f"  per-task overhead, {label:<22} {1e3 * extra:6.2f} ms CPU a task "
        f"({tasks} tasks of one {1e3 * float(np.mean(res.cpu_time)):.1f} ms run; "
        f"{1e3 * wall:.2f} ms wall a task)",
        flush=True,
    )
    return extra


def sizes(ctrl: pp.PIDPBC, res: pp.BatchResult) -> None:
    shipped = batch._ship(ctrl)
    jobs = [(i, q, np.zeros(2), {}) for i, q in enumerate(grid(4))]
    rows = batch._run_chunk(
        ctrl, {"t_final": 1.0, "solver": pp.Solver(n_out=2)}, jobs, False, {"band": 0.02}
    )
    per_row = len(pickle.dumps(rows, protocol=pickle.HIGHEST_PROTOCOL)) / len(jobs)
    print(
        f"  on the wire: the controller {len(shipped.payload) / 1024:.1f} kB once a batch "
        f"(unpickled once a worker thread); a summary row {per_row:.0f} B (median message "
        f"{np.median([len(m) for m in res.message]):.0f} characters)"
    )


def serial_costs(ref: pp.BatchResult) -> None:
    cpu = float(np.mean(ref.cpu_time))
    print(
        f"  a run in this process: {1e3 * cpu:.1f} ms CPU, {np.mean(ref.nfev):.0f} "
        f"vector-field evaluations (mean); outcomes {ref.counts()}"
    )
    for status in ref.counts():
        sel = np.array([s == status for s in ref.status])
        print(
            f"    {status}: {sel.sum()} runs, {1e3 * np.mean(ref.cpu_time[sel]):.1f} ms CPU, "
            f"{np.mean(ref.nfev[sel]):.0f} evaluations, t_end {np.mean(ref.t_end[sel]):.3g} s "
            "(mean)"
        )


def summary(rows: list[dict[str, Any]], cores: int) -> None:
    serial = rows[0]["rate"]
    floor = PROJECTED_RUNS * float(np.mean(rows[0]["result"].cpu_time)) / cores
    print(
        f"\nthe runs alone, no backend: 10^4 x {1e3 * floor * cores / PROJECTED_RUNS:.1f} ms "
        f"(serial CPU time a run) / {cores} cores = {floor / 60:.2f} min"
    )
    print(
        f"{'backend':<36} {'runs/s':>7} {'x serial':>9} {'start-up':>15} {'CPU/run':>8} "
        f"{'10^4 runs':>10} {'idle cores':>11}"
    )
    for r in rows:
        beside("batch", f"{r['projected'] / 60:.2f} ({r['label']})")
    for r in rows:
        print(
            f"{r['label']:<36} {r['rate']:7.1f} {r['rate'] / serial:9.2f} "
            f"{r['startup'][0]:5.2f} s ({r['startup'][1]:4.2f}) {1e3 * r['cpu_run']:5.1f} ms "
            f"{r['projected'] / 60:6.2f} min {r['idle'] / 60:7.2f} min"
        )
    print(
        f"(start-up: wall, and in parentheses on idle cores: its CPU time / cores; "
        f"10^4 runs: start-up + 10^4 / measured rate; idle cores: start-up + 10^4 x CPU/run / "
        f"(min(workers, cores) - background), CPU/run being the CPU time of the whole process "
        f"tree a run beyond the background; "
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)"
    )


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--grid", type=int, default=20, help="grid points per axis (default 20)")
    p.add_argument("--t-final", type=float, default=10.0, help="run length [s] (default 10)")
    p.add_argument("--n-out", type=int, default=2, help="recorded samples a run (default 2)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--tasks", type=int, default=64, help="tasks of the overhead measurement")
    p.add_argument("--quick", action="store_true", help="a 6 x 6 grid")
    p.add_argument("--no-dask", action="store_true", help="skip the Dask cluster")
    p.add_argument("--no-unchunked", action="store_true", help="skip chunk_size=1")
    a = p.parse_args(argv)
    k = 6 if a.quick else a.grid
    robot = pp.load_model("cart_pendulum_incline")
    ctrl = pp.PIDPBC(robot, GAINS, np.zeros(2), cancel_potential=False)
    q0s, warm = grid(k), grid(k)[:: max(1, k * k // (2 * a.workers))][: 2 * a.workers]
    common = {"t_final": a.t_final, "solver": pp.Solver(n_out=a.n_out), "progress": False}
    print(
        f"simulate_many on {robot.name}: {len(q0s)} runs ({k} x {k} grid), "
        f"{a.t_final:g} s each, {a.n_out} samples, {a.workers} workers"
    )
    pp.simulate(
        ctrl, q0s[0], t_final=0.1, solver=pp.Solver(n_out=2)
    )  # compiled kernels loaded here too

    rows = [measure("serial (n_jobs=1)", lambda q: run_serial(ctrl, q, common), q0s, (0, 0), None)]
    ref = rows[0]["result"]
    serial_costs(ref)
    sizes(ctrl, ref)
    warm_cost = float(np.sum(pp.simulate_many(ctrl, warm, n_jobs=1, **common).cpu_time))

    def on_joblib(q: np.ndarray, **kw: Any) -> pp.BatchResult:
        return pp.simulate_many(ctrl, q, n_jobs=a.workers, **{**common, **kw})

    print(f"joblib, {a.workers} processes")
    cores = min(a.workers, os.cpu_count() or 1)
    start = startup(on_joblib, warm, warm_cost, cores)
    idle = background()
    print(f"  the idle worker processes: {idle:.3f} CPU s a second")
    overhead("joblib", on_joblib, a.tasks, idle)
    rows.append(measure(f"joblib, {a.workers} processes", on_joblib, q0s, start, ref, idle))
    if not a.no_unchunked:
        rows.append(
            measure(
                f"joblib, {a.workers} processes, 1 run/task",
                lambda q: on_joblib(q, chunk_size=1),
                q0s,
                start,
                ref,
                idle,
            )
        )
    shutdown_joblib()
    if not a.no_dask:
        rows += dask_rows(ctrl, q0s, warm, warm_cost, ref, a, common)
    summary(rows, min(a.workers, os.cpu_count() or 1))
    ok = all(r["same"] for r in rows)
    print("every backend equal to serial bit for bit:", ok)
    return 0 if ok else 1


def run_serial(ctrl: pp.PIDPBC, q: np.ndarray, common: dict[str, Any]) -> pp.BatchResult:
    return pp.simulate_many(ctrl, q, n_jobs=1, **common)


def shutdown_joblib() -> None:
    """Stop joblib's worker processes, so that they do not count in the Dask figures."""
    from joblib.externals.loky import get_reusable_executor

    get_reusable_executor().shutdown(wait=True)


def dask_rows(ctrl, q0s, warm, warm_cost, ref, a, common) -> list[dict[str, Any]]:
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        print("  dask: not installed (pip install 'pidpbc_pin[dask]'), skipped")
        return []
    print(f"dask LocalCluster, {a.workers} workers")
    t0, c0 = time.perf_counter(), tree_cpu()
    with (
        LocalCluster(
            n_workers=a.workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
        Client(cluster) as client,
    ):
        boot, boot_cpu = time.perf_counter() - t0, tree_cpu() - c0
        cores = min(a.workers, os.cpu_count() or 1)
        print(f"  cluster start {boot:.2f} s wall, {boot_cpu:.2f} s CPU (counted in the start-up)")

        def on_dask(q: np.ndarray, **kw: Any) -> pp.BatchResult:
            return pp.simulate_many(ctrl, q, backend=client, **{**common, **kw})

        first = startup(on_dask, warm, warm_cost, cores)
        start = (boot + first[0], boot_cpu / cores + first[1])
        idle = background()
        print(f"  the idle cluster (scheduler, nannies, workers): {idle:.3f} CPU s a second")
        overhead("dask", on_dask, a.tasks, idle)
        row = measure(f"dask LocalCluster, {a.workers} workers", on_dask, q0s, start, ref, idle)
    return [row]


if __name__ == "__main__":
    raise SystemExit(main())
