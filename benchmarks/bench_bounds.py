"""What huge inputs cost: a 1 GiB sparse mesh, an 8 GiB zip bomb, the page of a 10^4 s run.

Each case runs in a fresh subprocess (so its peak resident size is its own) and reports wall
time and peak RSS:

1. ``robot.visual_model`` of a URDF whose mesh is a 1 GiB sparse STL (refused by ``stat``
   before it is opened, :data:`pidpbc_pin._meshes.MAX_MESH_BYTES`). Aim: < 0.1 s.
2. ``Trajectory.load_npz`` of an 8.5 MB archive inflating to 8 GiB (refused from the zip
   directory, :data:`pidpbc_pin._files.MAX_NPZ_BYTES`). Aim: < 0.1 s, RSS growth < 50 MB.
3. ``save_html`` of a 10^4 s run sampled at 50 Hz (the frame budget
   :data:`pidpbc_pin.viz.meshcat.MAX_FRAMES`): the page's size and the call's time.
   Aim: page < 10 MB.

The inputs are built by the helpers of ``tests/test_bounds.py`` and ``tests/test_sandbox.py``.

Usage::

    python benchmarks/bench_bounds.py
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: aims: sparse mesh and bomb refusal [s], bomb RSS growth [MB], page size [MB]
AIM_REFUSAL, AIM_GROWTH, AIM_PAGE = 0.1, 50.0, 10.0

_CASE = """
import json, resource, sys, time, warnings
from pathlib import Path
sys.path.insert(0, sys.argv[2])
import pidpbc_pin as pp
from test_bounds import _synthetic, zip_bomb
from test_sandbox import urdf
from pidpbc_pin.viz import meshcat as vm
warnings.simplefilter("ignore")
folder, case = Path(sys.argv[1]), sys.argv[3]
def rss():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
out = {}
if case == "mesh":
    (folder / "meshes").mkdir()
    with open(folder / "meshes" / "huge.stl", "wb") as f:
        f.truncate(2**30)
    (folder / "r.urdf").write_text(urdf({"huge": "meshes/huge.stl"}), encoding="utf-8")
    robot = pp.Robot.from_urdf(folder / "r.urdf", actuated=["slide"])
    before, t0 = rss(), time.perf_counter()
    robot.visual_model
elif case == "bomb":
    zip_bomb(folder / "bomb.npz")
    before, t0 = rss(), time.perf_counter()
    try:
        pp.Trajectory.load_npz(folder / "bomb.npz")
    except pp.TrajectoryFileError:
        pass
else:
    robot = pp.load_model("cart_pendulum_incline")
    traj = _synthetic(10000.0)
    vm.static_html(robot)  # imports and the viewer's code first
    before, t0 = rss(), time.perf_counter()
    vm.save_html(traj, folder / "long.html", robot=robot)
    out["page_mb"] = (folder / "long.html").stat().st_size / 1e6
out.update(seconds=time.perf_counter() - t0, rss_mb=rss(), growth_mb=rss() - before)
print(json.dumps(out))
"""


def run(case: str) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as folder:
        proc = subprocess.run(
            [sys.executable, "-c", _CASE, folder, str(ROOT / "tests"), case],
            capture_output=True,
            text=True,
            check=True,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    mesh, bomb, page = run("mesh"), run("bomb"), run("page")
    refusal, growth = f"{AIM_REFUSAL * 1e3:.0f} ms", f"{AIM_GROWTH:.0f} MB"
    print(
        f"1 GiB sparse STL refused in {mesh['seconds'] * 1e3:.1f} ms, peak RSS "
        f"{mesh['rss_mb']:.0f} MB (aim < {refusal})"
    )
    print(
        f"8 GiB zip bomb refused in {bomb['seconds'] * 1e3:.1f} ms, RSS growth "
        f"{bomb['growth_mb']:.1f} MB (aim < {refusal}, < {growth})"
    )
    print(
        f"page of a 10^4 s run: {page['page_mb']:.2f} MB in {page['seconds']:.2f} s, peak RSS "
        f"{page['rss_mb']:.0f} MB (aim < {AIM_PAGE:.0f} MB)"
    )


if __name__ == "__main__":
    main()
