"""The process-level settings a training run makes, each in one place with its reason.

Nothing here runs at import: a run calls these when it starts, so importing any module of the
project leaves the process as it was.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import os
import time
from collections.abc import Iterator

import torch

# glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
# Larger than any buffer of a training step (a minibatch, an activation, a gradient), so that they
# come from the heap and are reused step after step, instead of being mapped, faulted in page by
# page and unmapped again every time: that cost a path2d run about a fifth of its wall time.
_MMAP_THRESHOLD = 64 << 20
# Free memory at the heap's top is kept up to this much between steps, for the same reason; the
# trim after each iteration (release_memory) still hands the iteration's leftovers back.
_TRIM_THRESHOLD = 128 << 20


def tune_thread() -> None:
    """Flush denormal floats to zero in this thread: denormal activations early in training slow CPU
    kernels several-fold. Results depend on it, so every thread that trains or validates sets it."""
    torch.set_flush_denormal(True)


class OtherLoad:
    """How many cores other processes kept busy since the last reading (Linux's /proc/stat; 0 elsewhere).

    The machine's busy time less this process's own, over the wall time between readings.
    """

    def __init__(self) -> None:
        self._last = _busy_seconds()

    def cores(self) -> float:
        """The cores others used since the last call (or since this was made), and start a new reading."""
        now = _busy_seconds()
        (machine, own, wall), (machine0, own0, wall0) = now, self._last
        self._last = now
        if machine is None or machine0 is None or wall <= wall0:
            return 0.0
        return max(0.0, (machine - machine0 - (own - own0)) / (wall - wall0))


def _busy_seconds() -> tuple[float | None, float, float]:
    """(the machine's busy CPU seconds, or None without /proc/stat; this process's; the wall clock)."""
    own = os.times()
    try:
        with open("/proc/stat", "rb") as stat:
            fields = [int(v) for v in stat.readline().split()[1:8]]
    except (OSError, ValueError):
        return None, own.user + own.system, time.monotonic()
    user, nice, system, _idle, _iowait, irq, softirq = fields
    ticks = user + nice + system + irq + softirq
    return ticks / os.sysconf("SC_CLK_TCK"), own.user + own.system, time.monotonic()


def training_threads(load: OtherLoad, threads: int) -> contextlib.AbstractContextManager[int]:
    """Train with `threads` torch threads less the cores other processes kept busy since the last training.

    Torch splits each operation evenly among its threads and waits for the last: a thread that
    shares its core with another process stalls them all, so two threads beside one busy process
    were slower than one. Only while OMP_NUM_THREADS is unset: a count given is kept, and with it
    results that repeat bit for bit (they depend on the thread count). Yields the count used.
    """
    busy = 0 if "OMP_NUM_THREADS" in os.environ else round(load.cores())
    return torch_threads(max(1, threads - busy))


def run_threads(env_processes: bool) -> contextlib.AbstractContextManager[int]:
    """Train with one torch thread while env processes play beside the run, unless OMP_NUM_THREADS
    says otherwise; restore the thread count after.

    The env processes need the other cores: two training threads beside them gained nothing
    (docs/studies/franka_wall_time.md, "One thread beside env processes").
    """
    one = env_processes and "OMP_NUM_THREADS" not in os.environ
    return torch_threads(1 if one else torch.get_num_threads())


def acting_threads() -> contextlib.AbstractContextManager[int]:
    """Play episodes with one torch thread, restoring the thread count after.

    One image per step is too little work to split among threads: with torch's default of a thread
    per core, waking the pool at every step cost more than it saved (docs/studies/franka_wall_time.md,
    "Acting with one thread"). Training keeps the run's threads.
    """
    return torch_threads(1)


@contextlib.contextmanager
def torch_threads(count: int) -> Iterator[int]:
    """Run torch in this process with `count` threads for a while; yields `count`."""
    saved = torch.get_num_threads()
    torch.set_num_threads(count)
    try:
        yield count
    finally:
        torch.set_num_threads(saved)


def keep_heap() -> None:
    """Let glibc keep and reuse the memory of a step's large buffers (see _MMAP_THRESHOLD; glibc only).

    It changes where memory comes from, never a computed value.
    """
    libc = _libc()
    if libc is not None and hasattr(libc, "mallopt"):
        libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD)
        libc.mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD)


def release_memory() -> None:
    """Hand the memory freed during an iteration back to the OS (glibc only; a no-op elsewhere).

    The large short-lived buffers of an iteration (checkpoints, validation batches) fragment the
    heap, and a process that never trimmed grew several times faster than D.
    """
    libc = _libc()
    if libc is not None and hasattr(libc, "malloc_trim"):
        libc.malloc_trim(0)


@functools.cache
def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")  # runs ldconfig: once per process
    return ctypes.CDLL(name) if name else None
