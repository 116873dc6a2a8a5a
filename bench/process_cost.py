"""What a training command costs the machine: wall, user and kernel time, page faults and peak memory.

    python -m bench.process_cost                                    # path2d's default run, one thread
    python -m bench.process_cost --command "python -m franka_pick.dagger_franka --iterations 3"
    python -m bench.process_cost --roots .,../old-checkout          # the same command in two checkouts

Each root (a checkout of this project) runs the command once, one after the other, in a
subprocess with --models-dir and --data-dir in a fresh temporary folder and OMP_NUM_THREADS set
to --threads. The times and faults are that process's own and its env processes' (os.wait4);
the peak memory is the largest of one process. Minor page faults are the ones served without
disk: memory handed back to the OS and touched again.
"""

from __future__ import annotations

import sys
from pathlib import Path

if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common.cli import quiet_interrupt

quiet_interrupt(__name__)  # Ctrl-C while the imports below load ends quietly

import os
import shlex
import subprocess
import tempfile
import time
from dataclasses import dataclass

from common.cli import arg, check_minimum, guarded, parse_config

PROG = "python -m bench.process_cost"


@dataclass
class Config:
    """Wall, user and kernel time, page faults and peak memory of a training command."""

    command: str = arg("python -m path2d.dagger_path2d", "the training command, without --models-dir and --data-dir")
    roots: str = arg(".", "comma-separated checkouts to run it in, one after the other")
    threads: int = arg(1, "OMP_NUM_THREADS of the command")

    def __post_init__(self) -> None:
        check_minimum(self, 1, "threads")
        for root in self.root_list:
            if not (Path(root) / "common" / "dagger.py").is_file():
                raise ValueError(f"--roots: {root} is not a checkout of this project")

    @property
    def root_list(self) -> list[str]:
        return [root for root in self.roots.split(",") if root]


def measure(command: list[str], root: str, threads: int) -> dict[str, float]:
    """Run `command` in `root` with its files in a temporary folder; its wall, user, sys, faults and peak RSS."""
    with tempfile.TemporaryDirectory() as tmp:
        argv = [*command, "--models-dir", f"{tmp}/models", "--data-dir", f"{tmp}/data"]
        env = {**os.environ, "OMP_NUM_THREADS": str(threads), "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}
        with open(f"{tmp}/stderr", "w+b") as errors:  # a file, not a pipe, which a long log would fill
            start = time.perf_counter()
            child = subprocess.Popen(argv, cwd=root, env=env, stdout=subprocess.DEVNULL, stderr=errors)
            _, status, usage = os.wait4(child.pid, 0)
            wall = time.perf_counter() - start
            errors.seek(0)
            last = (errors.read().decode(errors="replace").strip().splitlines() or ["no message"])[-1]
        if os.waitstatus_to_exitcode(status) != 0:
            raise RuntimeError(f"{shlex.join(argv)} in {root} failed: {last}")
    return {
        "wall": wall,
        "user": usage.ru_utime,
        "sys": usage.ru_stime,
        "minor_faults": usage.ru_minflt,
        "peak_mib": usage.ru_maxrss / 1024,  # KiB on Linux
    }


def main() -> None:
    cfg = parse_config(Config, __doc__.splitlines()[0], prog=PROG)
    command = shlex.split(cfg.command)
    command[0] = sys.executable if command[0] == "python" else command[0]
    print(f"{cfg.command}, OMP_NUM_THREADS={cfg.threads}")
    header = ("root", "wall s", "user s", "sys s", "sys share", "minor faults", "peak MiB")
    print(f"{header[0]:<24} " + " ".join(f"{h:>{w}}" for h, w in zip(header[1:], (8, 8, 7, 9, 13, 9), strict=True)))
    for root in cfg.root_list:
        m = measure(command, root, cfg.threads)
        share = m["sys"] / (m["user"] + m["sys"])
        print(
            f"{root:<24} {m['wall']:8.1f} {m['user']:8.1f} {m['sys']:7.1f} {share:9.1%} "
            f"{m['minor_faults']:13,d} {m['peak_mib']:9.0f}"
        )


if __name__ == "__main__":
    guarded(main, (ValueError, OSError, RuntimeError), PROG)
