"""Files written whole or not at all, and the ``latest`` pointer of a directory of runs.

:func:`write_atomic` and :func:`atomic_path` write into a temporary file beside the target, flush and fsync it, then
move it over the target with ``os.replace`` (atomic on POSIX and Windows), so a crash or an exception leaves the
previous content of the target (if any) untouched. The temporary file is created with mode ``0o666`` minus the
umask, as ``open`` would (``0644`` by default, not ``tempfile.mkstemp``'s private ``0600``). Its name,
``.<target name>.<host>-<pid>-<token>.tmp<target suffix>``, tells which process wrote it: each write first removes the
temporary files of its target that a killed write left behind: this host's whose process is gone, those named as
``tempfile.mkstemp`` names them (``.<target name>.<8 characters>.tmp``, written by earlier versions, which no longer
write this target), and any older than :data:`STALE_TEMP_AGE_S`.

A ``latest`` pointer is a small text file holding the name of one directory beside it (``runs/teacher/latest``
holding ``20261222-134501``): a symbolic link needs privileges on Windows, a text file works on every OS.
:func:`resolve_latest` reads a path through it (``runs/teacher/latest/checkpoint.pt``).
"""

from __future__ import annotations

import os
import re
import secrets
import socket
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

__all__ = ["LATEST_NAME", "STALE_TEMP_AGE_S", "atomic_path", "resolve_latest", "write_atomic", "write_latest"]

LATEST_NAME = "latest"
"""File name of a directory's pointer to its newest entry."""
STALE_TEMP_AGE_S = 24 * 3600.0
"""Age [s] past which a temporary file of an atomic write counts as left behind whoever wrote it (another host's, or
one written before the names told their process)."""
_TEMP_MODE = 0o666  # minus the umask, as open() creates files
_TEMP_TAG = re.compile(r"^(?P<host>.*)-(?P<pid>\d+)-[0-9a-f]+$")
_MKSTEMP_TAG = re.compile(r"^[a-z0-9_]{8}$")  # tempfile's random names


def write_atomic(path: str | os.PathLike, write: Callable[[BinaryIO], object]) -> Path:
    """Write ``path`` through ``write(binary_file)`` atomically (see the module docstring). Returns the path."""
    with atomic_path(path) as temp:
        with open(temp, "wb") as file:
            write(file)
    return Path(path)


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A fresh temporary path beside ``path`` (same suffix) for a writer that opens files by name (USD, ONNX);
    when the block ends without an exception the file it wrote is fsynced and moved over ``path``, else removed.

    The temporary file exists (empty, mode ``0o666`` minus the umask) when the block starts.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_temps(path)
    host = re.sub(r"[^A-Za-z0-9_.]", "_", socket.gethostname()) or "host"
    temp = path.with_name(f".{path.name}.{host}-{os.getpid()}-{secrets.token_hex(4)}.tmp{path.suffix}")
    os.close(os.open(temp, os.O_CREAT | os.O_EXCL | os.O_WRONLY | getattr(os, "O_BINARY", 0), _TEMP_MODE))
    try:
        yield temp
        _fsync(temp, os.O_RDONLY | getattr(os, "O_BINARY", 0))
        os.replace(temp, path)
    except BaseException:
        temp.unlink(missing_ok=True)
        raise
    _fsync(path.parent)


def write_latest(directory: str | os.PathLike) -> Path:
    """Point ``<parent>/latest`` at ``directory`` (its name, one line), atomically. Returns the pointer's path."""
    directory = Path(directory)
    return write_atomic(directory.parent / LATEST_NAME, lambda f: f.write(f"{directory.name}\n".encode()))


def resolve_latest(path: str | os.PathLike) -> Path:
    """``path`` with every component that is a ``latest`` pointer file replaced by the directory it names.

    Raises:
        FileNotFoundError: if a pointer names a directory that does not exist.
    """
    path = Path(path)
    resolved, parts = (Path(path.anchor), path.parts[1:]) if path.is_absolute() else (Path(), path.parts)
    for part in parts:
        candidate = resolved / part
        if part == LATEST_NAME and candidate.is_file():
            target = candidate.read_text().strip()
            candidate = resolved / target
            if not target or not candidate.is_dir():
                raise FileNotFoundError(f"{resolved / part} points at {target!r}, which is not a directory beside it")
        resolved = candidate
    return resolved


def _remove_stale_temps(path: Path) -> None:
    """Remove the temporary files of ``path`` that interrupted writes left behind (see the module docstring)."""
    here = re.sub(r"[^A-Za-z0-9_.]", "_", socket.gethostname()) or "host"
    now = time.time()
    for temp in path.parent.glob(f".{path.name}.*.tmp*"):
        tag = temp.name[len(path.name) + 2:].split(".tmp", 1)[0]
        match = _TEMP_TAG.match(tag)
        try:
            stale = now - temp.stat().st_mtime > STALE_TEMP_AGE_S or bool(_MKSTEMP_TAG.match(tag))
            if match and match["host"] == here and not stale:
                stale = not _process_alive(int(match["pid"]))
            if stale:
                temp.unlink()
        except OSError:  # removed meanwhile, or not ours to remove
            continue


def _process_alive(pid: int) -> bool:
    """Whether process ``pid`` of this host runs (always true where that cannot be asked without side effects)."""
    if pid == os.getpid():
        return False  # our own earlier write, interrupted: no write of ours is in flight while we start another
    if os.name != "posix":
        return True  # os.kill on Windows terminates the process; age alone decides there
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, another user's
        return True
    return True


def _fsync(path: Path, flags: int = os.O_RDONLY) -> None:
    """Persist a file's content, or a directory's entries (the rename itself, on POSIX); a no-op where the path
    cannot be opened so (directories on Windows)."""
    try:
        descriptor = os.open(path, flags)
    except OSError:
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass
    finally:
        os.close(descriptor)
