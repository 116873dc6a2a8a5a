"""Sending what the process writes, C extensions included, to a file instead of its stdout and stderr."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def redirected_output(path: str | Path = os.devnull) -> Iterator[None]:
    """Append what is written to file descriptors 1 and 2 meanwhile, by Python and by C code alike, to `path`.

    By default it is dropped: PyBullet prints its build time when imported and a start-up banner
    (argv[0]=...) at every connect, while stdout is this project's output and stderr its one-line
    errors. A Ray task sends a run's whole output to its log. Python exceptions propagate as usual.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    target = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.dup2(target, 1)
        os.dup2(target, 2)
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        ctypes.CDLL(None).fflush(None)  # C's stdio buffers still hold text when the streams are pipes or files
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, target):
            os.close(fd)
