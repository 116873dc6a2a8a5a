"""Success rate of the APF expert on random path2d worlds, and how often the env redraws a world.

    python -m bench.path2d_random_expert --episodes 200 --seed 0
    python -m bench.path2d_random_expert --episodes 200 --seed 0 --formula report

Episode k uses seed SEED + k, whose reset draws the world (`Path2DEnv(layout_mode="random")`). A world
is redrawn when the goal circle would touch a square or no path leads from the start to the goal;
`info["layout_redraws"]` counts the worlds discarded before the one kept.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

if __name__ == "__main__":  # run as a script, not imported: Ctrl-C while the imports load ends quietly
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # main() takes over
if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from collections import Counter
from dataclasses import dataclass

import numpy as np

from common.cli import arg, parse_config
from common.rollout import evaluate, expert_actor
from path2d.expert import FORMULAS
from path2d.task import TASK

PROG = "python -m bench.path2d_random_expert"


@dataclass
class Config:
    """The APF expert on seeded random path2d worlds."""

    episodes: int = arg(200, "number of episodes; episode k uses seed SEED + k")
    seed: int = arg(0, "seed of the first episode")
    formula: str = arg("robust", "expert field: robust, or the report's formula as written", choices=FORMULAS)


def main() -> None:
    cfg = parse_config(Config, __doc__.splitlines()[0], prog=PROG)
    env = TASK.make_env(layout_mode="random")
    expert = TASK.make_expert(env, formula=cfg.formula)
    seeds = range(cfg.seed, cfg.seed + cfg.episodes)
    episodes = evaluate(env, TASK, expert_actor(expert), seeds)
    worlds = [env.reset(seed=s)[1] for s in seeds]  # the same worlds again, to describe them
    env.close()
    successes = sum(e.success for e in episodes)
    print(
        f"APF expert ({cfg.formula}), random layouts, seeds {seeds[0]}..{seeds[-1]}: "
        f"{successes}/{len(episodes)} successes ({successes / len(episodes):.1%})"
    )
    lengths = [e.length for e in episodes if e.success]
    if lengths:
        print(f"  steps to success: mean {np.mean(lengths):.1f}, max {max(lengths)} (episode limit {env.max_steps})")
    for outcome, count in Counter(e.outcome for e in episodes if not e.success).most_common():
        failed = [e.seed for e in episodes if e.outcome == outcome]
        print(f"  failed, {outcome}: {count} (seeds {', '.join(map(str, failed))})")
    counts = Counter(len(w["layout"].obstacles) for w in worlds)
    sizes = [rect[2] for w in worlds for rect in w["layout"].obstacles]
    print(f"  squares per world: {dict(sorted(counts.items()))}; sides {min(sizes):.1f} to {max(sizes):.1f}")
    redraws = [w["layout_redraws"] for w in worlds]
    print(
        f"  worlds discarded: {sum(redraws)} for {len(worlds)} kept "
        f"({sum(redraws) / (sum(redraws) + len(worlds)):.1%} of all drawn); "
        f"{sum(r > 0 for r in redraws)} resets needed a redraw, at most {max(redraws)}"
    )


if __name__ == "__main__":
    main()
