"""Sending what the process writes, C extensions included, to a file instead of its stdout and stderr."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator
from pathlib import Path


def _flush_all() -> None:
    """Write out what Python's streams and C's stdio hold, to wherever descriptors 1 and 2 now go."""
    sys.stdout.flush()
    sys.stderr.flush()
    ctypes.CDLL(None).fflush(None)  # C buffers its output when the streams are pipes or files


@contextlib.contextmanager
def redirected_output(path: str | Path = os.devnull) -> Iterator[None]:
    """Append what is written to file descriptors 1 and 2 meanwhile, by Python and by C code alike, to `path`.

    By default it is dropped: PyBullet prints its build time when imported and a start-up banner
    (argv[0]=...) at every connect, while stdout is this project's output and stderr its one-line
    errors. Given a file (its folder must exist), it keeps a whole run's output, as a log does.
    Python exceptions propagate as usual.
    """
    _flush_all()  # what was written before goes where it was meant to
    target = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    saved = [os.dup(1), os.dup(2)]
    try:
        os.dup2(target, 1)
        os.dup2(target, 2)
        try:
            yield
        finally:
            _flush_all()
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, target):
            os.close(fd)
