"""Writes that respect the target: devices and FIFOs are written through, symlinks are
followed, and the temporaries of a killed write are cleaned on the next write.

:func:`pidpbc_pin._files.atomic_write` (behind ``to_csv``, ``save_npz``, ``save_html`` and
``save_figure``) renames a temporary onto the target; these tests check, with real files,
that a FIFO, a character device or a symlink is never replaced by a regular file, and that
a SIGKILL in the middle of a write leaves nothing behind after the next write.
"""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin._files import STALE_AFTER, atomic_path, atomic_write, clean_stale_temporaries
from pidpbc_pin.errors import ConfigurationError

ROOT = Path(__file__).resolve().parents[1]
POSIX = pytest.mark.skipif(os.name != "posix", reason="FIFOs, device nodes and flock are POSIX")


def _traj(n: int = 5) -> pp.Trajectory:
    """A small trajectory of a 2-DOF robot with one actuated joint (no simulation)."""
    t = np.linspace(0.0, 1.0, n)
    q = np.stack([np.sin(t), np.cos(t)], axis=1)
    z = np.zeros((n, 1))
    return pp.Trajectory(
        t=t, q=q, v=q, qdd=q, tau=z, u=None, z1=None, z2=None, y_d=None, K=None, det_K=None,
        H_d=None, U=None, q_star=np.zeros((n, 2)), coordinate_names=("a", "b"),
    )  # fmt: skip


@pytest.fixture
def open_tmp():
    """A fresh folder that another user can enter (pytest's own are private to root)."""
    import shutil
    import tempfile

    folder = Path(tempfile.mkdtemp(prefix="pidpbc-writes-"))
    os.chmod(folder, 0o755)
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


def _age(path: Path, seconds: float = 10 * STALE_AFTER) -> None:
    past = time.time() - seconds
    os.utime(path, (past, past))


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# ---------------------------------------------------------------------------- FIFO
@POSIX
@pytest.mark.parametrize("writer", ["atomic_write", "to_csv", "atomic_path", "save_npz"])
def test_a_fifo_is_written_through_and_stays_a_fifo(tmp_path, writer):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got: list[bytes] = []

    def read() -> None:
        with open(fifo, "rb") as f:
            got.append(f.read())

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    if writer == "atomic_write":
        with atomic_write(fifo) as f:
            f.write("through the pipe\n")
        expected = b"through the pipe\n"
    elif writer == "atomic_path":
        with atomic_path(fifo) as name:
            assert name == str(fifo)  # no temporary for a FIFO
            Path(name).write_bytes(b"by name\n")
        expected = b"by name\n"
    elif writer == "save_npz":  # no ".npz" appended to a FIFO's name
        traj = _traj()
        traj.save_npz(fifo)
        traj.save_npz(tmp_path / "check.npz")
        expected = (tmp_path / "check.npz").read_bytes()
    else:
        traj = _traj()
        traj.to_csv(fifo)
        traj.to_csv(tmp_path / "check.csv")
        expected = (tmp_path / "check.csv").read_bytes()
    reader.join(10.0)
    assert not reader.is_alive(), "the reader got no end of file"
    if writer == "save_npz":  # a stream gets a zip with data descriptors: compare contents
        assert len(got) == 1
        (tmp_path / "got.npz").write_bytes(got[0])
        back, ref = (pp.Trajectory.load_npz(tmp_path / n) for n in ("got.npz", "check.npz"))
        np.testing.assert_array_equal(back.q, ref.q)
        assert back.status == ref.status
        (tmp_path / "got.npz").unlink()
    else:
        assert got == [expected]
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode), "the FIFO was replaced"
    assert _names(tmp_path) in (["pipe"], ["check.csv", "pipe"], ["check.npz", "pipe"])


# ---------------------------------------------------------------------------- devices
def _private_node(tmp_path: Path, device: str) -> Path:
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        pytest.skip("a private device node needs root (mknod)")
    rdev = os.stat(device).st_rdev
    node = tmp_path / Path(device).name
    try:
        os.mknod(node, stat.S_IFCHR | 0o666, rdev)
    except (PermissionError, OSError) as exc:  # a container without CAP_MKNOD
        pytest.skip(f"mknod refused: {exc}")
    return node


@POSIX
def test_a_character_device_is_written_through_not_replaced(tmp_path):
    node = _private_node(tmp_path, "/dev/null")
    before = os.lstat(node)
    _traj().to_csv(node)
    _traj().save_npz(node)  # no "null.npz" beside it
    with atomic_write(node, "wb") as f:
        f.write(b"\0" * 100_000)
    after = os.lstat(node)
    assert stat.S_ISCHR(after.st_mode) and after.st_rdev == before.st_rdev
    assert after.st_ino == before.st_ino
    assert _names(tmp_path) == ["null"]


@POSIX
def test_a_full_device_reports_the_failure_and_stays_a_device(tmp_path):
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    node = _private_node(tmp_path, "/dev/full")
    with pytest.raises(OSError):  # ENOSPC: the data went to the device, which refuses them
        with atomic_write(node, "wb") as f:
            f.write(b"x" * 100_000)
            f.flush()
    assert stat.S_ISCHR(os.lstat(node).st_mode)
    assert _names(tmp_path) == ["full"]


@POSIX
def test_dev_null_is_writable_for_a_normal_user():
    """``/dev`` is not writable by a normal user: no temporary may be made there."""

    def write() -> None:
        _traj().to_csv("/dev/null")
        with atomic_write("/dev/null", "wb") as f:
            f.write(b"x")
        with atomic_path("/dev/null") as name:
            assert name == "/dev/null"

    if os.geteuid() != 0:
        write()
        return
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        code = 1
        try:
            os.setgroups([])
            os.setgid(65534)
            os.setuid(65534)  # nobody
            assert not os.access("/dev", os.W_OK)
            write()
            code = 0
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0


@POSIX
def test_an_unwritable_device_is_a_configuration_error(open_tmp):
    node = _private_node(open_tmp, "/dev/null")
    os.chmod(node, 0o444)
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        code = 1
        try:
            os.setgroups([])
            os.setgid(65534)
            os.setuid(65534)
            try:
                _traj().to_csv(node)
            except ConfigurationError as exc:
                code = 0 if "not writable" in str(exc) else 2
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0


# ---------------------------------------------------------------------------- symlinks
@POSIX
def test_a_symlink_in_the_folder_stays_a_link_and_its_file_gets_the_contents(tmp_path):
    real = tmp_path / "real.csv"
    real.write_text("old\n", encoding="utf-8")
    link = tmp_path / "link.csv"
    link.symlink_to("real.csv")
    traj = _traj()
    traj.to_csv(link)
    traj.to_csv(tmp_path / "plain.csv")
    assert link.is_symlink() and os.readlink(link) == "real.csv"
    assert real.read_bytes() == (tmp_path / "plain.csv").read_bytes()
    assert _names(tmp_path) == ["link.csv", "plain.csv", "real.csv"]


@POSIX
def test_a_symlink_out_of_a_read_only_folder_writes_the_linked_file(open_tmp):
    """The temporary goes beside the file linked to, so the link's own folder may be
    read-only (checked as a normal user: root ignores folder permissions)."""
    out, data = open_tmp / "out", open_tmp / "data"
    out.mkdir()
    data.mkdir()
    real = data / "run.npz"
    link = out / "run.npz"
    link.symlink_to(real)  # dangling until the first write
    traj = _traj()
    traj.save_npz(link)
    assert link.is_symlink() and real.is_file()
    np.testing.assert_array_equal(pp.Trajectory.load_npz(real).q, traj.q)
    os.chmod(out, 0o555)
    try:
        traj2 = _traj(7)
        if os.geteuid() == 0:
            os.chmod(data, 0o777)
            pid = os.fork()
            if pid == 0:  # pragma: no cover - the child
                code = 1
                try:
                    os.setgroups([])
                    os.setgid(65534)
                    os.setuid(65534)
                    traj2.save_npz(link)
                    code = 0
                finally:
                    os._exit(code)
            _, status = os.waitpid(pid, 0)
            assert os.waitstatus_to_exitcode(status) == 0
        else:
            traj2.save_npz(link)
    finally:
        os.chmod(out, 0o755)
    assert link.is_symlink()
    assert pp.Trajectory.load_npz(link).q.shape == (7, 2)
    assert _names(out) == ["run.npz"] and _names(data) == ["run.npz"]


@POSIX
def test_save_html_and_save_figure_follow_a_symlink(tmp_path):
    pytest.importorskip("meshcat")
    import matplotlib

    matplotlib.use("Agg")
    from pidpbc_pin.viz import meshcat as viz_meshcat
    from pidpbc_pin.viz import plots

    robot = pp.load_model("cart_pendulum_incline")
    traj = _traj()
    for name, write in (
        ("anim.html", lambda p: viz_meshcat.save_html(traj, p, robot=robot, fps=5)),
        ("fig.png", lambda p: plots.save_figure(plots.plot_positions(traj), p)),
    ):
        real = tmp_path / f"real-{name}"
        link = tmp_path / name
        link.symlink_to(real.name)
        write(link)
        assert link.is_symlink() and real.stat().st_size > 0
    assert _names(tmp_path) == ["anim.html", "fig.png", "real-anim.html", "real-fig.png"]


# ---------------------------------------------------------------------------- stale temporaries
@POSIX
def test_stale_temporaries_of_the_library_are_removed_and_nothing_else(tmp_path):
    target = tmp_path / "run.csv"
    ours = [".run.csv.abcd_123.tmp", ".run.csv.k2x9w0qz.tmp.csv"]  # atomic_write, atomic_path
    young = ".run.csv.youngone.tmp"
    foreign = [
        ".run.csv.short.tmp",  # not 8 random characters
        ".run.csv.ABCDEFGH.tmp",  # not mkstemp's alphabet
        ".run.csv.abcdefgh.tmp.npz",  # another suffix
        ".run.csvx.abcdefgh.tmp",  # another target
        ".other.csv.abcdefgh.tmp",
        "run.csv.abcdefgh.tmp",  # not hidden
        ".run.csv.abcdefgh.tmp~",
    ]
    for name in [*ours, young, *foreign]:
        (tmp_path / name).write_bytes(b"left over")
    for name in [*ours, *foreign]:
        _age(tmp_path / name)
    link = tmp_path / ".run.csv.linklink.tmp"
    link.symlink_to(tmp_path / "elsewhere")  # a link is never followed nor removed
    _age(tmp_path / young, 0.0)
    _traj().to_csv(target)
    left = set(_names(tmp_path))
    assert not left & set(ours), left
    assert {young, *foreign, "run.csv", link.name} == left


@POSIX
def test_a_temporary_held_by_a_live_writer_is_not_removed(tmp_path):
    import fcntl

    target = tmp_path / "run.csv"
    live = tmp_path / ".run.csv.livewrtr.tmp"
    fd = os.open(live, os.O_CREAT | os.O_WRONLY, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        _age(live)
        assert clean_stale_temporaries(str(target)) == []
        _traj().to_csv(target)
        assert live.exists()
    finally:
        os.close(fd)  # the writer is gone: now it is stale
    assert clean_stale_temporaries(str(target)) == [str(live)]


_KILLED_WRITER = textwrap.dedent(
    """
    import sys, time
    from pidpbc_pin._files import atomic_write
    with atomic_write(sys.argv[1], "wb") as f:
        f.write(b"x" * 1_000_000)
        f.flush()
        print("writing", flush=True)
        time.sleep(60)
    """
)


@POSIX
def test_sigkill_mid_write_leaves_a_temporary_that_the_next_write_removes(tmp_path):
    target = tmp_path / "run.npz"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-c", _KILLED_WRITER, str(target)],
        stdout=subprocess.PIPE,
        env=env,
        text=True,
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "writing"
        temporaries = [p for p in tmp_path.iterdir() if p.name.startswith(".run.npz.")]
        assert len(temporaries) == 1
        assert clean_stale_temporaries(str(target)) == []  # locked by the live writer
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    assert not target.exists()
    (left,) = temporaries
    assert left.stat().st_size == 1_000_000  # what SIGKILL leaves: nothing could remove it
    _age(left)  # as after a while (the next run of a script)
    _traj().save_npz(target)
    assert _names(tmp_path) == ["run.npz"]


@POSIX
def test_a_write_fails_cleanly_into_a_fifo_nobody_reads(tmp_path):
    """Opening a FIFO for writing waits for a reader, as ``open`` does; a reader that
    closes at once gives a broken pipe, raised as the OSError it is."""
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)

    def read_nothing() -> None:
        with open(fifo, "rb"):
            pass

    reader = threading.Thread(target=read_nothing, daemon=True)
    reader.start()
    previous = signal.signal(signal.SIGPIPE, signal.SIG_IGN)
    try:
        with pytest.raises(OSError):
            with atomic_write(fifo, "wb") as f:
                reader.join(10.0)
                f.write(b"x" * 1_000_000)
                f.flush()
    finally:
        signal.signal(signal.SIGPIPE, previous)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
