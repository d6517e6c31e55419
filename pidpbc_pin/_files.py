"""Files that survive faults: write to a temporary name in the same folder, then rename.

:func:`atomic_write` is the one way the library writes a file (figures, HTML animations,
trajectories, the CLI's outputs). The data go to a fresh temporary file beside the target
(``.<name>.<random>.tmp``), are flushed and synced, and only then is the temporary renamed
onto the target with :func:`os.replace`, which POSIX and Windows perform atomically within a
folder. Hence

- an exception or a Ctrl-C in the middle of a write leaves the old file (or no file) and no
  temporary behind, never a truncated file;
- two writers of one path (two runs into one folder) each fill their own temporary, so the
  file is always wholly one writer's, never an interleaving of both;
- a reader sees either the old or the new contents.

Paths are checked before anything is written: an empty path, a folder, a missing or
unwritable folder each raise :class:`~pidpbc_pin.errors.ConfigurationError` naming the
argument, the value given and what is accepted.

Targets that are not regular files are written through, never replaced:

- a symlink is resolved first (:func:`os.path.realpath`), and the temporary goes beside the
  file it points to, which gets the new contents; the link stays a link;
- an existing character or block device, FIFO or socket (``/dev/null``, a named pipe read by
  another program) is opened and written directly: renaming over it would put a regular
  file in its place. Such a write is not atomic (there is nothing to rename onto).

A write killed with SIGKILL cannot remove its temporary. Every temporary is held under an
exclusive :func:`fcntl.flock` while it is written, so the next write to the same target
removes the siblings that match the library's own naming pattern exactly
(:data:`TEMPORARY_PATTERN`), are regular files, are not locked by a live writer and were
last modified more than :data:`STALE_AFTER` seconds ago. Nothing else in the folder is
touched.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import re
import stat
import tempfile
import time
import zipfile
import zlib
from collections.abc import Callable, Iterator
from typing import IO, TYPE_CHECKING, Any, Literal, TypeAlias, overload

import numpy as np
from numpy.lib import format as npy_format

from .errors import ConfigurationError, TrajectoryFileError

try:  # POSIX; elsewhere no temporary is locked and stale ones are not cleaned
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

if TYPE_CHECKING:
    from numpy.lib.npyio import NpzFile

#: A file path as the writers and readers take it (anything else is refused at run time).
StrPath: TypeAlias = "str | os.PathLike[str]"

__all__ = [
    "MAX_NPZ_BYTES",
    "MAX_NPZ_MEMBERS",
    "STALE_AFTER",
    "TEMPORARY_PATTERN",
    "atomic_path",
    "atomic_write",
    "check_npz_sizes",
    "check_output_path",
    "clean_stale_temporaries",
    "read_npz",
]

_MODES = ("w", "wb")

#: Names of the temporaries beside a target ``<name>``: ``.<name>.<8 random characters>.tmp``
#: (:func:`atomic_write`) or ``.<name>.<8 random characters>.tmp<suffix of name>``
#: (:func:`atomic_path`), the random part as :func:`tempfile.mkstemp` draws it. ``{name}``
#: and ``{suffix}`` are filled in escaped.
TEMPORARY_PATTERN = r"\.{name}\.[a-z0-9_]{{8}}\.tmp(?:{suffix})?"

#: A temporary left unlocked for this long [s] is stale: its writer is gone (a live writer
#: holds its lock from creation; the delay covers the instant between creating and locking,
#: and writers such as the CLI's that let another function replace the temporary by name).
STALE_AFTER = 2.0

#: Largest total size [bytes] of the arrays an ``.npz`` may declare (1 GiB, about four
#: million samples of a 4-DOF trajectory with every signal recorded), unless
#: ``Trajectory.load_npz(..., max_bytes=...)`` says otherwise. Checked from the archive's
#: directory and the ``.npy`` headers before any array is allocated, so a zip bomb (a few MB
#: that inflate to gigabytes) or a header claiming 10^12 samples costs nothing.
MAX_NPZ_BYTES = 2**30

#: Most members an ``.npz`` may hold (a trajectory writes fewer than 30).
MAX_NPZ_MEMBERS = 256

#: What reading a truncated or corrupt zip archive raises (besides TrajectoryFileError).
_BROKEN_ARCHIVE = (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error)


def clean_stale_temporaries(target: str, *, now: float | None = None) -> list[str]:
    """Remove the temporaries a killed write to ``target`` left beside it.

    A sibling is removed only when its name matches :data:`TEMPORARY_PATTERN` for
    ``target``'s name exactly, it is a regular file (not followed if a link), no live
    writer holds its lock, and it was last modified more than :data:`STALE_AFTER` seconds
    before ``now`` (default: the current time). Errors (a folder that cannot be listed, a
    file that vanished) are ignored: cleaning never stops a write.

    Returns:
        The paths removed.
    """
    if fcntl is None:  # pragma: no cover - Windows
        return []
    folder, base = os.path.split(os.path.abspath(target))
    suffix = re.escape(os.path.splitext(base)[1])
    pattern = re.compile(TEMPORARY_PATTERN.format(name=re.escape(base), suffix=suffix))
    now = time.time() if now is None else now
    removed: list[str] = []
    try:
        names = [n for n in os.listdir(folder) if pattern.fullmatch(n)]
    except OSError:
        return removed
    for name in names:
        path = os.path.join(folder, name)
        with contextlib.suppress(OSError):
            st = os.lstat(path)
            if not stat.S_ISREG(st.st_mode) or now - st.st_mtime <= STALE_AFTER:
                continue
            fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # OSError: a live writer
                if os.fstat(fd).st_ino == os.lstat(path).st_ino:
                    os.unlink(path)
                    removed.append(path)
            finally:
                os.close(fd)
    return removed


def _locked_temporary(folder: str, prefix: str, suffix: str) -> tuple[int, str]:
    """``mkstemp`` in ``folder``, the file locked (``flock``) and still at its name.

    A cleaner that took the file for stale in the instant between its creation and the lock
    has removed it; then a new one is made.
    """
    while True:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=prefix, suffix=suffix)
        if fcntl is None:  # pragma: no cover - Windows
            return fd, tmp
        with contextlib.suppress(OSError):
            fcntl.flock(fd, fcntl.LOCK_EX)
            if os.fstat(fd).st_ino == os.stat(tmp).st_ino:
                return fd, tmp
        os.close(fd)  # pragma: no cover - removed by a cleaner before it was locked


def _umask() -> int:
    """The process's umask, read without changing it where the system allows."""
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    mask = os.umask(0o022)  # pragma: no cover - systems without /proc
    os.umask(mask)  # pragma: no cover
    return mask  # pragma: no cover


def _permissions(target: str) -> int:
    """Mode for a new file at ``target``: that of the file it replaces, else what a plain
    ``open`` would give (0o666 & ~umask)."""
    try:
        return os.stat(target).st_mode & 0o7777
    except OSError:
        return 0o666 & ~_umask()


def _path_text(path: object, argument: str) -> str:
    """``path`` as text, or a ConfigurationError unless a ``str`` or ``os.PathLike``."""
    if isinstance(path, bool) or not isinstance(path, (str, os.PathLike)):
        raise ConfigurationError(
            f"{argument} must be a file path (str or os.PathLike), got {type(path).__name__} "
            f"{path!r}"
        )
    text = os.fspath(path)
    if not isinstance(text, str):
        raise ConfigurationError(f"{argument} must be a text path, got bytes {text!r}")
    return text


def check_output_path(path: object, argument: str = "path", *, create_parents: bool = False) -> str:
    """Validate a file path to be written; returns it as a string.

    Args:
        path: a ``str`` or ``os.PathLike`` naming a file.
        argument: the argument's name, for the message.
        create_parents: create missing parent folders (else a missing folder is an error).

    Raises:
        ConfigurationError: not a path, empty, an existing folder, or a folder that is
            missing (and not to be created), cannot be created, or is not writable.

    A symlink is judged by the file it points to (its folder must be writable); an existing
    device or FIFO only needs to be writable itself.
    """
    return _checked(path, argument, create_parents)[0]


def _checked(path: object, argument: str, create_parents: bool) -> tuple[str, str, bool]:
    """(the path as given, the path to write, whether to write it directly): see
    :func:`check_output_path`."""
    text = _path_text(path, argument)
    if not text.strip():
        raise ConfigurationError(f"{argument} is empty ({text!r}); give a file path")
    if "\0" in text:
        raise ConfigurationError(f"{argument} contains a NUL character: {text!r}")

    def bad(why: str) -> ConfigurationError:  # the error naming the argument and its value
        return ConfigurationError(f"{argument} = {text!r}{why}")

    if os.path.isdir(text):
        raise bad(" is a folder; give a file path")
    real = os.path.realpath(text)  # a symlink resolved
    # an existing device, FIFO or socket is written directly, never replaced
    if os.path.exists(real) and not os.path.isfile(real):  # its folder need not be writable
        if not os.access(real, os.W_OK):
            raise bad(" is not writable")
        return text, real, True
    parent = os.path.dirname(real)
    if not os.path.isdir(parent):
        if os.path.exists(parent):
            raise bad(
                f": {parent!r} is a file, not a folder; accepted: a path inside a writable folder"
            )
        if not create_parents:
            raise bad(f": the folder {parent!r} does not exist; create it first")
        try:
            os.makedirs(parent, exist_ok=True)
        except OSError as exc:
            raise bad(f": cannot create the folder {parent!r} ({exc.strerror or exc})") from exc
    if not os.access(parent, os.W_OK | os.X_OK):
        raise bad(
            f": the folder {parent!r} is not writable; accepted: a path inside a writable folder"
        )
    return text, real, False


@contextlib.contextmanager
def _replacing(
    path: StrPath, argument: str, create_parents: bool, keep_suffix: bool
) -> Iterator[tuple[int | None, str]]:
    """``(descriptor, name)`` of a locked temporary beside ``path`` (its name ending in
    ``.tmp``, then the target's suffix if ``keep_suffix``), renamed onto ``path`` when the
    block succeeds and removed when it fails; ``(None, path)`` for a device or FIFO, written
    in place. A symlink is resolved first."""
    target, real, direct = _checked(path, argument, create_parents)
    if direct:
        yield None, real
        return
    folder, base = os.path.split(real)
    clean_stale_temporaries(real)
    try:
        suffix = os.path.splitext(base)[1] if keep_suffix else ""
        fd, tmp = _locked_temporary(folder, f".{base}.", ".tmp" + suffix)
    except OSError as exc:
        raise ConfigurationError(
            f"{argument} = {target!r}: cannot create a file in {folder!r} ({exc.strerror or exc})"
        ) from exc
    try:
        os.chmod(tmp, _permissions(real))
        yield fd, tmp
        os.replace(tmp, real)  # still locked: no cleaner takes it meanwhile
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    finally:
        os.close(fd)  # the lock goes with it


@overload
def atomic_write(
    path: StrPath,
    mode: Literal["w"] = "w",
    *,
    argument: str = "path",
    create_parents: bool = False,
    encoding: str | None = "utf-8",
    newline: str | None = None,
) -> contextlib.AbstractContextManager[IO[str]]: ...
@overload
def atomic_write(
    path: StrPath,
    mode: Literal["wb"],
    *,
    argument: str = "path",
    create_parents: bool = False,
    encoding: str | None = "utf-8",
    newline: str | None = None,
) -> contextlib.AbstractContextManager[IO[bytes]]: ...
@contextlib.contextmanager
def atomic_write(
    path: StrPath,
    mode: str = "w",
    *,
    argument: str = "path",
    create_parents: bool = False,
    encoding: str | None = "utf-8",
    newline: str | None = None,
) -> Iterator[IO[Any]]:
    """Open ``path`` for writing so that it is replaced atomically when the block succeeds.

    ::

        with atomic_write("out/run.csv", "w") as f:
            f.write(text)          # goes to out/.run.csv.<random>.tmp
        # here out/run.csv holds the whole text; on an exception it is untouched

    Args:
        path: file to write (``str`` or ``os.PathLike``).
        mode: ``"w"`` (text) or ``"wb"`` (binary).
        argument: the caller's argument name, used in error messages.
        create_parents: create missing parent folders first.
        encoding, newline: as for :func:`open` in text mode (``encoding`` is ignored in
            binary mode).

    The new file gets the permissions a plain :func:`open` would give it
    (``0o666 & ~umask``), or those of the file it replaces.

    Raises:
        ConfigurationError: bad ``mode`` or a path that cannot be written (see
            :func:`check_output_path`); raised before anything is written.
    """
    if mode not in _MODES:
        raise ConfigurationError(f"mode must be one of {_MODES}, got {mode!r}")
    text: dict[str, Any] = {} if mode == "wb" else {"encoding": encoding, "newline": newline}
    with _replacing(path, argument, create_parents, False) as (fd, name):
        try:  # the temporary through its locked descriptor, a device or FIFO by name
            f = open(name if fd is None else fd, mode, closefd=fd is None, **text)  # noqa: SIM115
        except OSError as exc:
            raise ConfigurationError(
                f"{argument} = {name!r}: cannot open it for writing ({exc.strerror or exc})"
            ) from exc
        with f:
            yield f
            if fd is not None:
                f.flush()
                os.fsync(fd)


@contextlib.contextmanager
def atomic_path(
    path: StrPath, *, argument: str = "path", create_parents: bool = False
) -> Iterator[str]:
    """A temporary path beside ``path`` (same suffix) for writers that insist on a file name;
    renamed onto ``path`` when the block succeeds, removed when it fails. A symlink is
    resolved first; for a device or FIFO the target itself is given (no temporary).

    ::

        with atomic_path("out/fig.png") as tmp:
            some_library.write(tmp)
    """
    with _replacing(path, argument, create_parents, True) as (_, name):
        yield name


def check_npz_sizes(path: str, max_bytes: int, fail: Callable[[str], TrajectoryFileError]) -> int:
    """Check what an ``.npz`` archive declares before anything is loaded; returns the total
    size [bytes] of its members once inflated.

    From the zip directory (:class:`zipfile.ZipInfo`) and each ``.npy`` member's header
    (:func:`numpy.lib.format.read_magic`, :func:`numpy.lib.format.read_array_header_1_0` /
    ``_2_0``; only the first bytes of each member are inflated):

    - at most :data:`MAX_NPZ_MEMBERS` members, each stored or deflated, the compressed sizes
      within the file's size;
    - the inflated sizes together at most ``max_bytes``;
    - each array's declared size (its shape times its item size) exactly what its member
      holds after the header: a header claiming more samples than the data is refused
      before NumPy allocates it; no object (pickled) arrays.

    Raises:
        TrajectoryFileError: built by ``fail(reason)`` for the first violation.
    """
    size = os.path.getsize(path)
    errors = (*_BROKEN_ARCHIVE, SyntaxError, NotImplementedError, RuntimeError)  # zipfile's too
    try:
        archive = zipfile.ZipFile(path)
    except errors as exc:
        raise fail(f"not an .npz archive ({exc})") from exc
    try:
        with archive:
            infos = archive.infolist()
            if len(infos) > MAX_NPZ_MEMBERS:
                raise fail(f"{len(infos)} members, more than the {MAX_NPZ_MEMBERS} accepted")
            total = 0
            for info in infos:
                if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
                    raise fail(f"member {info.filename!r}: compression {info.compress_type}")
                if info.compress_size > size:
                    raise fail(
                        f"member {info.filename!r} claims {info.compress_size} compressed "
                        f"bytes in a file of {size}"
                    )
                total += info.file_size
                if total > max_bytes:
                    raise fail(
                        f"its members inflate to {total} bytes or more, more than max_bytes = "
                        f"{max_bytes} (a zip bomb, or pass a larger max_bytes)"
                    )
            for info in infos:
                if info.filename.endswith(".npy"):
                    with archive.open(info) as member:
                        _check_npy_header(member, info, fail)
    except TrajectoryFileError:
        raise
    except errors as exc:
        raise fail(f"truncated or corrupt archive ({type(exc).__name__}: {exc})") from exc
    return total


#: The ``.npy`` header readers of the format versions read (3.0 only adds UTF-8 field names).
_NPY_HEADERS = {
    (1, 0): npy_format.read_array_header_1_0,
    (2, 0): npy_format.read_array_header_2_0,
}


def _check_npy_header(
    member: IO[bytes], info: zipfile.ZipInfo, fail: Callable[[str], TrajectoryFileError]
) -> None:
    name = info.filename
    version = npy_format.read_magic(member)
    if version not in _NPY_HEADERS:
        raise fail(f"member {name!r}: .npy format version {version} is not read")
    shape, _, dtype = _NPY_HEADERS[version](member)
    if dtype.hasobject:
        raise fail(f"it holds pickled Python objects, which are not loaded (member {name!r})")
    declared = math.prod(shape) * dtype.itemsize
    held = info.file_size - member.tell()
    if declared != held:
        raise fail(
            f"member {name!r} declares shape {shape} of {dtype} ({declared} bytes) but holds "
            f"{held} bytes of data"
        )


@contextlib.contextmanager
def read_npz(
    path: StrPath,
    argument: str = "path",
    *,
    required: tuple[str, ...] = (),
    max_bytes: int | None = None,
) -> Iterator[tuple[NpzFile, Callable[[str], TrajectoryFileError]]]:
    """Open an ``.npz`` archive for reading: ``(archive, fail)``, where ``fail(reason)``
    builds the :class:`~pidpbc_pin.errors.TrajectoryFileError` to raise.

    A missing file, a file that is not a zip archive, a truncated or corrupt archive, one
    holding pickled objects, or one without the ``required`` members raises
    ``TrajectoryFileError`` naming the file and the reason (never ``BadZipFile``,
    ``EOFError``, ``KeyError``, ``MemoryError``...). The sizes it declares are checked
    first (:func:`check_npz_sizes`, at most ``max_bytes``, default :data:`MAX_NPZ_BYTES`).
    """
    text = _path_text(path, argument)
    if max_bytes is None:
        max_bytes = MAX_NPZ_BYTES
    elif isinstance(max_bytes, bool) or not isinstance(max_bytes, int) or max_bytes <= 0:
        raise ConfigurationError(f"max_bytes must be a positive int, got {max_bytes!r}")
    fail = functools.partial(TrajectoryFileError, text)  # fail(reason): the error to raise

    broken = (*_BROKEN_ARCHIVE, KeyError)
    if not os.path.isfile(text):
        raise fail("no such file" if not os.path.exists(text) else "not a file")
    with open(text, "rb") as f:
        if f.read(6) == b"\x93NUMPY":
            raise fail("a single .npy array, not an .npz archive")
    check_npz_sizes(text, max_bytes, fail)
    try:
        archive = np.load(text, allow_pickle=False)
    except broken as exc:
        raise fail(f"not an .npz archive ({exc})") from exc
    with archive:  # a zip archive (checked above): an NpzFile
        missing = [k for k in required if k not in archive.files]
        if missing:
            raise fail(
                "not written by Trajectory.save_npz: no member " + ", ".join(map(repr, missing))
            )
        try:
            yield archive, fail
        except MemoryError as exc:
            raise fail(f"not enough memory to load it ({exc or 'MemoryError'})") from exc
        except broken as exc:
            if isinstance(exc, ValueError) and "allow_pickle" in str(exc):
                raise fail("it holds pickled Python objects, which are not loaded") from exc
            raise fail(f"truncated or corrupt archive ({type(exc).__name__}: {exc})") from exc
