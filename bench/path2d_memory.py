"""Peak memory of path2d DAgger runs of growing length, against the size of their dataset.

    python -m bench.path2d_memory                       # 10, 25 and 50 iterations of 1000 steps
    python -m bench.path2d_memory --iterations 10,20 --steps-per-iter 500

Each run is a subprocess of `python -m path2d.dagger_path2d` with a small training budget (the
dataset, not the network, is what grows), in a temporary folder, and reports its own peak RSS.
The last column is the growth of peak RSS since the first run over the growth of the dataset:
1 means memory grows exactly with the data, which D holds once (one array per iteration, never
concatenated).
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
import subprocess
import tempfile
from dataclasses import dataclass

from common.cli import arg, parse_config

PROG = "python -m bench.path2d_memory"

# Runs the training script in a child that reports its own peak RSS (KiB on Linux) when it ends.
_CHILD = (
    "import resource, runpy, sys\n"
    "sys.argv = ['dagger_path2d', *sys.argv[1:]]\n"
    "try:\n"
    "    runpy.run_module('path2d.dagger_path2d', run_name='__main__')\n"
    "finally:\n"
    "    print('peak_kib', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)\n"
)


@dataclass
class Config:
    """Peak memory of path2d DAgger runs against their dataset size."""

    iterations: str = arg("10,25,50", "comma-separated run lengths, in iterations")
    steps_per_iter: int = arg(1000, "samples added per iteration")

    def __post_init__(self) -> None:
        if not all(n.strip().isdecimal() and int(n) >= 1 for n in self.iterations.split(",")):
            raise ValueError(f"--iterations must be comma-separated integers >= 1, got {self.iterations!r}")

    @property
    def run_lengths(self) -> list[int]:
        """The run lengths asked for, shortest first."""
        return sorted(int(n) for n in self.iterations.split(","))


def peak_rss_of_run(iterations: int, steps: int, folder: Path) -> tuple[int, int, int]:
    """Run one DAgger job; return (its peak RSS in bytes, dataset bytes, dataset samples)."""
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            _CHILD,
            "--iterations",
            str(iterations),
            "--steps-per-iter",
            str(steps),
            "--train-steps",
            "20",
            "--val-episodes",
            "2",
            "--no-progress",
            "--device",
            "cpu",
            "--models-dir",
            str(folder / "models"),
            "--data-dir",
            str(folder / "data"),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    peak_kib = int(out.stderr.split("peak_kib")[-1])
    last = json.loads((folder / "models" / "metrics.jsonl").read_text().splitlines()[-1])
    return peak_kib * 1024, last["dataset_bytes"], last["dataset_samples"]


def main() -> None:
    cfg = parse_config(Config, __doc__.splitlines()[0], prog=PROG)
    print(f"{'iterations':>10} {'samples':>8} {'dataset MB':>11} {'peak RSS MB':>12} {'RSS growth / data growth':>25}")
    first = None
    for n in cfg.run_lengths:
        with tempfile.TemporaryDirectory() as tmp:
            rss, data, samples = peak_rss_of_run(n, cfg.steps_per_iter, Path(tmp))
        ratio = "" if first is None else f"{(rss - first[0]) / (data - first[1]):.2f}"
        first = first or (rss, data)
        print(f"{n:>10} {samples:>8} {data / 1e6:>11.1f} {rss / 1e6:>12.1f} {ratio:>25}")


if __name__ == "__main__":
    main()
