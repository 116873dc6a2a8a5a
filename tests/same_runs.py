"""Whether two benchmark calls gave the same: their numbers, and their caches' weights and shards."""

from pathlib import Path
from typing import Any, NamedTuple

import torch

# Besides the *_seconds fields, results.json fields that say how fast something ran or what an earlier call trained.
TIMING = ("steps_per_second", "resumed_after_iteration")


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
    """How two --work-dir caches differ: one line per file only one holds, weights or shard bytes that differ."""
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


class QuickBench(NamedTuple):
    """One call of bench.run --quick --tasks path2d --jobs 1 (see `quick_bench`)."""

    folder: Path  # its --out is folder/out, its --work-dir folder/work
    printed: str  # what it printed on stdout
    results: dict  # its results.json, which held an earlier franka_pick entry before the call

    @property
    def entry(self) -> dict:
        return self.results["tasks"]["path2d"]


EARLIER_FRANKA = {"date": "earlier", "command": "python -m bench.run --tasks franka_pick", "methods": {}}
