"""Atomic file writes: a reader sees the old file or the new one, never half of one."""

from __future__ import annotations

import contextlib
import os
import re
import stat
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO


def _umask() -> int:
    """The process's file-creation mask."""
    with contextlib.suppress(OSError):
        found = re.search(r"^Umask:\s*([0-7]+)$", Path("/proc/self/status").read_text(), re.MULTILINE)
        if found:
            return int(found.group(1), 8)
    # Elsewhere the mask can only be read by setting it, so it is set back at once.
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _mode_of_open(path: Path) -> int:
    """The permissions that open(path, "w") would leave: an existing file's own, else 0666 minus the umask."""
    try:
        return stat.S_IMODE(path.stat().st_mode)
    except FileNotFoundError:
        return 0o666 & ~_umask()


def atomic_write(path: str | Path, write: Callable[[BinaryIO], None]) -> None:
    """Write a file through a temporary sibling, fsync it, then rename it into place.

    The file gets the permissions that writing it with open() would give, not mkstemp's 0600.

    Args:
        path: destination file; its folder is created if missing. A symlink is followed: the
            file it points to is replaced, and the link stays.
        write: called with the open binary temporary file.
    """
    path = Path(os.path.realpath(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = _mode_of_open(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            # Some file systems refuse chmod; the data matters more than its mode.
            with contextlib.suppress(OSError):
                os.fchmod(f.fileno(), mode)
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Atomically replace `path` with `data`."""
    atomic_write(path, lambda f: f.write(data))


def check_writable(path: str | Path, flag: str) -> None:
    """Raise ValueError naming `flag` unless `path` can be written as a file: checked before any work is done.

    Its folder may be missing (atomic_write creates it), but the nearest existing ancestor must be a
    folder this process may write in.
    """
    target = Path(os.path.realpath(path))
    if target.is_dir():
        raise ValueError(f"{flag} {path}: is a folder")
    _check_creatable(target.parent, path, flag)
    if target.exists() and not os.access(target, os.W_OK):
        raise ValueError(f"{flag} {path}: permission denied")


def check_folder_writable(path: str | Path, flag: str) -> None:
    """Raise ValueError naming `flag` unless `path` is, or can be made, a folder this process may write in.

    Nothing is created: a command checks its output folders before any work, and a refused one
    leaves nothing behind.
    """
    _check_creatable(Path(os.path.realpath(path)), path, flag)


def _check_creatable(folder: Path, path: str | Path, flag: str) -> None:
    existing = folder
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise ValueError(f"{flag} {path}: {existing} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"{flag} {path}: permission denied")


@contextlib.contextmanager
def output_of(flag: str, path: str | Path) -> Iterator[None]:
    """Report an OSError of writing the output file `path` as a ValueError naming `flag` and `path`.

    atomic_write's errors name its temporary file, which the user never asked for.
    """
    try:
        yield
    except OSError as e:
        raise ValueError(f"{flag} {path}: cannot write it ({e.strerror or e})") from None


def missing_folders(*folders: Path) -> list[Path]:
    """The folders that creating `folders` would create, their parents included, each before its sub-folders."""
    missing: dict[Path, None] = {}
    for folder in folders:
        absolute = Path(os.path.abspath(folder))
        missing |= dict.fromkeys(reversed([p for p in (absolute, *absolute.parents) if not p.exists()]))
    return list(missing)
