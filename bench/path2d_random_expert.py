"""Success rate of the APF expert on random path2d worlds, and how often the env redraws a world.

    python -m bench.path2d_random_expert --episodes 200 --seed 0
    python -m bench.path2d_random_expert --episodes 200 --seed 0 --formula report

Episode k uses seed SEED + k, whose reset draws the world (`Path2DEnv(layout="random")`). A world
is redrawn when the goal circle would touch a square or no path leads from the start to the goal;
`info["layout_redraws"]` counts the worlds discarded before the one kept.
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

from common.rollout import evaluate
from path2d.expert import FORMULAS
from path2d.task import TASK


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200, help="number of episodes; episode k uses seed SEED + k")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    parser.add_argument("--formula", default="robust", choices=FORMULAS, help="expert field")
    args = parser.parse_args()
    env = TASK.make_env(layout="random")
    expert = TASK.make_expert(env, formula=args.formula)
    seeds = range(args.seed, args.seed + args.episodes)
    episodes = evaluate(env, TASK, lambda obs, info: expert(info), seeds)
    worlds = [env.reset(seed=s)[1] for s in seeds]  # the same worlds again, to describe them
    env.close()
    successes = sum(e.success for e in episodes)
    print(
        f"APF expert ({args.formula}), random layouts, seeds {seeds[0]}..{seeds[-1]}: "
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
