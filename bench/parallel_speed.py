"""How much faster `bench.run --quick` is side by side than one run at a time, and that its numbers stay the same.

    python -m bench.parallel_speed                                  # --jobs 1, --jobs 2, --ray local
    python -m bench.parallel_speed --modes "--jobs 1;--jobs 2" --tasks path2d

Each mode is one call of `python -m bench.run --quick`, in a process of its own, with an empty
cache in a temporary folder, so that every mode trains and evaluates every run. The first mode is
the reference: for each mode it prints the wall time against the reference's, and whether
its results.json holds the same numbers (the timing fields aside), its checkpoints the same
weights and its shards the same bytes. The machine should be otherwise idle: the wall times are
what is measured.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

if __name__ == "__main__":  # run as a script, not imported: Ctrl-C while the imports load ends quietly
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # main() takes over
if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

import json
import os
import shlex
import subprocess
import tempfile
import time
from dataclasses import dataclass
from typing import Any

import torch

from bench.jobs import ROOT
from bench.tasks import TASKS
from common.cli import arg, guarded, parse_config

PROG = "python -m bench.parallel_speed"
# Besides the *_seconds fields, results.json fields that say how fast something ran or what an earlier call trained.
TIMING = ("steps_per_second", "resumed_after_iteration")


@dataclass
class Config:
    """Wall time and results of bench.run --quick, one run at a time against side by side."""

    modes: str = arg(
        "--jobs 1;--jobs 2;--ray local", "bench.run flags of each mode, separated by ';'; the first is the reference"
    )
    tasks: str = arg(",".join(TASKS), "bench.run --tasks")

    def __post_init__(self) -> None:
        if len(self.mode_flags) < 2:
            raise ValueError(f"--modes needs two or more modes separated by ';', got {self.modes!r}")

    @property
    def mode_flags(self) -> list[list[str]]:
        """Each mode's flags."""
        return [shlex.split(mode) for mode in self.modes.split(";") if mode.strip()]


def numbers(entry: dict[str, Any]) -> dict[str, Any]:
    """A results.json task entry without the call's own details and without timing fields."""

    def strip(x: Any) -> Any:
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if k not in TIMING and not k.endswith("_seconds")}
        return [strip(v) for v in x] if isinstance(x, list) else x

    return strip({k: v for k, v in entry.items() if k not in ("date", "command", "machine", "config")})


def _files(work: Path, *patterns: str) -> list[Path]:
    return sorted(p.relative_to(work) for pattern in patterns for p in work.rglob(pattern))


def run_differences(work: Path, other: Path) -> list[str]:
    """How two benchmark caches differ in their runs' weights and dataset shards; empty when they hold the same.

    Args:
        work, other: two --work-dir folders.

    Returns:
        One line per difference: a file only one holds, weights that differ, shard bytes that differ.
    """
    models, shards = (_files(work, "model_*.pth", "best.pth"), _files(work, "iter_*.pkl"))
    theirs = (_files(other, "model_*.pth", "best.pth"), _files(other, "iter_*.pkl"))
    differences = [f"{p}: in one cache only" for p in sorted(set(models + shards) ^ set(theirs[0] + theirs[1]))]
    for path in sorted(set(models) & set(theirs[0])):
        a, b = (torch.load(w / path, weights_only=True)["state_dict"] for w in (work, other))
        if a.keys() != b.keys() or not all(torch.equal(a[k], b[k]) for k in a):
            differences.append(f"{path}: other weights")
    differences += [
        f"{path}: other bytes"
        for path in sorted(set(shards) & set(theirs[1]))
        if (work / path).read_bytes() != (other / path).read_bytes()
    ]
    return differences


def quick(flags: list[str], tasks: str, folder: Path) -> tuple[float, dict[str, Any]]:
    """Run bench.run --quick with `flags` into `folder`: (its wall time, its results.json)."""
    command = [sys.executable, "-m", "bench.run", "--quick", "--tasks", tasks, "--work-dir", str(folder / "work")]
    command += ["--out", str(folder / "out"), *flags]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    start = time.monotonic()
    done = subprocess.run(command, capture_output=True, text=True, env=env)
    seconds = time.monotonic() - start
    if done.returncode:
        last = (done.stderr.strip() or done.stdout.strip() or "no output").splitlines()[-1]
        raise RuntimeError(f"{shlex.join(command[1:])} failed (exit code {done.returncode}): {last}")
    return seconds, json.loads((folder / "out" / "results.json").read_text())


def main(argv: list[str] | None = None) -> None:
    """Parse the command line (sys.argv when None), time each mode, print the comparison."""
    cfg = parse_config(Config, __doc__.splitlines()[0], argv, prog=PROG)
    with tempfile.TemporaryDirectory(prefix="parallel_speed_") as tmp:
        folders = [Path(tmp) / f"mode{k}" for k in range(len(cfg.mode_flags))]
        timed = []
        for flags, folder in zip(cfg.mode_flags, folders, strict=True):
            timed.append(quick(flags, cfg.tasks, folder))
            print(f"bench.run --quick --tasks {cfg.tasks} {shlex.join(flags)}: {timed[-1][0]:.1f} s", flush=True)
        (reference, results), first = timed[0], folders[0]
        print(f"\n{'mode':<20} {'wall s':>7} {'ratio':>6}  same numbers  same weights and shards")
        for flags, (seconds, other), folder in zip(cfg.mode_flags, timed, folders, strict=True):
            same = all(numbers(other["tasks"][t]) == numbers(results["tasks"][t]) for t in results["tasks"])
            differences = run_differences(first / "work", folder / "work")
            print(f"{shlex.join(flags):<20} {seconds:7.1f} {seconds / reference:6.2f}  {same!s:<12}  {not differences}")
            for line in differences[:5]:
                print(f"    {line}")
            if len(differences) > 5:
                print(f"    ... and {len(differences) - 5} more")


if __name__ == "__main__":
    guarded(main, (ValueError, OSError, RuntimeError), PROG)
