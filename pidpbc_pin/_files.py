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
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from typing import IO, TYPE_CHECKING, Literal, TypeAlias, overload

from .errors import ConfigurationError

if TYPE_CHECKING:
    from numpy.lib.npyio import NpzFile

    from .errors import TrajectoryFileError

#: A file path as the writers and readers take it (anything else is refused at run time).
StrPath: TypeAlias = "str | os.PathLike[str]"

__all__ = ["atomic_path", "atomic_write", "check_output_path", "read_npz"]

_MODES = ("w", "wb")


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


def check_output_path(path: object, argument: str = "path", *, create_parents: bool = False) -> str:
    """Validate a file path to be written; returns it as a string.

    Args:
        path: a ``str`` or ``os.PathLike`` naming a file.
        argument: the argument's name, for the message.
        create_parents: create missing parent folders (else a missing folder is an error).

    Raises:
        ConfigurationError: not a path, empty, an existing folder, or a folder that is
            missing (and not to be created), cannot be created, or is not writable.
    """
    if isinstance(path, bool) or not isinstance(path, (str, os.PathLike)):
        raise ConfigurationError(
            f"{argument} must be a file path (str or os.PathLike), got {type(path).__name__} "
            f"{path!r}"
        )
    text = os.fspath(path)
    if not isinstance(text, str):
        raise ConfigurationError(f"{argument} must be a text path, got bytes {text!r}")
    if not text.strip():
        raise ConfigurationError(f"{argument} is empty ({text!r}); give a file path")
    if "\0" in text:
        raise ConfigurationError(f"{argument} contains a NUL character: {text!r}")
    if os.path.isdir(text):
        raise ConfigurationError(f"{argument} = {text!r} is a folder; give a file path")
    parent = os.path.dirname(os.path.abspath(text))
    if not os.path.isdir(parent):
        if os.path.exists(parent):
            raise ConfigurationError(
                f"{argument} = {text!r}: {parent!r} is a file, not a folder; accepted: a path "
                "inside a writable folder"
            )
        if not create_parents:
            raise ConfigurationError(
                f"{argument} = {text!r}: the folder {parent!r} does not exist; create it first"
            )
        try:
            os.makedirs(parent, exist_ok=True)
        except OSError as exc:
            raise ConfigurationError(
                f"{argument} = {text!r}: cannot create the folder {parent!r} "
                f"({exc.strerror or exc})"
            ) from exc
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigurationError(
            f"{argument} = {text!r}: the folder {parent!r} is not writable; accepted: a path "
            "inside a writable folder"
        )
    return text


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
def atomic_write(
    path: StrPath,
    mode: str = "w",
    *,
    argument: str = "path",
    create_parents: bool = False,
    encoding: str | None = "utf-8",
    newline: str | None = None,
) -> contextlib.AbstractContextManager[IO[str] | IO[bytes]]:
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
    return _atomic_write(path, mode, argument, create_parents, encoding, newline)


@contextlib.contextmanager
def _atomic_write(
    path: StrPath,
    mode: str,
    argument: str,
    create_parents: bool,
    encoding: str | None,
    newline: str | None,
) -> Iterator[IO[str] | IO[bytes]]:
    if mode not in _MODES:
        raise ConfigurationError(f"mode must be one of {_MODES}, got {mode!r}")
    target = check_output_path(path, argument, create_parents=create_parents)
    folder = os.path.dirname(os.path.abspath(target))
    try:
        fd, tmp = tempfile.mkstemp(
            dir=folder, prefix=f".{os.path.basename(target)}.", suffix=".tmp"
        )
    except OSError as exc:
        raise ConfigurationError(
            f"{argument} = {target!r}: cannot create a file in {folder!r} ({exc.strerror or exc})"
        ) from exc
    f: IO[str] | IO[bytes] | None = None
    try:
        os.chmod(tmp, _permissions(target))
        if mode == "wb":
            f = os.fdopen(fd, "wb")
        else:
            f = os.fdopen(fd, "w", encoding=encoding, newline=newline)
        with f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        if f is None:  # the descriptor was never handed to a file object
            with contextlib.suppress(OSError):
                os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_path(
    path: StrPath, *, argument: str = "path", create_parents: bool = False
) -> Iterator[str]:
    """A temporary path beside ``path`` (same suffix) for writers that insist on a file name;
    renamed onto ``path`` when the block succeeds, removed when it fails.

    ::

        with atomic_path("out/fig.png") as tmp:
            some_library.write(tmp)
    """
    target = check_output_path(path, argument, create_parents=create_parents)
    folder = os.path.dirname(os.path.abspath(target))
    base = os.path.basename(target)
    suffix = os.path.splitext(base)[1]
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{base}.", suffix=f".tmp{suffix}")
    except OSError as exc:
        raise ConfigurationError(
            f"{argument} = {target!r}: cannot create a file in {folder!r} ({exc.strerror or exc})"
        ) from exc
    os.close(fd)
    try:
        os.chmod(tmp, _permissions(target))
        yield tmp
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def read_npz(
    path: StrPath, argument: str = "path", *, required: tuple[str, ...] = ()
) -> Iterator[tuple[NpzFile, Callable[[str], TrajectoryFileError]]]:
    """Open an ``.npz`` archive for reading: ``(archive, fail)``, where ``fail(reason)``
    builds the :class:`~pidpbc_pin.errors.TrajectoryFileError` to raise.

    A missing file, a file that is not a zip archive, a truncated or corrupt archive, one
    holding pickled objects, or one without the ``required`` members raises
    ``TrajectoryFileError`` naming the file and the reason (never ``BadZipFile``,
    ``EOFError``, ``KeyError``...).
    """
    import zipfile
    import zlib

    import numpy as np

    from .errors import TrajectoryFileError

    if isinstance(path, bool) or not isinstance(path, (str, os.PathLike)):
        raise ConfigurationError(
            f"{argument} must be a file path (str or os.PathLike), got {type(path).__name__} "
            f"{path!r}"
        )
    text = os.fspath(path)

    def fail(reason: str) -> TrajectoryFileError:
        return TrajectoryFileError(str(text), reason)

    broken = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error)
    if not os.path.isfile(text):
        raise fail("no such file" if not os.path.exists(text) else "not a file")
    try:
        archive = np.load(text, allow_pickle=False)
    except broken as exc:
        raise fail(f"not an .npz archive ({exc})") from exc
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise fail("a single .npy array, not an .npz archive")
    with archive:
        missing = [k for k in required if k not in archive.files]
        if missing:
            raise fail(
                "not written by Trajectory.save_npz: no member " + ", ".join(map(repr, missing))
            )
        try:
            yield archive, fail
        except broken as exc:
            if isinstance(exc, ValueError) and "allow_pickle" in str(exc):
                raise fail("it holds pickled Python objects, which are not loaded") from exc
            raise fail(f"truncated or corrupt archive ({type(exc).__name__}: {exc})") from exc
