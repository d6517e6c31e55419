"""Throughput of ``simulate_many``: serial vs joblib processes vs a Dask cluster.

A grid of ``--grid`` x ``--grid`` initial configurations (pendulum angle x cart position) of
the inclined cart-pendulum of Romero et al. 2018, Sec. 6.2, with the paper's gains
(k_e = 5, k_a = 50, k_u = -500, K_P = 1, K_I = 2, K_D = 0.1, no cancellation of V_a),
each run ``--t-final`` s long with ``--n-out`` recorded samples (summary rows only), made

1. serially in this process (``n_jobs=1``);
2. on ``--workers`` joblib worker processes (``n_jobs=workers``), default chunking, and with
   one run per task (``chunk_size=1``) to show what the chunking saves;
3. on a ``dask.distributed.LocalCluster`` of ``--workers`` single-threaded worker
   processes on loopback (skipped with a note when dask is not installed).

Each parallel backend is warmed up first with a small batch (it starts the worker
processes, imports the package and loads the compiled kernels in each); that start-up is
reported on its own. The script prints runs per second, the speed-up over serial, and the
projected wall time of 10^4 runs (start-up + 10^4 / rate). On a machine shared with other
work the wall-clock rates say more about the other work than about the batch, so it also
prints the load average, the cores the batch actually got (CPU seconds over wall seconds)
and the projection on idle cores: start-up + 10^4 x (CPU time of a run in its worker /
workers + the caller's CPU time per run: pickling, scheduling, the Dask scheduler). It
checks that every backend returned the same table as the serial run, bit for bit.

Usage::

    python benchmarks/bench_batch.py            # 20 x 20 grid, 10 s runs, 2 workers
    python benchmarks/bench_batch.py --quick    # 6 x 6 grid: a minute's check
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable, Sequence

import numpy as np

import pidpbc_pin as pp

GAINS = pp.Gains(ke=5.0, ka=50.0, ku=-500.0, KP=1.0, KI=2.0, KD=0.1)
#: the README's gain-check domain of the pendulum [rad], and a cart range [m]
PENDULUM = (-0.35, 0.87)
CART = (-1.0, 1.0)
PROJECTED_RUNS = 10_000


def grid(k: int) -> np.ndarray:
    """(k^2, 2) initial configurations (pendulum, cart) on a k x k grid."""
    th, x = np.meshgrid(np.linspace(*PENDULUM, k), np.linspace(*CART, k), indexing="ij")
    return np.column_stack([th.ravel(), x.ravel()])


def same(a: pp.BatchResult, b: pp.BatchResult) -> bool:
    cols = ("final_error", "error_norm", "settling_time", "peak_torque", "t_end", "nfev")
    return a.status == b.status and all(
        np.array_equal(getattr(a, c), getattr(b, c), equal_nan=True) for c in cols
    )


def measure(
    label: str,
    run: Callable[..., pp.BatchResult],
    q0s: np.ndarray,
    warm: np.ndarray | None,
    reference: pp.BatchResult | None,
) -> dict:
    start = 0.0
    if warm is not None:
        t0 = time.perf_counter()
        run(warm)
        start = time.perf_counter() - t0
    cpu0 = time.process_time()
    res = run(q0s)
    parent_cpu = time.process_time() - cpu0
    rate = res.runs_per_second
    worker_cpu = float(np.sum(res.cpu_time)) if res.backend != "serial" else 0.0
    # on idle cores: the workers share the runs' CPU time, the parent adds its own
    idle = (worker_cpu / res.workers + parent_cpu) / len(res)
    row = {
        "label": label,
        "result": res,
        "rate": rate,
        "startup": start,
        "projected": start + PROJECTED_RUNS / rate,
        "idle": start + PROJECTED_RUNS * idle,
        "cores": (worker_cpu + parent_cpu) / res.elapsed,
        "same": True if reference is None else same(reference, res),
    }
    print(
        f"  {label:<34} {res.elapsed:8.2f} s  {rate:8.1f} runs/s  start-up {start:5.2f} s  "
        f"chunk {res.chunk_size:3d}  cores used {row['cores']:.2f}  equal to serial: "
        f"{row['same']}",
        flush=True,
    )
    return row


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--grid", type=int, default=20, help="grid points per axis (default 20)")
    p.add_argument("--t-final", type=float, default=10.0, help="run length [s] (default 10)")
    p.add_argument("--n-out", type=int, default=2, help="recorded samples a run (default 2)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--quick", action="store_true", help="a 6 x 6 grid")
    p.add_argument("--no-dask", action="store_true", help="skip the Dask cluster")
    p.add_argument("--no-unchunked", action="store_true", help="skip chunk_size=1")
    a = p.parse_args(argv)
    k = 6 if a.quick else a.grid
    robot = pp.load_model("cart_pendulum_incline")
    ctrl = pp.PIDPBC(robot, GAINS, np.zeros(2), cancel_potential=False)
    q0s, warm = grid(k), grid(2)
    common = {"t_final": a.t_final, "n_out": a.n_out, "progress": False}
    print(
        f"simulate_many on {robot.name}: {len(q0s)} runs ({k} x {k} grid), "
        f"{a.t_final:g} s each, {a.n_out} samples, {a.workers} workers"
    )
    pp.simulate(ctrl, q0s[0], t_final=0.1, n_out=2)  # compiled kernels loaded here too

    rows = [
        measure(
            "serial (n_jobs=1)",
            lambda q: pp.simulate_many(ctrl, q, n_jobs=1, **common),
            q0s,
            None,
            None,
        )
    ]
    ref = rows[0]["result"]
    rows.append(
        measure(
            f"joblib, {a.workers} processes",
            lambda q: pp.simulate_many(ctrl, q, n_jobs=a.workers, **common),
            q0s,
            warm,
            ref,
        )
    )
    if not a.no_unchunked:
        rows.append(
            measure(
                f"joblib, {a.workers} processes, 1 run/task",
                lambda q: pp.simulate_many(ctrl, q, n_jobs=a.workers, chunk_size=1, **common),
                q0s,
                warm,
                ref,
            )
        )
    if not a.no_dask:
        rows += dask_rows(ctrl, q0s, warm, ref, a.workers, common)

    serial = rows[0]["rate"]
    cpu = float(np.mean(ref.cpu_time))
    print(
        f"\noutcomes: {ref.counts()}; a serial run: {1e3 * np.mean(ref.wall_time):.1f} ms "
        f"wall, {1e3 * cpu:.1f} ms CPU, {np.mean(ref.nfev):.0f} vector-field evaluations "
        f"(mean); load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    )
    for status in ref.counts():
        sel = np.array([s == status for s in ref.status])
        print(
            f"  {status}: {sel.sum()} runs, {1e3 * np.mean(ref.cpu_time[sel]):.1f} ms CPU, "
            f"{np.mean(ref.nfev[sel]):.0f} evaluations, t_end {np.mean(ref.t_end[sel]):.3g} s "
            "(mean)"
        )
    print(
        f"{'backend':<36} {'runs/s':>8} {'x serial':>9} {'10^4 runs':>11} "
        f"{'idle cores':>12} {'CPU/run':>9}"
    )
    for r in rows:
        res = r["result"]
        print(
            f"{r['label']:<36} {r['rate']:8.1f} {r['rate'] / serial:9.2f} "
            f"{r['projected'] / 60:7.2f} min {r['idle'] / 60:8.2f} min "
            f"{1e3 * np.mean(res.cpu_time):6.1f} ms"
        )
    print(
        "(10^4 runs: start-up + 10^4 / measured rate; idle cores: start-up + 10^4 x (CPU "
        "time of a run in its worker / workers + the caller's CPU time per run), the wall "
        "time on cores no other work shares)"
    )
    ok = all(r["same"] for r in rows)
    print("every backend equal to serial bit for bit:", ok)
    return 0 if ok else 1


def dask_rows(ctrl, q0s, warm, ref, workers, common) -> list[dict]:
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        print("  dask: not installed (pip install 'pidpbc_pin[dask]'), skipped")
        return []
    t0 = time.perf_counter()
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
        Client(cluster) as client,
    ):
        boot = time.perf_counter() - t0
        row = measure(
            f"dask LocalCluster, {workers} workers",
            lambda q: pp.simulate_many(ctrl, q, backend=client, **common),
            q0s,
            warm,
            ref,
        )
    row["startup"] += boot
    row["projected"] += boot
    print(f"  (cluster start {boot:.2f} s, counted in its start-up)")
    return [row]


if __name__ == "__main__":
    raise SystemExit(main())
