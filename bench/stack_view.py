"""What the stack variant's policy sees: each body's grays, how much of the image the arm hides, and the views.

    python -m bench.stack_view --figure docs/franka_stack_views.png
    python -m bench.stack_view --model MODEL.pth --model-camera front_left --seeds 3   # on a student's states too

For each body in view at the starts of the first --seeds episodes it prints the 5th, 50th and
95th percentiles of its pixels' grays in the policy's image (read off PyBullet's segmentation
mask), under the stack's camera; so a reader can check that the cubes' shades stay apart from each
other and from the hand, the goal and the table. For each camera of CAMERAS it prints the robot's
share of the image over the expert's episodes and, with --model, over that checkpoint's: an arm
that fills the image leaves the policy nothing to act on. The camera does not change the physics,
so each episode is played once, under the stack's camera, and its actions are replayed under the
others. With --figure it draws, one row per camera, the images of one expert episode at its start,
twice while a cube is carried and at its end, and a last row of the camera in the hand. With
--step-cost it times an Adam step of the CNN on one view and on all of the stack's.
"""

from __future__ import annotations

import sys
from pathlib import Path

if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common.cli import quiet_interrupt

quiet_interrupt(__name__)  # Ctrl-C while the imports below load ends quietly

import time
from dataclasses import dataclass

import numpy as np
import torch

from common.checkpoint import load_policy
from common.cli import arg, check_range, guarded, parse_config
from common.fileio import atomic_write_bytes, check_writable, output_of
from common.image import to_grayscale
from common.process import torch_threads
from common.rollout import Actor, expert_actor, policy_actor
from franka_pick.env import Camera
from franka_pick.stack import MAX_CUBES, STACK_CAMERA, STACK_VIEWS, VIEWS, FrankaStackEnv
from franka_pick.task import TASK, make_env, make_expert

PROG = "python -m bench.stack_view"
FIGURE_STEPS = (50, 90)  # steps of the seed-0 episode shown between its start and its end
CAMERAS = {  # pick: the pick variant's, beyond the goal; front_left: the stack's first; side: the stack's
    "pick": Camera(),
    "front_left": Camera(target=(0.1, 0.0, 0.05), distance=0.5, yaw=-30.0, pitch=-40.0),
    "side": STACK_CAMERA,
}


@dataclass
class Config:
    """Print the stack's grays per body and the arm's share of each camera's image; draw the views."""

    cubes: int = arg(MAX_CUBES, "cubes in the tower")
    seeds: int = arg(5, "episodes the grays and the arm's share are read in, seeds 0..N-1")
    model: str = arg("", "also read the arm's share on the states this stack checkpoint drives to")
    model_camera: str = arg("side", "the camera --model was trained with", choices=tuple(CAMERAS))
    figure: str = arg("", "also draw one expert episode's images from every camera, the hand's last, into this PNG")
    step_cost: int = arg(0, "also time this many Adam steps of the stack's CNN, on one view and on all of its views")

    def __post_init__(self) -> None:
        check_range(self, 1, MAX_CUBES, "cubes")
        check_range(self, 1, 1000, "seeds")
        check_range(self, 0, 100_000, "step_cost")
        if self.figure:
            check_writable(self.figure, "--figure")


def body_grays(env: FrankaStackEnv, seeds: int) -> dict[str, np.ndarray]:
    """The 5th, 50th and 95th percentile gray of each body in the policy's image at the starts of `seeds` episodes."""
    pixels: dict[str, list[int]] = {}
    for seed in range(seeds):
        env.reset(seed=seed)
        names = {uid: name for name, uid in env.sim._bodies_idx.items()}  # the cubes are new bodies each episode
        rgb, mask = env.camera_image(env.image_size, bodies=True)
        gray = to_grayscale(rgb)[0]
        for uid in np.unique(mask[mask >= 0]):
            pixels.setdefault(names.get(int(uid), str(uid)), []).extend(gray[mask == uid].tolist())
    return {name: np.percentile(values, (5, 50, 95)) for name, values in sorted(pixels.items())}


def played_actions(cubes: int, act: Actor, seeds: int, camera: Camera) -> list[list[np.ndarray]]:
    """The actions `act` takes in the episodes of seeds 0..seeds-1, seeing through `camera`."""
    episodes = []
    env = make_env(variant="stack", cubes=cubes, camera=camera)
    for seed in range(seeds):
        obs, info = env.reset(seed=seed)
        actions = []
        for _ in range(env.max_steps):
            actions.append(act(obs, info))
            obs, _, terminated, truncated, info = env.step(actions[-1])
            if terminated or truncated:
                break
        episodes.append(actions)
    env.close()
    return episodes


def robot_share(cubes: int, camera: Camera, episodes: list[list[np.ndarray]]) -> np.ndarray:
    """The robot's share of `camera`'s image after every step of the episodes, their actions replayed."""
    env = make_env(variant="stack", cubes=cubes, camera=camera)
    shares = []
    for seed, actions in enumerate(episodes):
        env.reset(seed=seed)
        robot = env.sim._bodies_idx[env.robot.body_name]
        for action in actions:
            env.step(action)
            shares.append(float((env.camera_image(env.image_size, bodies=True)[1] == robot).mean()))
    env.close()
    return np.array(shares)


def episode_images(cubes: int, camera: Camera | None = None, view: int = 0) -> np.ndarray:
    """The seed-0 expert episode's images at its start, at FIGURE_STEPS and at its end, side by side.

    Args:
        cubes: cubes in the tower.
        camera: the fixed camera in the place of the observation's first; None: STACK_CAMERA.
        view: which of the observation's images (STACK_VIEWS) to show.
    """
    env = make_env(variant="stack", cubes=cubes, camera=camera)
    expert = make_expert(env)
    obs, info = env.reset(seed=0)
    frames = [obs]
    for step in range(env.max_steps):
        obs, _, terminated, truncated, info = env.step(expert(info))
        if step in FIGURE_STEPS:
            frames.append(obs)
        if terminated or truncated:
            break
    env.close()
    return np.concatenate([np.kron(frame[view], np.ones((3, 3), np.uint8)) for frame in [*frames, obs]], axis=1)


def print_robot_shares(cfg: Config) -> None:
    """Per camera and driver, the robot's share of the image: median, 90th percentile, steps over half."""
    env = make_env(variant="stack", cubes=cfg.cubes)
    drivers = {"expert": (expert_actor(make_expert(env)), STACK_CAMERA)}
    env.close()
    if cfg.model:
        student = policy_actor(load_policy(cfg.model, TASK)[0], torch.device("cpu"))
        drivers[f"the student, seeing through {cfg.model_camera}"] = (student, CAMERAS[cfg.model_camera])
    print(f"\nthe robot's share of the image, over the steps of seeds 0-{cfg.seeds - 1}:")
    for driver, (act, sees) in drivers.items():
        episodes = played_actions(cfg.cubes, act, cfg.seeds, sees)
        for name, camera in CAMERAS.items():
            share = robot_share(cfg.cubes, camera, episodes)
            print(
                f"{driver:<34} under {name:<10} median {np.median(share):.2f}  90%: {np.percentile(share, 90):.2f}  "
                f"steps over half: {(share > 0.5).mean():.2f} of {len(share)}"
            )


def step_seconds(views: int, steps: int, batch_size: int = 64) -> float:
    """Seconds per Adam step of the Franka CNN on minibatches of `views`-channel images, one thread."""
    from common.train import trainable

    torch.manual_seed(0)
    policy = TASK.make_policy(image_size=64, in_channels=views)
    optimizer = trainable(policy, torch.device("cpu"), 1e-4, "fp32")
    x = torch.randint(0, 256, (batch_size, views, 64, 64), dtype=torch.uint8)
    y = torch.zeros(batch_size, 4)
    with torch_threads(1):
        for step in range(steps + 5):  # 5 warm-up steps
            if step == 5:
                start = time.perf_counter()
            loss = torch.nn.functional.mse_loss(policy(x), y)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
    return (time.perf_counter() - start) / steps


def main(argv: list[str] | None = None) -> None:
    cfg = parse_config(Config, __doc__.splitlines()[0], argv, prog=PROG)
    env = make_env(variant="stack", cubes=cfg.cubes)
    print(f"grays in the stack's {env.image_size}x{env.image_size} image, starts of seeds 0-{cfg.seeds - 1}:")
    for name, (low, median, high) in body_grays(env, cfg.seeds).items():
        print(f"{name:<14} 5%: {low:5.0f}  median: {median:5.0f}  95%: {high:5.0f}")
    env.close()
    print_robot_shares(cfg)
    if cfg.step_cost:
        one, all_views = (step_seconds(views, cfg.step_cost) for views in (1, VIEWS))
        print(
            f"\nan Adam step on 64 images, one thread: 1 view {one * 1e3:.1f} ms, "
            f"{VIEWS} views {all_views * 1e3:.1f} ms"
        )
    if cfg.figure:
        import imageio.v3 as iio

        rows = [episode_images(cfg.cubes, camera) for camera in CAMERAS.values()]
        rows.append(episode_images(cfg.cubes, view=STACK_VIEWS.index("wrist")))
        with output_of("--figure", cfg.figure):
            atomic_write_bytes(cfg.figure, iio.imwrite("<bytes>", np.concatenate(rows, axis=0), extension=".png"))
        print(f"wrote {cfg.figure}")


if __name__ == "__main__":
    guarded(main, (ValueError, OSError), PROG)
