"""The compounding-error figure: test success against the tower's height, for BC and for DAgger.

    python -m bench.compounding docs/results/franka_stack1.json,docs/results/franka_stack2.json,\
docs/results/franka_stack3.json --figure docs/results/franka_stack_compounding.png

Each JSON is what `bench.run --methods ... --json` wrote for one number of cubes (its --training
names `--cubes N`, or none for the default 3), with the same labels per cube. Per method, the
successes are pooled over its training seeds, with their Wilson 95% interval; the expert's line
is drawn beside them. It prints the table it draws.
"""

from __future__ import annotations

import sys
from pathlib import Path

if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common.cli import quiet_interrupt

quiet_interrupt(__name__)  # Ctrl-C while the imports below load ends quietly

import json
import re
from dataclasses import dataclass

from bench.stats import wilson_interval
from common.cli import arg, run_script
from common.fileio import check_writable, output_of
from common.plots import save_png, subplots
from franka_pick.stack import MAX_CUBES

PROG = "python -m bench.compounding"
CUBES = re.compile(r"--cubes[ =](\d+)")


@dataclass
class Config:
    """Draw success against the number of cubes from bench.run comparisons."""

    results: str = arg("", "the comparisons' JSON files, comma-separated, one per number of cubes", positional=True)
    figure: str = arg("", "the PNG to draw (empty: print the table only)")

    def __post_init__(self) -> None:
        if not self.results:
            raise ValueError("give the comparisons' JSON files")
        if self.figure:
            check_writable(self.figure, "--figure")


def points(path: str) -> tuple[int, dict[str, tuple[int, int]]]:
    """The number of cubes of one comparison, and per driver its pooled (successes, episodes) unpushed."""
    try:
        entry = json.loads(Path(path).read_text())["franka_pick"]
    except (OSError, ValueError, KeyError) as e:
        raise ValueError(f"{path}: not a bench.run comparison of franka_pick ({type(e).__name__})") from None
    found = CUBES.search(entry["training"])
    cubes = int(found.group(1)) if found else MAX_CUBES
    n = entry["test_episodes"]
    drivers = {"expert": (next(iter(entry["expert"].values()))["unpushed"], n)}
    for method, tests in entry["runs"].items():
        seeds = tests["unpushed"]
        drivers[method] = (sum(s["successes"] for s in seeds), sum(s["episodes"] for s in seeds))
    return cubes, drivers


def draw(cfg: Config) -> None:
    """Print the table and draw the figure."""
    table = dict(sorted(points(path) for path in cfg.results.split(",")))
    names = list(dict.fromkeys(name for drivers in table.values() for name in drivers))
    print(f"{'cubes':<6} " + " ".join(f"{name:<28}" for name in names))
    for cubes, drivers in table.items():
        cells = []
        for name in names:
            won, n = drivers.get(name, (0, 0))
            low, high = wilson_interval(won, n) if n else (0.0, 0.0)
            cells.append(f"{won}/{n} [{low:.2f}, {high:.2f}]" if n else "-")
        print(f"{cubes:<6} " + " ".join(f"{cell:<28}" for cell in cells))
    if not cfg.figure:
        return
    fig, (ax,) = subplots()
    for name in names:
        xs = [c for c, d in table.items() if name in d and d[name][1]]
        rates = [table[c][name][0] / table[c][name][1] for c in xs]
        intervals = [wilson_interval(*table[c][name]) for c in xs]
        (line,) = ax.plot(xs, rates, marker="o", label=name, linestyle="--" if name == "expert" else "-")
        ax.fill_between(xs, [lo for lo, _ in intervals], [hi for _, hi in intervals], color=line.get_color(), alpha=0.2)
    ax.set(xlabel="cubes in the tower", ylabel="test success rate", ylim=(-0.05, 1.05), xticks=list(table))
    ax.set_title("the tower: test success, equal labels per cube")
    ax.grid(True)
    ax.legend()
    with output_of("--figure", cfg.figure):
        save_png(fig, Path(cfg.figure))
    print(f"wrote {cfg.figure}")


def main() -> None:
    run_script(Config, __doc__.splitlines()[0], PROG, draw, (ValueError, OSError))


if __name__ == "__main__":
    main()
