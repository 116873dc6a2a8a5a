"""Shared body of every task's replay and demo_expert scripts: run seeded episodes, report them."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from common.checkpoint import CheckpointError, load_policy
from common.cli import SEED_LIMIT, arg, check_choices, check_range, run_script
from common.env_pool import EnvPool
from common.fileio import atomic_write_bytes, check_writable, output_of
from common.plots import plot_error_curves
from common.process import acting_threads
from common.rollout import Actor, evaluate, expert_actor, policy_actor, resolve_device, run_episode, summarize
from common.task import Breakdown, Episode, Task


@dataclass
class EpisodesConfig:
    """Which episodes to run and what to record."""

    episodes: int = arg(15, "number of episodes; episode k uses seed SEED + k")
    seed: int = arg(0, "seed of the first episode")
    plot: str = arg("", "write the error curves of every episode to this PNG")
    video: str = arg("", "record all episodes to this GIF")
    render: str = arg("none", "human: show a window (needs a display)", choices=("none", "human"))
    json: str = arg("", "write the results to this JSON file")
    num_envs: int = arg(
        0, "play the episodes in this many env processes (about the free cores; see common/env_pool.py); 0: here"
    )
    breakdown: bool = arg(False, "sort the failed episodes by what went wrong, for a task that knows how")
    action_noise: float = arg(
        0.0,
        "std of Gaussian noise added to every executed action, as a fraction of its bound (seeded by --seed): "
        "it drives the robot off the driver's own path, as a student's actions do under DAgger",
    )

    def __post_init__(self) -> None:
        check_range(self, 1, 1_000_000, "episodes")
        check_range(self, 0, 1, "action_noise")
        check_range(self, 0, 64, "num_envs")
        check_range(self, 0, SEED_LIMIT - self.episodes, "seed")
        check_choices(self)
        if self.video and self.render == "human":
            raise ValueError("--video records offscreen frames and --render human shows a window: choose one")
        if self.num_envs > 0 and self.render == "human":
            raise ValueError("--render human shows a window of this process: use it with --num-envs 0")
        if self.num_envs > 0 and (self.breakdown or self.action_noise):
            # --action-noise: one noise stream runs through the episodes in order, as they play in one env.
            raise ValueError("--breakdown and --action-noise play the episodes in this process: use --num-envs 0")
        if self.video and not self.video.lower().endswith(".gif"):
            raise ValueError(f"--video must name a .gif file, got {self.video!r}")
        if self.plot and not self.plot.lower().endswith(".png"):
            raise ValueError(f"--plot must name a .png file, got {self.plot!r}")


@dataclass
class DemoConfig(EpisodesConfig):
    """Let a task's expert drive; each task's demo_expert script says how to build its env and expert."""

    def label(self) -> str:
        """What drives, for messages and the JSON's "model"."""
        raise NotImplementedError

    def env_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of the task's make_env."""
        raise NotImplementedError

    def expert_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of the task's make_expert."""
        return {}


def demo_main(task: Task, config: type[DemoConfig], description: str, prog: str) -> None:
    """The whole demo_expert script: parse a DemoConfig and play its episodes with the expert acting.

    Args:
        task: the task.
        config: the task's DemoConfig subclass.
        description: the script's --help line.
        prog: the script's name in messages.
    """

    def demo(cfg: DemoConfig) -> None:
        def make_actor(env: gym.Env) -> Actor:
            return expert_actor(task.make_expert(env, **cfg.expert_kwargs()))

        play(task, cfg.env_kwargs(), make_actor, cfg, label=cfg.label())

    run_script(config, description, prog, demo, (ValueError, OSError, RuntimeError))


@dataclass
class ReplayConfig(EpisodesConfig):
    """Replay a checkpoint."""

    model: str = arg("", "checkpoint file (model_N.pth, best.pth, pretrained.pth)", positional=True)
    device: str = arg("auto", "torch device: auto, cpu, cuda")

    def env_overrides(self) -> dict[str, Any]:
        """Env settings to use instead of the checkpoint's (a task's replay adds flags for them)."""
        return {}


def replay_main(task: Task, description: str, prog: str, config: type[ReplayConfig] = ReplayConfig) -> None:
    """The whole replay script: parse a ReplayConfig, load the checkpoint, play its episodes.

    Args:
        task: the task.
        description: the script's --help line.
        prog: the script's name in messages.
        config: ReplayConfig or a task's subclass with flags for cfg.env_overrides().
    """

    def replay(cfg: ReplayConfig) -> None:
        policy, ckpt = load_policy(cfg.model, task)
        device = resolve_device(cfg.device)
        policy.to(device)
        env_kwargs = {**ckpt["env"], **cfg.env_overrides()}

        def make_actor(env: gym.Env) -> Actor:
            try:
                with torch.no_grad():
                    policy.eval()(torch.zeros((1, *env.observation_space.shape), dtype=torch.uint8, device=device))
            except RuntimeError:
                shape = env.observation_space.shape
                raise CheckpointError(
                    f"{cfg.model}: its env settings give {shape} images, which its weights do not take"
                ) from None
            return policy_actor(policy, device)

        play(task, env_kwargs, make_actor, cfg, label=cfg.model)

    run_script(config, description, prog, replay, (CheckpointError, ValueError, OSError, RuntimeError))


def play(
    task: Task,
    env_kwargs: dict[str, Any],
    make_actor: Callable[[gym.Env], Actor],
    cfg: EpisodesConfig,
    label: str,
) -> dict[str, Any]:
    """Run cfg.episodes seeded episodes, print them, and write the requested plot, video and JSON.

    Args:
        task: the task.
        env_kwargs: how to build the env (a checkpoint's, for a policy).
        make_actor: builds the actor for the env.
        cfg: episodes and outputs.
        label: what acts, for messages and the JSON's "model".

    Returns:
        The results dict that --json writes.
    """
    for flag, path in (("--json", cfg.json), ("--plot", cfg.plot), ("--video", cfg.video)):
        if path:
            check_writable(path, flag)
    render_mode = "human" if cfg.render == "human" else "rgb_array" if cfg.video else None
    try:
        env = task.make_env(**env_kwargs, render_mode=render_mode)
    except TypeError as e:  # a setting this env does not take
        raise ValueError(f"{label}: env settings {env_kwargs} do not fit {task.name}'s env ({e})") from None
    if cfg.breakdown and task.breakdown is None:
        raise ValueError(f"--breakdown: {task.name} names no kinds of failure beyond its outcomes")
    act = make_actor(env)
    if cfg.action_noise:
        act = with_noise(act, cfg.action_noise, env.action_space, np.random.default_rng(cfg.seed))
    breakdown = task.breakdown(env) if cfg.breakdown else None
    episodes = _play_episodes(task, env, {**env_kwargs, "render_mode": render_mode}, act, cfg, breakdown)
    env.close()
    result = _summary(episodes, cfg, label)
    if breakdown:
        lines, result["breakdown"] = breakdown.report()
        print("\n".join(lines))
    _write_outputs(task, episodes, result, cfg, label)
    return result


def _play_episodes(
    task: Task,
    env: gym.Env,
    env_kwargs: dict[str, Any],
    act: Actor,
    cfg: EpisodesConfig,
    breakdown: Breakdown | None,
) -> list[Episode]:
    """The episodes of seeds cfg.seed onwards: in env processes with --num-envs, else in `env` (the breakdown's)."""
    seeds = range(cfg.seed, cfg.seed + cfg.episodes)
    record = bool(cfg.plot or cfg.video)
    with acting_threads():
        if cfg.num_envs > 0:
            with EnvPool(task, env_kwargs, cfg.num_envs) as pool:
                return pool.evaluate(act, seeds, record=record)
        if breakdown is None:
            return evaluate(env, task, act, seeds, record=record)
        episodes = []
        for seed in seeds:
            episodes.append(run_episode(breakdown.env, task, act, seed, record, task.flags))
            breakdown.record(episodes[-1])
        return episodes


def _summary(episodes: list[Episode], cfg: EpisodesConfig, label: str) -> dict[str, Any]:
    """Print each episode and the totals; return what --json writes."""
    for ep in episodes:
        print(f"episode seed {ep.seed}: {ep.outcome}, {ep.length} steps, final error {ep.final_error:.3f}")
    stats = summarize(episodes)
    successes = sum(ep.success for ep in episodes)
    outcomes = {k: sum(ep.outcome == k for ep in episodes) for k in sorted({ep.outcome for ep in episodes})}
    print(
        f"{label}: {successes}/{len(episodes)} successes, mean final error {stats['mean_final_error']:.3f}, "
        f"outcomes {outcomes}"
    )
    return {
        "episodes": len(episodes),
        "successes": successes,
        "success_rate": stats["success_rate"],
        "final_errors": [ep.final_error for ep in episodes],
        "episode_lengths": [ep.length for ep in episodes],
        "outcomes": outcomes,
        "seed": cfg.seed,
        "model": label,
    }


def _write_outputs(
    task: Task, episodes: list[Episode], result: dict[str, Any], cfg: EpisodesConfig, label: str
) -> None:
    """Write the --json, --plot and --video that were asked for."""
    if cfg.json:
        with output_of("--json", cfg.json):
            atomic_write_bytes(cfg.json, (json.dumps(result, indent=2) + "\n").encode())
    if cfg.plot:
        with output_of("--plot", cfg.plot):
            plot_error_curves(episodes, cfg.plot, title=f"{task.name}: {label}", threshold=task.success_distance)
    if cfg.video:
        import imageio.v3 as iio

        frames = np.stack([f for ep in episodes for f in ep.frames])
        gif = iio.imwrite("<bytes>", frames, extension=".gif", duration=40, loop=0)
        with output_of("--video", cfg.video):
            atomic_write_bytes(cfg.video, gif)


def with_noise(act: Actor, std: float, space: gym.spaces.Box, rng: np.random.Generator) -> Actor:
    """`act` with Gaussian noise of `std` times the action bound added to each action, clipped to the bounds."""

    def noisy(obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        action = np.asarray(act(obs, info))
        return np.clip(action + rng.normal(0.0, std, action.shape) * space.high, space.low, space.high).astype(
            np.float32
        )

    return noisy
