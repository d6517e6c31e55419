"""What an install gives: import time, the Numba kernel's first call, one torque's cost.

For each Python interpreter given (default: the one running this script; pass others with
``--python`` to compare, e.g. a venv built with a plain ``pip install pidpbc_pin`` beside the
``make`` one), every figure comes from fresh subprocesses started in an empty directory (so
that the installed package is imported, not a source tree in the working directory):

1. **import time**: ``import pinocchio`` and ``import pidpbc_pin``, each timed inside the
   process around the import statement, median over ``--repeats`` fresh processes (the two
   alternate, so they share the machine's load); their ratio. Aim: <= 2. The whole process
   (interpreter start-up included) is reported too.
2. **Numba's first call**: the first ``ctrl.torque`` of a process (it imports Numba and
   loads or compiles the kernel), with a cold cache (an empty ``NUMBA_CACHE_DIR``) and then
   warm (same directory, next process), plus import + first call in the warm case; and where
   Numba keeps its cache by default for this install (``__pycache__`` of the installed
   package when writable) and whether a second process found it there.
3. **torque / Pinocchio**: one ``ctrl.torque(q, v, z1)`` (eqs. bark, bark0, bfS) over the
   summed cost of ``pin.crba``, ``pin.computeCoriolisMatrix``,
   ``pin.computeGeneralizedGravity`` and ``pin.aba`` at the same state, on the Sec. 6.2
   inclined cart-pendulum with the paper's gains (minimum over repeats of ``timeit``).
   Aim: <= 4.

Usage::

    python benchmarks/bench_import.py [--repeats 9] [--python /path/to/other/venv/bin/python]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence

#: aims: import pidpbc_pin / import pinocchio (1.), torque / Pinocchio calls (3.)
AIM_IMPORT, AIM_TORQUE = 2.0, 4.0

_IMPORT = """
import time
t0 = time.perf_counter()
import {module}
print(time.perf_counter() - t0)
"""

_SETUP = """
import numpy as np
import pidpbc_pin as pp
robot = pp.load_model("cart_pendulum_incline")
gains = pp.SEC_6_2.gains
ctrl = pp.PIDPBC(robot, gains, np.zeros(2))
q, v, z1 = np.array([0.3, -0.6]), np.array([0.1, 0.2]), np.array([0.05])
"""

_FIRST_CALL = """
import json, time
t0 = time.perf_counter()
import numpy as np
import pidpbc_pin as pp
t1 = time.perf_counter()
robot = pp.load_model("cart_pendulum_incline")
gains = pp.SEC_6_2.gains
ctrl = pp.PIDPBC(robot, gains, np.zeros(2))
t2, c2 = time.perf_counter(), time.process_time()
ctrl.torque(np.array([0.3, -0.6]), np.array([0.1, 0.2]), np.array([0.05]))
t3, c3 = time.perf_counter(), time.process_time()
from pidpbc_pin import law
import numba
k = law.torque
print(json.dumps(dict(
    imp=t1 - t0, build=t2 - t1, first=t3 - t2, first_cpu=c3 - c2, path=k.stats.cache_path,
    hits=sum(k.stats.cache_hits.values()), misses=sum(k.stats.cache_misses.values()),
    numba=numba.__version__, package=pp.__file__,
)))
"""

_TORQUE = (
    _SETUP
    + """
import json, timeit
import pinocchio as pin
model, data = robot.model, robot.data
qp = robot.configuration(q)
tau_full = np.zeros(robot.n)
tau_full[robot.s:] = ctrl.torque(q, v, z1)
def best(fn):
    return min(timeit.repeat(fn, number={number}, repeat={repeats})) / {number}
pin_sum = (best(lambda: pin.crba(model, data, qp))
           + best(lambda: pin.computeCoriolisMatrix(model, data, qp, v))
           + best(lambda: pin.computeGeneralizedGravity(model, data, qp))
           + best(lambda: pin.aba(model, data, qp, v, tau_full)))
t_torque = best(lambda: ctrl.torque(q, v, z1))
print(json.dumps(dict(pin=pin_sum, torque=t_torque)))
"""
)


def _run(python: str, code: str, cwd: str, **env: str) -> str:
    environ = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    environ.update(env)
    out = subprocess.run(
        [python, "-c", code], cwd=cwd, env=environ, capture_output=True, text=True, check=False
    )
    if out.returncode != 0:
        raise SystemExit(f"{python} failed:\n{out.stderr}")
    lines = out.stdout.strip().splitlines()
    return lines[-1] if lines else ""


def _wall(python: str, code: str, cwd: str) -> float:
    t0 = time.perf_counter()
    _run(python, code, cwd)
    return time.perf_counter() - t0


def _imports(python: str, repeats: int, cwd: str) -> None:
    inner: dict[str, list[float]] = {"pinocchio": [], "pidpbc_pin": []}
    whole: dict[str, list[float]] = {"pass": [], "pinocchio": [], "pidpbc_pin": []}
    _run(python, "import pidpbc_pin", cwd)  # bytecode and disk caches warm
    for _ in range(repeats):
        whole["pass"].append(_wall(python, "pass", cwd))
        for module in inner:
            t0 = time.perf_counter()
            inner[module].append(float(_run(python, _IMPORT.format(module=module), cwd)))
            whole[module].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in inner.items()}
    wmed = {k: statistics.median(v) for k, v in whole.items()}
    print(f"1. import time, median of {repeats} fresh processes")
    for module in inner:
        print(
            f"   import {module:<11} {med[module] * 1e3:7.1f} ms inside the process, "
            f"{wmed[module] * 1e3:7.1f} ms whole process"
        )
    print(f"   (interpreter start-up alone: {wmed['pass'] * 1e3:.1f} ms)")
    print(
        f"   ratio import pidpbc_pin / import pinocchio = "
        f"{med['pidpbc_pin'] / med['pinocchio']:.2f}   (aim <= {AIM_IMPORT:g}); whole processes "
        f"{wmed['pidpbc_pin'] / wmed['pinocchio']:.2f}"
    )


def _first_call(python: str, cwd: str) -> None:
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
        cold = json.loads(_run(python, _FIRST_CALL, cwd, NUMBA_CACHE_DIR=cache))
        warm = json.loads(_run(python, _FIRST_CALL, cwd, NUMBA_CACHE_DIR=cache))
    _run(python, _FIRST_CALL, cwd)  # fills the default cache if it is empty
    default = json.loads(_run(python, _FIRST_CALL, cwd))
    print(f"2. first torque call (Numba {cold['numba']})")
    print(
        f"   cold cache: {cold['first']:.2f} s, CPU {cold['first_cpu']:.2f} s (Numba import "
        f"+ compile; cache misses {cold['misses']})"
    )
    print(
        f"   warm cache: {warm['first']:.3f} s, CPU {warm['first_cpu']:.3f} s (Numba import "
        f"+ cache load; hits "
        f"{warm['hits']}, misses {warm['misses']}); import + model + controller + first "
        f"call {warm['imp'] + warm['build'] + warm['first']:.3f} s"
    )
    reused = (
        "reused by the next process"
        if default["hits"] and not default["misses"]
        else ("NOT reused by the next process")
    )
    print(
        f"   default cache of this install: {default['path']} ({reused}; first call there "
        f"{default['first']:.3f} s)"
    )


def _torque(python: str, cwd: str, number: int, repeats: int) -> None:
    res = json.loads(_run(python, _TORQUE.format(number=number, repeats=repeats), cwd))
    print("3. one torque against its Pinocchio calls (crba, Coriolis, gravity, aba)")
    print(f"   Pinocchio calls {res['pin'] * 1e6:.2f} us, ctrl.torque {res['torque'] * 1e6:.2f} us")
    print(
        f"   ratio torque / Pinocchio = {res['torque'] / res['pin']:.2f}   (aim <= {AIM_TORQUE:g})"
    )


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--python", action="append", default=[], help="another interpreter to measure (repeatable)"
    )
    ap.add_argument("--repeats", type=int, default=9, help="fresh processes per import")
    # short repeats (about 2 ms) and many of them: on a loaded machine the minimum is then a
    # repeat that no other process interrupted
    ap.add_argument("--number", type=int, default=200, help="calls per timeit repeat")
    ap.add_argument("--timeit-repeats", type=int, default=200, help="timeit repeats (min kept)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-import-") as cwd:
        for python in [sys.executable, *args.python]:
            where = _run(
                python, "import pidpbc_pin, sys; print(sys.prefix, pidpbc_pin.__file__)", cwd
            )
            print(f"== {python}\n   prefix and package: {where}")
            _imports(python, args.repeats, cwd)
            _first_call(python, cwd)
            _torque(python, cwd, args.number, args.timeit_repeats)
            print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
