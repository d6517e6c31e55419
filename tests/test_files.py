"""Files that survive faults: atomic writes, bad output paths, two writers, Ctrl-C.

Every file the library and the CLI write goes through :func:`pidpbc_pin._files.atomic_write`
(or ``atomic_path``): a temporary name in the same folder, renamed onto the target when
complete. These tests break writes in the middle (an exception, a KeyboardInterrupt, a
SIGINT to a running ``pidpbc simulate``) and race two writers, and check that no truncated
file and no temporary is ever left behind.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from multiprocessing import get_context
from pathlib import Path

import matplotlib
import numpy as np
import pytest

import pidpbc_pin as pp
from pidpbc_pin._files import atomic_path, atomic_write, check_output_path
from pidpbc_pin.errors import ConfigurationError

matplotlib.use("Agg")

OLD = "the old contents\n" * 100


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp") or ".tmp" in p.name)


# ---------------------------------------------------------------------------- atomic_write
def test_a_complete_write_replaces_the_file(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text(OLD, encoding="utf-8")
    with atomic_write(target) as f:
        f.write("new\n")
        assert target.read_text(encoding="utf-8") == OLD  # not visible before the end
    assert target.read_text(encoding="utf-8") == "new\n"
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("mode", ["w", "wb"])
@pytest.mark.parametrize("fault", [RuntimeError, KeyboardInterrupt])
def test_a_write_broken_in_the_middle_leaves_the_old_file_and_no_temporary(tmp_path, mode, fault):
    target = tmp_path / "a.dat"
    target.write_text(OLD, encoding="utf-8")
    chunk = "x" * 65536 if mode == "w" else b"x" * 65536
    with pytest.raises(fault):
        with atomic_write(target, mode) as f:
            for _ in range(20):  # 1.3 MB, well past any buffer: bytes reached the disk
                f.write(chunk)
            raise fault("mid-write")
    assert target.read_text(encoding="utf-8") == OLD
    assert _leftovers(tmp_path) == []


def test_a_write_broken_in_the_middle_leaves_no_file_when_there_was_none(tmp_path):
    with pytest.raises(ValueError):
        with atomic_write(tmp_path / "new.txt") as f:
            f.write("partial")
            raise ValueError("mid-write")
    assert list(tmp_path.iterdir()) == []


def test_atomic_path_for_writers_that_want_a_name(tmp_path):
    target = tmp_path / "t.npz"
    with atomic_path(target) as tmp:
        assert tmp.endswith(".npz") and os.path.dirname(tmp) == str(tmp_path)
        np.savez(tmp, a=np.arange(3))
    assert np.array_equal(np.load(target)["a"], np.arange(3))
    with pytest.raises(OSError):
        with atomic_path(target) as tmp:
            Path(tmp).write_bytes(b"trunc")
            raise OSError("disk full")
    assert np.array_equal(np.load(target)["a"], np.arange(3))
    assert _leftovers(tmp_path) == []


def test_permissions_are_those_of_a_plain_open_or_of_the_replaced_file(tmp_path):
    plain = tmp_path / "plain.txt"
    plain.write_text("x", encoding="utf-8")
    with atomic_write(tmp_path / "atomic.txt") as f:
        f.write("x")
    assert (tmp_path / "atomic.txt").stat().st_mode == plain.stat().st_mode
    os.chmod(plain, 0o640)
    with atomic_write(plain) as f:
        f.write("y")
    assert plain.stat().st_mode & 0o777 == 0o640


def _writer(path: str, byte: int, rounds: int) -> None:
    payload = bytes([byte]) * 2_000_000
    for _ in range(rounds):
        with atomic_write(path, "wb") as f:
            f.write(payload[:1_000_000])
            f.flush()
            f.write(payload[1_000_000:])


def test_two_writers_of_one_file_never_interleave(tmp_path):
    """Two processes write 2 MB of 'A' or of 'B' to one path 15 times each while this
    process reads it: every read is wholly one writer's file."""
    target = str(tmp_path / "run.bin")
    ctx = get_context("fork" if sys.platform.startswith("linux") else "spawn")
    procs = [ctx.Process(target=_writer, args=(target, b, 15)) for b in (65, 66)]
    for p in procs:
        p.start()
    seen = set()
    while any(p.is_alive() for p in procs):
        try:
            with open(target, "rb") as f:
                data = f.read()
        except FileNotFoundError:
            continue
        assert len(data) == 2_000_000 and data.count(data[:1]) == 2_000_000, "mixed file"
        seen.add(data[:1])
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    data = Path(target).read_bytes()
    assert len(data) == 2_000_000 and len(set(data)) == 1
    assert _leftovers(tmp_path) == []


# ---------------------------------------------------------------------------- bad paths
@pytest.mark.parametrize(
    "make_path, kw, message",
    [
        (lambda d: "", {}, r"path is empty \(''\); give a file path"),
        (lambda d: "   ", {}, r"path is empty"),
        (lambda d: None, {}, r"path must be a file path \(str or os.PathLike\), got NoneType"),
        (lambda d: 3.5, {}, r"path must be a file path .* got float 3\.5"),
        (lambda d: True, {}, r"path must be a file path .* got bool True"),
        (lambda d: str(d), {}, r"is a folder; give a file path"),
        (lambda d: str(d / "missing" / "f.txt"), {}, r"the folder '.*missing' does not exist"),
        (lambda d: str(d / "a_file" / "f.txt"), {}, r"'.*a_file' is a file, not a folder"),
        (
            lambda d: str(d / "a_file" / "sub" / "f.txt"),
            {"create_parents": True},
            r"is a file, not a folder|cannot create the folder",
        ),
        (
            lambda d: "/proc/pidpbc/f.txt",
            {"create_parents": True},
            r"cannot create the folder '/proc/pidpbc'",
        ),
        (lambda d: "/proc/f.txt", {}, r"cannot create a file in '/proc'|not writable"),
        (lambda d: "a\0b", {}, r"contains a NUL character"),
    ],
)
def test_bad_output_paths_are_named_before_writing(tmp_path, make_path, kw, message):
    if "/proc" in str(make_path(tmp_path)) and not os.path.isdir("/proc"):
        pytest.skip("no /proc on this system")
    (tmp_path / "a_file").write_text("not a folder", encoding="utf-8")
    with pytest.raises(ConfigurationError, match=message):
        with atomic_write(make_path(tmp_path), **kw) as f:
            f.write("x")


def test_bad_mode(tmp_path):
    with pytest.raises(ConfigurationError, match=r"mode must be one of \('w', 'wb'\), got 'a'"):
        with atomic_write(tmp_path / "x", "a"):
            pass


@pytest.mark.skipif(
    os.name != "posix" or os.geteuid() == 0, reason="needs POSIX permissions enforced (not root)"
)
def test_unwritable_folder(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o500)
    try:
        with pytest.raises(ConfigurationError, match="is not writable"):
            check_output_path(ro / "f.txt")
    finally:
        os.chmod(ro, 0o700)


# ---------------------------------------------------------------------------- viz save_*
@pytest.fixture(scope="module")
def traj():
    robot = pp.load_model("cart_pendulum_incline")
    ctrl = pp.PIDPBC(robot, pp.SEC_6_2.gains, np.zeros(2))
    return pp.simulate(ctrl, [0.2, -0.3], t_final=0.5, solver=pp.Solver(n_out=21))


def test_save_figure_broken_in_the_middle_keeps_the_old_image(tmp_path, traj):
    from pidpbc_pin.viz import plots

    fig = plots.plot_positions(traj)
    path = tmp_path / "fig.png"
    plots.save_figure(fig, path)
    good = path.read_bytes()
    assert good.startswith(b"\x89PNG")
    with pytest.raises(AttributeError):  # matplotlib fails while encoding the metadata
        plots.save_figure(fig, path, metadata={"Software": object()})
    assert path.read_bytes() == good
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize(
    "where, kw, message",
    [
        ("a_file/fig.png", {}, r"path = '.*a_file/fig\.png': .* is a file, not a folder"),
        ("", {}, r"path is empty"),
        ("fig.xyz", {}, r"unknown figure format 'xyz'; accepted: .*png"),
        ("fig.png", {"dpi": 10**400}, r"dpi must be in \[1, 10000\]"),
        ("fig.png", {"dpi": "high"}, r"dpi must be a positive number, got str 'high'"),
    ],
)
def test_save_figure_bad_input(tmp_path, traj, where, kw, message):
    from pidpbc_pin.viz import plots

    (tmp_path / "a_file").write_text("x", encoding="utf-8")
    fig = plots.plot_positions(traj)
    path = str(tmp_path / where) if where else ""
    with pytest.raises(ConfigurationError, match=message):
        plots.save_figure(fig, path, **kw)


def test_save_figure_without_suffix_gets_the_default_format(tmp_path, traj):
    from pidpbc_pin.viz import plots

    out = plots.save_figure(plots.plot_positions(traj), tmp_path / "fig")
    assert out == str(tmp_path / "fig.png") and Path(out).read_bytes().startswith(b"\x89PNG")


def test_save_html_into_an_impossible_folder_fails_before_the_work(tmp_path, traj, monkeypatch):
    from pidpbc_pin.viz import meshcat as viz_meshcat

    def never(*args, **kwargs):
        raise AssertionError("the page was built before the path was checked")

    # "before the work" asserted by what is called, not by a wall-clock bound (load-dependent)
    monkeypatch.setattr(viz_meshcat, "static_html", never)
    (tmp_path / "a_file").write_text("x", encoding="utf-8")
    with pytest.raises(ConfigurationError, match=r"is a file, not a folder"):
        viz_meshcat.save_html(traj, tmp_path / "a_file" / "anim.html")


# ---------------------------------------------------------------------------- the CLI
def console_command() -> list[str]:
    """The installed ``pidpbc`` script next to this interpreter, else ``python -m``."""
    script = Path(sys.executable).with_name("pidpbc")
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    return [sys.executable, "-m", "pidpbc_pin.cli"]


def _read_until(fd: int, marker: bytes, timeout: float) -> bytes:
    """Bytes from a pty until ``marker`` shows (or the timeout, or the end)."""
    import select

    got = b""
    end = time.monotonic() + timeout
    while marker not in got and time.monotonic() < end:
        ready, _, _ = select.select([fd], [], [], 0.5)
        if ready:
            try:
                chunk = os.read(fd, 4096)
            except OSError:  # the child closed its side
                break
            if not chunk:
                break
            got += chunk
    return got


@pytest.mark.skipif(os.name != "posix", reason="needs a pseudo-terminal and SIGINT")
def test_ctrl_c_ends_pidpbc_simulate_with_130_and_one_line(tmp_path):
    """SIGINT to ``pidpbc simulate`` in a terminal, once its progress bar shows the run has
    started (a 10^4 s run, minutes long): exit 130, the bar's line ended, one line of
    message, no traceback, no truncated or temporary file in the output folder."""
    import pty

    out = tmp_path / "out"
    argv = [
        "simulate",
        "cart_pendulum_incline",
        "--gains",
        pp.SEC_6_2.cli_gains(),
        "--q-star",
        "0",
        "0",
        "--q0",
        "0.3",
        "-0.6",
        "--t-final",
        "10000",
        "--out",
        str(out),
    ]
    master, slave = pty.openpty()
    proc = subprocess.Popen(
        console_command() + argv,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=slave,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    os.close(slave)
    try:
        seen = _read_until(master, b"simulate [", timeout=240)
        assert b"simulate [" in seen, seen
        assert proc.poll() is None
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
        seen += _read_until(master, b"complete", timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    stderr = seen.decode("utf-8", "replace").replace("\r\n", "\n")
    assert proc.returncode == 130, (proc.returncode, stderr)
    assert "Traceback" not in stderr, stderr
    last = stderr.rstrip("\n").split("\n")[-1]
    assert re.fullmatch(
        r"pidpbc: interrupted \(Ctrl-C\); files already written are complete", last
    ), stderr
    assert stderr.count("pidpbc:") == 1, stderr
    assert out.is_dir() and list(out.iterdir()) == [], "no output expected before the end"


def test_simulate_writes_data_first_and_reports_a_missing_mesh_on_one_line(tmp_path):
    """A robot whose visual mesh is missing: the run, the .npz and .csv and the plots are
    written; the HTML animation is reported as not made, on one line."""
    from pidpbc_pin import cli

    xml = (pp.load_model("cart_pole").urdf_xml or "").replace(
        '<visual name="cart_body">',
        '<visual name="scan"><geometry><mesh filename="package://nowhere/missing.stl"/>'
        '</geometry></visual><visual name="cart_body">',
        1,
    )
    assert "missing.stl" in xml
    urdf = tmp_path / "meshless.urdf"
    urdf.write_text(xml, encoding="utf-8")
    out = tmp_path / "o"
    code = subprocess.run(
        [
            sys.executable,
            "-m",
            "pidpbc_pin.cli",
            "simulate",
            str(urdf),
            "--actuated",
            "cart",
            "--gains",
            pp.SEC_6_2.cli_gains(),
            "--q-star",
            "0",
            "0",
            "--q0",
            "0.1",
            "0",
            "--t-final",
            "0.2",
            "--quiet",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    names = sorted(p.name for p in out.iterdir())
    for name in ("cart_pole.npz", "cart_pole.csv", "cart_pole_trajectory.png"):
        assert name in names, (names, code.stderr)
    assert _leftovers(out) == []
    # 0.2 s from q(0) = (0.1, 0) does not reach q*: written, and exit 1 says so
    assert code.returncode == cli.EXIT_NOT_CONVERGED, code.stderr
    assert "did not converge" in code.stdout
    assert "Traceback" not in code.stderr
    if "cart_pole.html" not in names:  # else the loader replaced the mesh by a primitive
        lines = [ln for ln in code.stderr.splitlines() if ln]
        assert len(lines) == 1, code.stderr
        assert lines[0].startswith("pidpbc: warning: no HTML animation: "), lines
        assert "missing.stl" in lines[0]
    traj = pp.Trajectory.load_npz(out / "cart_pole.npz")
    assert traj.success and traj.t[-1] == pytest.approx(0.2)


# ---------------------------------------------------------------------------- Trajectory files
def _corrupt_member(data: bytes) -> bytes:
    """The archive with bytes flipped inside the compressed data of its first big member
    (the central directory intact, so it still opens as a zip)."""
    buf = bytearray(data)
    for i in range(200, 260):
        buf[i] ^= 0xFF
    return bytes(buf)


@pytest.mark.parametrize(
    "make, message",
    [
        (
            lambda good, d: good[: len(good) // 2],
            r"not an \.npz archive \(File is not a zip file\)",
        ),
        (lambda good, d: good[:100], r"not an \.npz archive"),
        (lambda good, d: b"", r"not an \.npz archive"),
        (lambda good, d: b"t,q\n0,1\n", r"not an \.npz archive"),
        (lambda good, d: _corrupt_member(good), r"truncated or corrupt archive"),
        ("foreign", r"not written by Trajectory.save_npz: no member 't', 'q'"),
        ("npy", r"a single \.npy array, not an \.npz archive"),
        ("pickled", r"it holds pickled Python objects, which are not loaded"),
        ("shapes", r"member 'v' has shape \(3, 2\); expected \(11, 2\)|has shape"),
        ("missing", r"no such file"),
        ("folder", r"not a file"),
    ],
)
def test_load_npz_refuses_truncated_and_foreign_files(tmp_path, traj, make, message):
    good_path = tmp_path / "good.npz"
    traj.save_npz(good_path)
    good = good_path.read_bytes()
    bad = tmp_path / "bad.npz"
    if make == "foreign":
        np.savez(bad, weights=np.ones(3))
    elif make == "npy":
        np.save(tmp_path / "bad.npy", np.ones(3))
        os.replace(tmp_path / "bad.npy", bad)
    elif make in ("pickled", "shapes"):
        with np.load(good_path) as f:
            members = {k: f[k] for k in f.files}
        if make == "pickled":
            members["t"] = np.array([{"a": 1}] * len(members["t"]), dtype=object)
        else:
            members["v"] = members["v"][:3]
        np.savez(bad, **members)
    elif make == "missing":
        pass
    elif make == "folder":
        bad.mkdir()
    else:
        bad.write_bytes(make(good, tmp_path))
    with pytest.raises(pp.TrajectoryFileError, match=message) as info:
        pp.Trajectory.load_npz(bad)
    assert isinstance(info.value, ConfigurationError) and info.value.path == str(bad)


def test_save_npz_is_atomic_and_round_trips(tmp_path, traj):
    path = tmp_path / "run.npz"
    traj.save_npz(path)
    first = path.read_bytes()
    traj.save_npz(path)  # replaced whole, never appended to
    assert path.read_bytes() == first
    back = pp.Trajectory.load_npz(path)
    np.testing.assert_array_equal(back.q, traj.q)
    np.testing.assert_array_equal(back.tau, traj.tau)
    traj.save_npz(tmp_path / "plain")  # numpy's rule: .npz appended
    assert (tmp_path / "plain.npz").is_file()
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("method", ["save_npz", "to_csv"])
@pytest.mark.parametrize(
    "where, message",
    [
        ("missing/run.x", r"the folder '.*missing' does not exist"),
        ("a_file/run.x", r"is a file, not a folder"),
        ("", r"path is empty"),
    ],
)
def test_trajectory_files_into_bad_folders(tmp_path, traj, method, where, message):
    (tmp_path / "a_file").write_text("x", encoding="utf-8")
    path = str(tmp_path / where) if where else ""
    with pytest.raises(ConfigurationError, match=message):
        getattr(traj, method)(path)
