"""Bounded inputs and outputs: small files cannot cost unbounded memory or time.

- ``Trajectory.load_npz`` checks what an archive declares (zip directory, ``.npy`` headers)
  before allocating: a real zip bomb (8 MB inflating to 8 GiB of zeros) and a header
  claiming 10^12 samples are refused with :class:`~pidpbc_pin.errors.TrajectoryFileError`;
- ``save_html`` holds at most ``max_frames`` keyframes whatever the run's length, says so
  in the page, and a Ctrl-C while it writes ends the process at once with no file left;
- the fault cases of this file and of ``test_sandbox.py`` (a 1 GiB sparse STL) run in a
  subprocess under an address-space limit, so a regression allocates into an error
  instead of swapping.
"""

from __future__ import annotations

import io
import os
import re
import signal
import struct
import subprocess
import sys
import textwrap
import time
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest
from numpy.lib import format as npy_format

import pidpbc_pin as pp
from pidpbc_pin import _files
from pidpbc_pin.errors import ConfigurationError, FrameBudgetWarning, TrajectoryFileError

try:
    import resource
except ImportError:  # pragma: no cover - Windows
    resource = None  # type: ignore[assignment]

ROOT = Path(__file__).resolve().parents[1]
MiB = 2**20


# ---------------------------------------------------------------------------- archives
def _synthetic(duration: float, rate: float = 50.0) -> pp.Trajectory:
    """A smooth motion of the inclined cart-pendulum's two coordinates (no simulation)."""
    t = np.linspace(0.0, duration, int(duration * rate) + 1)
    q = np.stack([0.3 * np.sin(t), 0.5 * np.cos(0.7 * t)], axis=1)
    z = np.zeros((len(t), 1))
    return pp.Trajectory(
        t=t, q=q, v=q, qdd=q, tau=z, u=None, z1=None, z2=None, y_d=None, K=None, det_K=None,
        H_d=None, U=None, q_star=np.zeros_like(q), coordinate_names=("cart", "pole"),
        robot_name="cart_pendulum_incline",
    )  # fmt: skip


def _npy_header(shape: tuple[int, ...], dtype: str = "<f8") -> bytes:
    buf = io.BytesIO()
    npy_format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buf.getvalue()


def _zip64(path: Path, members: list[tuple[str, bytes, int, int]]) -> None:
    """A zip of already-deflated members ``(name, raw deflate data, inflated size, crc)``,
    written by hand with ZIP64 sizes (inflated sizes beyond 4 GiB)."""
    out = bytearray()
    central = bytearray()
    for name, data, size, crc in members:
        offset = len(out)
        extra = struct.pack("<HHQQ", 1, 16, size, len(data))
        local = struct.pack(
            "<IHHHHHIIIHH", 0x04034B50, 45, 0, 8, 0, 0x21, crc, 0xFFFFFFFF, 0xFFFFFFFF,
            len(name), len(extra),
        )  # fmt: skip
        out += local + name.encode() + extra + data
        central += struct.pack(
            "<IHHHHHHIIIHHHHHII", 0x02014B50, 45, 45, 0, 8, 0, 0x21, crc, 0xFFFFFFFF,
            0xFFFFFFFF, len(name), len(extra), 0, 0, 0, 0, offset,
        ) + name.encode() + extra  # fmt: skip
    start = len(out)
    out += central
    out += struct.pack(
        "<IHHHHIIH", 0x06054B50, 0, 0, len(members), len(members), len(central), start, 0
    )
    path.write_bytes(bytes(out))


def zip_bomb(path: Path, gib: int = 8) -> int:
    """A trajectory ``.npz`` whose member ``t.npy`` is a real deflate stream of a header and
    ``gib`` GiB of zeros (an array of 2^27 * gib float64), about 1 KB per MiB: 8 MB on
    disk for 8 GiB; the other members are those of a real 51-sample run. The stream
    repeats one full-flushed block of 1 MiB of zeros (each block stands alone), so it is
    made in milliseconds. Returns the inflated size of ``t.npy``."""
    header = _npy_header((gib * 2**27,))
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    head = c.compress(header) + c.flush(zlib.Z_FULL_FLUSH)
    zeros = bytes(MiB)
    block = c.compress(zeros) + c.flush(zlib.Z_FULL_FLUSH)
    assert block == c.compress(zeros) + c.flush(zlib.Z_FULL_FLUSH)  # blocks stand alone
    data = head + block * (gib * 1024) + c.flush(zlib.Z_FINISH)
    size = len(header) + gib * 2**30
    crc = zlib.crc32(header)  # the CRC of the whole is only checked at the end of a read
    members = [("t.npy", data, size, crc)]
    _synthetic(1.0).save_npz(path)
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files if k != "t"}
    for name, arr in arrays.items():
        good = io.BytesIO()
        np.save(good, arr)
        raw = good.getvalue()
        d = zlib.compressobj(6, zlib.DEFLATED, -15)
        members.append((name + ".npy", d.compress(raw) + d.flush(), len(raw), zlib.crc32(raw)))
    _zip64(path, members)
    return size


def test_the_zip_bomb_is_real(tmp_path):
    """The archive opens as a zip and inflates to a header and zeros, as declared."""
    path = tmp_path / "bomb.npz"
    size = zip_bomb(path)
    assert path.stat().st_size < 10 * MiB
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("t.npy")
        assert info.file_size == size > 8 * 2**30
        assert set(_files_required()) <= {n[:-4] for n in z.namelist()}
        with z.open(info) as member:
            version = npy_format.read_magic(member)
            shape, _, dtype = npy_format.read_array_header_1_0(member)
            assert version == (1, 0) and shape == (2**30,) and dtype == np.float64
            assert member.read(3 * MiB) == bytes(3 * MiB)


def _files_required() -> tuple[str, ...]:
    from pidpbc_pin.simulation import trajectory

    return trajectory._NPZ_REQUIRED


def test_a_zip_bomb_is_refused_before_inflating(tmp_path):
    """1 GiB here (what a regression would allocate in this process); the 8 GiB bomb runs
    under the memory limit below."""
    path = tmp_path / "bomb.npz"
    size = zip_bomb(path, gib=1)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss if resource else 0
    message = rf"inflate to {size} bytes or more, more than max_bytes = {_files.MAX_NPZ_BYTES}"
    with pytest.raises(TrajectoryFileError, match=message + r" \(a zip bomb") as info:
        pp.Trajectory.load_npz(path)
    assert info.value.path == str(path)
    if resource:  # kilobytes on Linux: the peak did not grow by the array's gigabyte
        grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
        assert grown < 2**17, f"peak resident size grew by {grown} kB"


def test_a_header_claiming_more_samples_than_it_holds_is_refused(tmp_path):
    traj = _synthetic(1.0)
    good = tmp_path / "good.npz"
    traj.save_npz(good)
    with np.load(good) as f:
        members = {k: f[k] for k in f.files}
    bad = tmp_path / "liar.npz"
    with zipfile.ZipFile(bad, "w", zipfile.ZIP_DEFLATED) as z:
        for name, arr in members.items():
            buf = io.BytesIO()
            np.save(buf, arr)
            data = buf.getvalue()
            if name == "q":  # claims 10^12 samples, holds 51
                header_len = len(data) - arr.nbytes
                data = _npy_header((10**12, 2)) + data[header_len:]
            z.writestr(name + ".npy", data)
    with pytest.raises(TrajectoryFileError, match=r"member 'q.npy' declares shape "
                       r"\(1000000000000, 2\) of float64 \(16000000000000 bytes\) but holds "
                       r"816 bytes"):  # fmt: skip
        pp.Trajectory.load_npz(bad)
    assert pp.Trajectory.load_npz(good).q.shape == (51, 2)


def test_max_bytes_is_a_keyword_and_memory_errors_are_named(tmp_path, monkeypatch):
    traj = _synthetic(10.0)
    path = tmp_path / "run.npz"
    traj.save_npz(path)
    total = _files.check_npz_sizes(str(path), 2**40, lambda r: TrajectoryFileError("x", r))
    assert pp.Trajectory.load_npz(path, max_bytes=total).t.shape == traj.t.shape
    with pytest.raises(TrajectoryFileError, match=rf"more than max_bytes = {total - 1}"):
        pp.Trajectory.load_npz(path, max_bytes=total - 1)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ConfigurationError, match="max_bytes"):
            pp.Trajectory.load_npz(path, max_bytes=bad)  # type: ignore[arg-type]

    def no_memory(self, key):  # noqa: ANN001, ARG001 - the NpzFile.__getitem__ signature
        raise MemoryError("Unable to allocate 8.00 GiB")

    monkeypatch.setattr(np.lib.npyio.NpzFile, "__getitem__", no_memory)
    with pytest.raises(TrajectoryFileError, match=r"not enough memory to load it \(Unable"):
        pp.Trajectory.load_npz(path)


def test_too_many_members_and_odd_compression_are_refused(tmp_path):
    path = tmp_path / "many.npz"
    np.savez(path, **{f"a{k}": np.zeros(1) for k in range(_files.MAX_NPZ_MEMBERS + 1)})
    with pytest.raises(TrajectoryFileError, match=r"257 members, more than the 256"):
        pp.Trajectory.load_npz(path)
    path = tmp_path / "bz2.npz"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_BZIP2) as z:
        z.writestr("t.npy", b"x")
    with pytest.raises(TrajectoryFileError, match=r"member 't.npy': compression 12"):
        pp.Trajectory.load_npz(path)


# ---------------------------------------------------------------------------- HTML
@pytest.fixture(scope="module")
def incline() -> pp.Robot:
    return pp.load_model("cart_pendulum_incline")


def test_a_long_run_plays_faster_within_the_frame_budget(incline):
    pytest.importorskip("meshcat")
    from pidpbc_pin.viz import meshcat as vm

    short = vm.static_html(_synthetic(20.0), robot=incline, fps=10, max_frames=1001)
    with pytest.warns(FrameBudgetWarning, match=r"played at 10x real time \(asked: 1x\): 1000 s"):
        long = vm.static_html(_synthetic(1000.0), robot=incline, fps=10, max_frames=1001)
    assert "played at" not in short
    assert '<div id="pidpbc-note">played at 10x real time' in long
    assert "(played at 10x real time)</title>" in long
    with pytest.warns(FrameBudgetWarning):
        longer = vm.static_html(_synthetic(10000.0), robot=incline, fps=10, max_frames=1001)
    assert abs(len(longer) - len(long)) < 0.01 * len(long), "the page grew with the run"
    geoms = incline.visual_model.ngeoms
    keyframes = len(long) - len(vm.static_html(incline))
    assert keyframes < 1001 * geoms * vm.BYTES_PER_KEY, keyframes / (1001 * geoms)
    for bad in (1, 0, 2.5, True):
        with pytest.raises(ConfigurationError, match="max_frames"):
            vm.static_html(_synthetic(1.0), robot=incline, max_frames=bad)  # type: ignore[arg-type]


def test_the_frames_of_a_fast_page_are_the_motion_at_that_rate(incline):
    pytest.importorskip("meshcat")
    from pidpbc_pin.viz import meshcat as vm

    traj = _synthetic(100.0)
    with pytest.warns(FrameBudgetWarning):
        t_b, q_b, rate, _ = vm._frame_budget(incline, traj, None, None, 30.0, 1.0, 301)
    assert rate == pytest.approx(10.0) and len(t_b) == 301
    t_ref, q_ref, _ = vm._samples(incline, traj, None, None, 30.0, rate)
    np.testing.assert_array_equal(t_b, t_ref)
    np.testing.assert_allclose(t_b[[0, -1]], [0.0, 100.0], atol=1e-9)
    np.testing.assert_allclose(q_b[:, 0], 0.3 * np.sin(t_b), atol=1e-3)


_INTERRUPTED_WRITER = textwrap.dedent(
    """
    import sys, time, warnings
    import numpy as np
    import pidpbc_pin as pp
    from pidpbc_pin import _files
    from pidpbc_pin.viz import meshcat as vm
    sys.path.insert(0, sys.argv[3])
    from test_bounds import _synthetic
    warnings.simplefilter("ignore")
    robot = pp.load_model("cart_pendulum_incline")
    traj = _synthetic(10000.0)
    if sys.argv[2] == "write":  # a slow disk: the page is written in small slices
        vm.WRITE_CHUNK = 1 << 16
        real = _files.atomic_write
        class Slow:
            def __init__(self, f): self.f = f
            def write(self, s): time.sleep(0.05); return self.f.write(s)
        import contextlib
        @contextlib.contextmanager
        def slow(*a, **k):
            with real(*a, **k) as f:
                yield Slow(f)
        _files.atomic_write = vm.atomic_write = slow  # the viewer's own name for it too
        frames = vm.MAX_FRAMES
    else:  # building a page of 300 000 frames (the budget lifted)
        frames = 10**6
    vm.static_html(robot)  # imports and the viewer's code, before the clock starts
    print("start", flush=True)
    try:
        vm.save_html(traj, sys.argv[1], robot=robot, max_frames=frames)
    except KeyboardInterrupt:  # the temporary is gone by now: the work ended here
        print(f"caught at cpu {time.process_time()!r}", file=sys.stderr, flush=True)
        raise
    print("finished", flush=True)
    """
)


#: CPU time the writer may spend between SIGINT and the end of its work [s]: the chunks are
#: sized so Ctrl-C is seen within a second (measured on the process's own CPU clock, so a
#: busy machine that hands it less than a core does not stretch the measure)
SIGINT_CPU_BUDGET = 1.0
#: wall-clock bound where no CPU clock of another process can be read [s]
SIGINT_WALL_BUDGET = 2.0
_CAUGHT = re.compile(r"caught at cpu ([0-9.e+-]+)")


def _cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of process ``pid`` so far [s] (Linux /proc), else None."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) "
    utime, stime = int(fields[11]), int(fields[12])
    return (utime + stime) / os.sysconf("SC_CLK_TCK")


@pytest.mark.skipif(os.name != "posix", reason="SIGINT to a subprocess")
@pytest.mark.parametrize("phase", ["build", "write"])
def test_ctrl_c_while_save_html_works_ends_it_at_once_leaving_nothing(tmp_path, phase):
    pytest.importorskip("meshcat")
    target = tmp_path / "anim.html"
    proc = subprocess.Popen(
        [sys.executable, "-c", _INTERRUPTED_WRITER, str(target), phase, str(ROOT / "tests")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "start", proc.stderr.read()  # type: ignore[union-attr]
        if phase == "write":  # wait for the temporary: the page is being written
            end = time.monotonic() + 60.0
            while not any(tmp_path.iterdir()) and time.monotonic() < end:
                time.sleep(0.01)
            assert any(tmp_path.iterdir()), "the page was never written"
            time.sleep(0.2)
        else:
            time.sleep(1.0)
        cpu_sent = _cpu_seconds(proc.pid)
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=30)
        waited = time.monotonic() - sent
    finally:
        proc.kill()
    assert "KeyboardInterrupt" in stderr, stderr[-2000:]
    assert proc.returncode in (130, -signal.SIGINT), proc.returncode
    caught = _CAUGHT.search(stderr)
    assert caught, stderr[-2000:]
    if cpu_sent is not None:
        spent = float(caught.group(1)) - cpu_sent
        assert spent < SIGINT_CPU_BUDGET, f"worked {spent:.2f} s of CPU after SIGINT"
    else:
        assert waited < SIGINT_WALL_BUDGET, f"exited {waited:.2f} s after SIGINT"
    assert list(tmp_path.iterdir()) == [], "a partial page or a temporary was left"


# ---------------------------------------------------------------------------- memory limit
_UNDER_A_LIMIT = textwrap.dedent(
    """
    import os, resource, sys, warnings
    limit = int(sys.argv[2])
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    sys.path.insert(0, sys.argv[3])
    import numpy as np
    import pidpbc_pin as pp
    from pidpbc_pin.viz import meshcat as vm
    from test_bounds import _synthetic, zip_bomb
    from test_sandbox import urdf
    from pathlib import Path
    warnings.simplefilter("ignore")
    folder = Path(sys.argv[1])
    try:  # the allocation a regression would make fails under the limit
        np.zeros(limit // 8 + 1)
        print("the limit does not hold")
        sys.exit(3)
    except MemoryError:
        pass
    bomb = folder / "bomb.npz"
    zip_bomb(bomb)
    try:
        pp.Trajectory.load_npz(bomb)
    except pp.TrajectoryFileError as exc:
        assert "zip bomb" in str(exc), exc
        print("bomb refused")
    (folder / "meshes").mkdir()
    with open(folder / "meshes" / "huge.stl", "wb") as f:
        f.truncate(2**30)
    (folder / "r.urdf").write_text(urdf({"huge": "meshes/huge.stl"}), encoding="utf-8")
    robot = pp.Robot.from_urdf(folder / "r.urdf", actuated=["slide"])
    kinds = {type(g.geometry).__name__ for g in robot.visual_model.geometryObjects}
    assert kinds == {"Box"}, kinds
    print("mesh refused")
    incline = pp.load_model("cart_pendulum_incline")
    vm.save_html(_synthetic(10000.0), folder / "long.html", robot=incline)
    size = (folder / "long.html").stat().st_size
    assert size < 10 * 2**20, size
    print("page", size)
    print("maxrss", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    """
)

#: Address space [bytes] the fault cases run in (1.5 GiB): the interpreter with NumPy,
#: Pinocchio and MeshCat loaded, having run them all, peaks at about 0.6 GB of it; what the
#: faults asked for before does not fit (8 GiB for the bomb, 3.6 GB for the sparse mesh;
#: the page of the long run, 1.3 GB resident, ran into a MemoryError after 49 s).
ADDRESS_SPACE = 3 * 2**29


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RLIMIT_AS as on Linux")
def test_the_fault_cases_run_under_a_memory_limit(tmp_path):
    pytest.importorskip("meshcat")
    proc = subprocess.run(
        [sys.executable, "-c", _UNDER_A_LIMIT, str(tmp_path), str(ADDRESS_SPACE),
         str(ROOT / "tests")],
        capture_output=True, text=True, timeout=300,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
    lines = proc.stdout.split("\n")
    assert lines[:3] == ["bomb refused", "mesh refused", lines[2]], proc.stdout
    assert lines[2].startswith("page "), proc.stdout
