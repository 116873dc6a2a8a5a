"""Where a run's expert spent its effort: labels, steps driven and takeovers by the expert's phase, from D.

    python -m bench.effort data/franka_pick
    python -m bench.effort data/bench/franka_pick/RUN/data --models-dir data/bench/franka_pick/RUN/models
    python -m bench.effort --curves A.json,B.json --figure docs/results/effort.png   # the effort figure

With --curves it draws instead the effort figure: test success against the expert's labels, one
line per compared scheme, from the label curves of `bench.run --methods ... --compare ... --curves
... --json` (a scheme in several files is drawn from the first).

Reads the run's shards (checked against its manifest, as common.export does) and counts, per
phase of the task's expert at the stored state (common/story.py): the samples, those the expert
(or a person) drove alone, and the takeovers that began there, which under --ask-rate are the
robot's requests. A scheme that asks early in an episode and one that asks where the student
errs show apart here.
"""

from __future__ import annotations

import sys
from pathlib import Path

if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common.cli import quiet_interrupt

quiet_interrupt(__name__)  # Ctrl-C while the imports below load ends quietly

import json
from collections import Counter
from dataclasses import dataclass
from typing import Any

from bench.figures import plot_label_curve
from common.cli import arg, run_script
from common.dataset import DatasetError
from common.export import read_run
from common.fileio import check_writable, output_of
from common.story import ACTORS

PROG = "python -m bench.effort"
COUNTS = ("samples", "drove", "takeovers")


@dataclass
class Config:
    """Count a run's expert effort by phase, from its shards."""

    data_dir: str = arg("", "the run's data folder, of iter_NNN.pkl shards", positional="optional")
    models_dir: str = arg("", "the run's models folder, where its run.json is (empty: found beside the data folder)")
    curves: str = arg("", "instead: comparisons' JSON files with label curves, comma-separated (bench.run --json)")
    figure: str = arg("", "--curves: the PNG of the effort figure to draw")
    names: str = arg("", "--curves: the schemes' names in the figure, comma-separated, in the order printed")

    def __post_init__(self) -> None:
        if self.curves:
            if not self.figure:
                raise ValueError("--curves: give --figure, the PNG to draw")
            check_writable(self.figure, "--figure")
        elif not self.data_dir or not Path(self.data_dir).is_dir():
            raise ValueError(f"{self.data_dir or '(none)'}: no such data folder")


def effort_by_phase(shards: list[dict[str, Any]]) -> dict[str, Counter]:
    """Per count of COUNTS, its number per expert phase over the shards with a story ("none": no phase known)."""
    counted = {name: Counter() for name in COUNTS}
    drivers = [ACTORS.index("expert"), ACTORS.index("person")]
    for shard in shards:
        story = shard["story"]
        if story is None:
            continue
        columns = story["columns"]
        names = [story["phases"][k] if k >= 0 else "none" for k in columns["phase"].tolist()]
        masks = {"samples": [True] * len(names), "drove": [a in drivers for a in columns["actor"].tolist()]}
        masks["takeovers"] = columns["takes_over"].tolist()
        for name, mask in masks.items():
            counted[name].update(phase for phase, counts in zip(names, mask, strict=True) if counts)
    return counted


def effort_curves(paths: list[str]) -> dict[str, list[dict[str, Any]]]:
    """Each compared scheme's label curve, pooled over its seeds, from the first file that has it."""
    curves: dict[str, list[dict[str, Any]]] = {}
    for path in paths:
        try:
            compared = json.loads(Path(path).read_text())
        except (OSError, ValueError) as e:
            raise ValueError(f"{path}: not a comparison's JSON ({e})") from None
        for task in compared.values():
            if "curves" not in task:
                raise ValueError(f"{path}: no label curves (bench.run ... --curves PNG --json {path})")
            for label, rows in task["curves"].items():
                curves.setdefault(label, rows)
    return curves


def report(cfg: Config) -> None:
    if cfg.curves:
        curves = effort_curves(cfg.curves.split(","))
        for label, rows in curves.items():
            print(f"{label}: " + " ".join(f"{r['expert_labels']}:{r['success_rate']:.2f}" for r in rows))
        if cfg.names:
            names = cfg.names.split(",")
            if len(names) != len(curves):
                raise ValueError(f"--names: {len(names)} names for {len(curves)} schemes")
            curves = dict(zip(names, curves.values(), strict=True))
        with output_of("--figure", cfg.figure):
            plot_label_curve(curves, Path(cfg.figure), "test success against the expert's labels")
        print(f"wrote {cfg.figure}")
        return
    task, _, manifest_path, shards, _ = read_run(Path(cfg.data_dir), cfg.models_dir)
    counted = effort_by_phase(shards)
    phases = sorted(set().union(*counted.values()))
    print(f"{task.name} run of {manifest_path}: {len(shards)} iterations; the expert's effort by its phase")
    print(f"{'phase':<20}" + "".join(f"{name:>10}" for name in COUNTS))
    for phase in [*phases, "all"]:
        values = [sum(c.values()) if phase == "all" else c[phase] for c in counted.values()]
        print(f"{phase:<20}" + "".join(f"{v:>10}" for v in values))


def main() -> None:
    run_script(Config, __doc__.splitlines()[0], PROG, report, (ValueError, OSError, DatasetError))


if __name__ == "__main__":
    main()
