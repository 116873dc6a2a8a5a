"""Whether two benchmark calls trained the same runs: their caches' weights and shards."""

from pathlib import Path
from typing import NamedTuple

import torch


def _files(work: Path, *patterns: str) -> list[Path]:
    """The runs' files, TASK/RUN/{models,data}/..., not the benchmark's own (such as the expert's states)."""
    found = (p.relative_to(work) for pattern in patterns for p in work.rglob(pattern))
    return sorted(p for p in found if len(p.parts) > 3 and p.parts[2] in ("models", "data"))


def run_differences(work: Path, other: Path, others_only: bool = False) -> list[str]:
    """How two --work-dir caches differ: one line per file only one holds, weights or shard bytes that differ.

    With `others_only`, only the runs that `other` holds are compared: `work` may hold more.
    """
    models, shards = (_files(work, "model_*.pth", "best.pth"), _files(work, "iter_*.pkl"))
    theirs = (_files(other, "model_*.pth", "best.pth"), _files(other, "iter_*.pkl"))
    if others_only:
        runs = {p.parts[:2] for p in theirs[0] + theirs[1]}
        models, shards = ([p for p in files if p.parts[:2] in runs] for files in (models, shards))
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


class QuickBench(NamedTuple):
    """One call of bench.run --quick --tasks path2d --jobs 2 (see `quick_bench`)."""

    folder: Path  # its --out is folder/out, its --work-dir folder/work
    printed: str  # what it printed on stdout
    results: dict  # its results.json, which held an earlier franka_pick entry before the call

    @property
    def entry(self) -> dict:
        return self.results["tasks"]["path2d"]


EARLIER_FRANKA = {"date": "earlier", "command": "python -m bench.run --tasks franka_pick", "methods": {}}
