"""Path arguments, bounded reads and atomic writes, for the model files.

- :func:`path_or_file` accepts what Stable-Baselines3's ``save``/``load`` accept (a str, an
  ``os.PathLike`` or a binary file object) and refuses the rest with a ``TypeError``.
- :func:`open_regular_file` opens a path for reading only if it is a regular file (after following
  symlinks): a FIFO would block, and a device such as ``/dev/zero`` never ends;
  :func:`read_regular_file` reads one whole, up to a bound.
- :func:`write_atomically` writes beside the target and renames over it, so a link at the target's
  place is replaced, never followed. The temporary file's name holds the writer's PID and a hash of
  its host name (``.NAME.PID.HOSTRANDOM.tmp``, with a long NAME cut and hashed to fit 255 bytes),
  so that the next save of the same target on the same machine can remove the temporary files of
  writers that are gone (killed with SIGKILL, say) without touching those of a slow save still
  running, here or on another machine sharing the folder. A SIGTERM during the write removes the
  temporary file.
- :func:`open_for_writing` opens a file that is written as it goes (a log, a journal) without
  following a link: a link or special file is replaced, or refused when the file is appended to.
- :func:`real_folder` makes the folders an application writes below its output folder, refusing
  any that is a link, so that links planted in a cloned repository cannot send its files elsewhere.

This module depends on the standard library only.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import os
import pathlib
import re
import secrets
import signal
import socket
import stat
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any, BinaryIO

from tabular_sb3.common.checks import shown

__all__ = [
    "open_for_writing",
    "open_regular_file",
    "path_or_file",
    "read_regular_file",
    "real_folder",
    "remove_stale_temporaries",
    "write_atomically",
]

# The temporary file's token: 8 hex digits of the host, 8 random ones.
_HOST = hashlib.sha256(socket.gethostname().encode()).hexdigest()[:8]
_TOKEN = re.compile(r"[0-9a-f]{16}")
# File names have at most 255 bytes on the common file systems. The temporary's suffix,
# ".PID.TOKEN.tmp", takes at most 32 of them (a PID of up to 10 digits).
_MAX_NAME_BYTES = 255
_SUFFIX_BYTES = 1 + 10 + 1 + 16 + 4
_KINDS = (
    (stat.S_ISFIFO, "FIFO (named pipe)"),
    (stat.S_ISCHR, "character device"),
    (stat.S_ISBLK, "block device"),
    (stat.S_ISSOCK, "socket"),
)


def path_or_file(name: str, value: Any, mode: str) -> pathlib.Path | BinaryIO:
    """Check a ``path`` argument: a str or ``os.PathLike`` becomes a Path; a binary file is kept.

    :param name: the argument's name, for the message
    :param value: the argument
    :param mode: ``"r"`` (the file object must be readable) or ``"w"`` (writable)
    :return: the path, or the file object itself
    :raises TypeError: for anything else (None, a number, a text file, ...)
    :raises ValueError: for an empty path, or a file object closed or not open for ``mode``
    """
    if isinstance(value, (str, os.PathLike)):
        text = os.fsdecode(os.fspath(value))
        if not text:
            raise ValueError(f"{name} must not be empty")
        return pathlib.Path(text)
    if isinstance(value, io.TextIOBase):
        raise TypeError(f"{name} is a text file: open it in binary mode ('{mode}b')")
    method = "read" if mode == "r" else "write"
    if not callable(getattr(value, method, None)):
        raise TypeError(
            f"{name} must be a str, an os.PathLike or a binary file object, got {type(value).__name__} "
            f"{shown(value, 80)}"
        )
    if getattr(value, "closed", False):
        raise ValueError(f"{name} is a closed file")
    able = getattr(value, "readable" if mode == "r" else "writable", None)
    if callable(able) and not able():
        raise ValueError(f"{name} is a file object not open for {'reading' if mode == 'r' else 'writing'}")
    return value


def _kind_of(mode: int) -> str | None:
    return next((kind for test, kind in _KINDS if test(mode)), None)


def _link_text(path: pathlib.Path) -> str:
    try:
        return f"a symbolic link (to {os.readlink(path)})"
    except OSError:
        return "a symbolic link"


def _refuse_special(path: pathlib.Path, mode: int) -> None:
    if stat.S_ISDIR(mode):
        raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(path))
    if not stat.S_ISREG(mode):
        resolved = os.path.realpath(path)
        target = f" (a link to {resolved})" if resolved != os.path.abspath(path) else ""
        raise ValueError(
            f"{path}{target} is a {_kind_of(mode) or 'special file'}, not a regular file: refused before "
            "reading anything from it"
        )


def open_regular_file(path: pathlib.Path) -> BinaryIO:
    """Open ``path`` for reading in binary mode, if it is a regular file (symlinks followed).

    :param path: the path
    :return: the open file
    :raises IsADirectoryError: for a folder
    :raises ValueError: for a FIFO, a device or a socket, naming the path
    """
    _refuse_special(path, os.stat(path).st_mode)
    # O_NONBLOCK: if a FIFO took the file's place since the stat, opening it does not wait.
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    descriptor = os.open(path, flags)
    try:
        _refuse_special(path, os.fstat(descriptor).st_mode)
        if hasattr(os, "set_blocking"):
            os.set_blocking(descriptor, True)
        return os.fdopen(descriptor, "rb")
    except BaseException:
        os.close(descriptor)
        raise


def read_regular_file(path: pathlib.Path, limit: int) -> bytes:
    """The content of a regular file (:func:`open_regular_file`), if it holds at most ``limit`` bytes.

    :param path: the path
    :param limit: the most bytes read; a larger file is refused
    :raises ValueError: for a special file, or one larger than ``limit``, naming the path
    """
    with open_regular_file(path) as file:
        content = file.read(limit + 1)
    if len(content) > limit:
        raise ValueError(f"{path} holds more than {limit:,} bytes: refused before reading it all")
    return content


# ------------------------------------------------------------------------------ writing
def open_for_writing(path: pathlib.Path, append: bool = False) -> BinaryIO:
    """Open ``path`` for writing in binary mode, never through a symbolic link.

    For a file written from its start (the default), a link or a special file (FIFO, device,
    socket) at ``path`` is removed first, as :func:`write_atomically`'s rename would replace it:
    what it points to is left alone. For a file appended to, they are refused, since the content
    to append to is not there. Either way the file is opened with ``O_NOFOLLOW`` where the system
    has it, so a link planted in the meantime is refused rather than followed.

    :param path: the file
    :param append: append to the file (created if missing) instead of truncating it
    :return: the open file
    :raises IsADirectoryError: for a folder
    :raises ValueError: naming ``path``, for a link or a special file when appending
    """
    try:
        mode: int | None = os.lstat(path).st_mode
    except FileNotFoundError:
        mode = None
    if mode is not None and stat.S_ISDIR(mode):
        raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(path))
    if mode is not None and not stat.S_ISREG(mode):
        if append:
            raise ValueError(_not_writable(path, mode))
        os.unlink(path)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_APPEND if append else os.O_TRUNC)
    # O_NONBLOCK: a FIFO that took the file's place meanwhile makes open fail rather than wait.
    for name in ("O_NOFOLLOW", "O_NONBLOCK", "O_BINARY"):
        flags |= getattr(os, name, 0)
    try:
        descriptor = os.open(path, flags, 0o666)
    except OSError as error:
        if error.errno in (errno.ELOOP, errno.ENXIO):
            raise ValueError(_not_writable(path, os.lstat(path).st_mode)) from None
        raise
    try:
        mode = os.fstat(descriptor).st_mode
        if not stat.S_ISREG(mode):
            raise ValueError(_not_writable(path, mode))
        if hasattr(os, "set_blocking"):
            os.set_blocking(descriptor, True)
        return os.fdopen(descriptor, "ab" if append else "wb")
    except BaseException:
        os.close(descriptor)
        raise


def _not_writable(path: pathlib.Path, mode: int) -> str:
    kind = _link_text(path) if stat.S_ISLNK(mode) else f"a {_kind_of(mode) or 'special file'}"
    return f"{path} is {kind}, not a regular file: refused, so that nothing is written through it"


def real_folder(path: pathlib.Path, root: pathlib.Path | None = None, create: bool = True) -> pathlib.Path:
    """Make sure that ``path`` is a real folder, and the folders an application owns on its way.

    Those are the folders from ``root`` (the output folder) down to ``path``, and, when ``root`` is
    a relative path such as ``runs/compare/ENV_ID``, every folder of ``root`` too: they lie in the
    working folder, which may be a cloned repository. None of them may be a symbolic link, so
    that links planted there cannot send the application's files elsewhere. The folders above an
    absolute ``root`` are the user's choice, and may be links.

    :param path: the folder, at or below ``root``
    :param root: the output folder (default: ``path`` itself)
    :param create: create the missing folders; else only check the existing ones
    :return: ``path``
    :raises ValueError: naming the first folder that is a symbolic link (and where it points) or a file
    """
    root = path if root is None else root
    if not path.is_relative_to(root):
        raise ValueError(f"{path} does not lie in {root}")
    below = path.relative_to(root).parts
    owned = (
        [root]
        if root.is_absolute()
        else [pathlib.Path(*root.parts[:n]) for n in range(1, len(root.parts) + 1)]
    )
    owned += [root.joinpath(*below[:n]) for n in range(1, len(below) + 1)]
    for folder in owned:
        try:
            mode = os.lstat(folder).st_mode
        except FileNotFoundError:
            if not create:
                return path  # nothing exists below a missing folder
            folder.mkdir(parents=True, exist_ok=True)
            mode = os.lstat(folder).st_mode
        if stat.S_ISLNK(mode):
            raise ValueError(
                f"{folder} is {_link_text(folder)}: refused, so that nothing is written through it; "
                "remove the link, or give the folder it points to"
            )
        if not stat.S_ISDIR(mode):
            raise ValueError(f"{folder} is a file, not a folder")
    return path


def _temporary_prefix(name: str) -> str:
    """``.NAME.``; for a name too long to take the suffix, ``.CUT~HASH.``: a cut of NAME and 8 hex
    digits of its hash, so that the temporaries of two long names that start alike stay apart."""
    prefix = f".{name}."
    if len(os.fsencode(prefix)) + _SUFFIX_BYTES <= _MAX_NAME_BYTES:
        return prefix
    digest = hashlib.sha256(os.fsencode(name)).hexdigest()[:8]
    room = _MAX_NAME_BYTES - _SUFFIX_BYTES - len(f"..~{digest}")
    cut = name
    while len(os.fsencode(cut)) > room:  # cut whole characters, never inside one
        cut = cut[:-1]
    return f".{cut}~{digest}."


def _check_location(path: pathlib.Path) -> None:
    """Refuse a target that is a folder, or that lies below a file, before anything is written.

    A link is not its target: a link to a folder is replaced like any other."""
    if path.is_dir() and not path.is_symlink():
        raise IsADirectoryError(errno.EISDIR, "cannot save over a folder", str(path))
    for ancestor in path.parents:
        if ancestor.exists() or ancestor.is_symlink():
            if not ancestor.is_dir():
                raise NotADirectoryError(
                    errno.ENOTDIR, f"cannot save there: {ancestor} is a file, not a folder", str(path)
                )
            return


def _naming(error: OSError, path: pathlib.Path) -> OSError:
    """The same OS error, naming the target rather than a folder or the temporary file."""
    return type(error)(error.errno, f"cannot save to {path}: {error.strerror}", str(path))


def _writer_alive(pid: int) -> bool:
    if pid <= 0 or pid == os.getpid():
        return True  # our own temporaries belong to saves still running in other threads
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (OSError, OverflowError):
        return True  # another user's process, or no way to tell: leave its file alone
    return True


def remove_stale_temporaries(path: pathlib.Path) -> list[pathlib.Path]:
    """Remove the temporary files of ``path`` that earlier writers left behind when they died.

    Only files named as :func:`write_atomically` names them, for this target and by a writer on
    this host whose PID no longer runs. Nothing is removed on Windows, where probing a PID is not
    possible safely.

    :param path: the target file
    :return: the files removed
    """
    if sys.platform == "win32":
        return []
    prefix, removed = _temporary_prefix(path.name), []
    try:
        entries = list(os.scandir(path.parent))
    except OSError:
        return []
    for entry in entries:
        if not (entry.name.startswith(prefix) and entry.name.endswith(".tmp")):
            continue
        pid, _, token = entry.name[len(prefix) : -len(".tmp")].partition(".")
        if not (pid.isdigit() and _TOKEN.fullmatch(token) and token.startswith(_HOST)):
            continue
        if _writer_alive(int(pid)):
            continue
        with contextlib.suppress(OSError):  # another save may have removed it first
            if entry.is_file(follow_symlinks=False):
                os.unlink(entry.path)
                removed.append(pathlib.Path(entry.path))
    return removed


class _Terminated(BaseException):
    """Raised by the temporary SIGTERM handler, so that the write's cleanup runs."""


@contextlib.contextmanager
def _cleanup_on_sigterm() -> Iterator[None]:
    """Turn a SIGTERM into an exception while writing, then die of it as the default would.

    Only when SIGTERM has its default action and this is the main thread (where Python runs signal
    handlers); a program's own SIGTERM handler is left in charge.
    """
    if threading.current_thread() is not threading.main_thread() or (
        signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
    ):
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise _Terminated

    signal.signal(signal.SIGTERM, handler)
    try:
        yield
    except _Terminated:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)
        raise SystemExit(128 + signal.SIGTERM) from None  # if the signal is blocked
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def write_atomically(path: pathlib.Path, write: Callable[[BinaryIO], object]) -> None:
    """Write a file through ``write`` to a temporary file beside ``path``, then rename it over ``path``.

    The location is checked first (not a folder, not below a file); missing folders are created,
    as SB3 does. If anything fails, the previous file stays as it was and the temporary is removed.

    :param path: the target
    :param write: writes the whole content to the binary file it is given
    :raises OSError: (its subclass) naming ``path`` if the location cannot be written
    """
    _check_location(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise _naming(error, path) from None
    remove_stale_temporaries(path)
    temporary = path.with_name(
        f"{_temporary_prefix(path.name)}{os.getpid()}.{_HOST}{secrets.token_hex(4)}.tmp"
    )
    with _cleanup_on_sigterm():
        try:
            # Mode 0o666 lets the umask decide, as for a plain open(); mkstemp would force 0o600.
            flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
            descriptor = os.open(temporary, flags, 0o666)
        except OSError as error:
            raise _naming(error, path) from None
        try:
            with os.fdopen(descriptor, "wb") as file:
                write(file)
                file.flush()
                os.fsync(file.fileno())
            os.replace(temporary, path)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(temporary)
            raise
