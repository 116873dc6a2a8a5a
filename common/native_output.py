"""Silencing what C extensions print straight to the process's stdout and stderr."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator


@contextlib.contextmanager
def quiet_native_output() -> Iterator[None]:
    """Send what C code writes to file descriptors 1 and 2 meanwhile to /dev/null.

    PyBullet prints its build time when imported and a start-up banner (argv[0]=...) at every
    connect; stdout is this project's output and stderr its one-line errors. Python exceptions
    still propagate as usual.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        ctypes.CDLL(None).fflush(None)  # C's stdio buffers still hold text when the streams are pipes or files
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)
