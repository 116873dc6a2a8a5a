"""What the stack variant's policy sees: each body's grays, and the episode's images from two cameras.

    python -m bench.stack_view --figure docs/franka_stack_views.png

For each body in view at the starts of the first --seeds episodes it prints the 5th, 50th and
95th percentiles of its pixels' grays in the policy's image (read off PyBullet's segmentation
mask), under the stack's camera; so a reader can check that the cubes' shades stay apart from each
other and from the hand, the goal and the table. With --figure it draws, for the pick variant's
camera (top row) and the stack's (bottom row), the images of one expert episode at its start,
twice while a cube is carried and at its end.
"""

from __future__ import annotations

import sys
from pathlib import Path

if not __package__:  # run as a file: import the project from the repository root, not this folder
    sys.path[0] = str(Path(__file__).resolve().parents[1])

from common.cli import quiet_interrupt

quiet_interrupt(__name__)  # Ctrl-C while the imports below load ends quietly

from dataclasses import dataclass

import numpy as np

from common.cli import arg, check_range, guarded, parse_config
from common.fileio import atomic_write_bytes, check_writable, output_of
from common.image import to_grayscale
from franka_pick.env import Camera
from franka_pick.stack import MAX_CUBES, FrankaStackEnv
from franka_pick.task import make_env, make_expert

PROG = "python -m bench.stack_view"
FIGURE_STEPS = (50, 90)  # steps of the seed-0 episode shown between its start and its end


@dataclass
class Config:
    """Print the stack's grays per body; draw its images from two cameras."""

    cubes: int = arg(MAX_CUBES, "cubes in the tower")
    seeds: int = arg(5, "episode starts the grays are read at, seeds 0..N-1")
    figure: str = arg("", "also draw one expert episode's images from both cameras into this PNG")

    def __post_init__(self) -> None:
        check_range(self, 1, MAX_CUBES, "cubes")
        check_range(self, 1, 1000, "seeds")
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


def episode_images(cubes: int, camera: Camera | None) -> np.ndarray:
    """The seed-0 expert episode's images at its start, at FIGURE_STEPS and at its end, side by side."""
    env = make_env(variant="stack", cubes=cubes, **({"camera": camera} if camera else {}))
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
    return np.concatenate([np.kron(frame[0], np.ones((3, 3), np.uint8)) for frame in [*frames, obs]], axis=1)


def main(argv: list[str] | None = None) -> None:
    cfg = parse_config(Config, __doc__.splitlines()[0], argv, prog=PROG)
    env = make_env(variant="stack", cubes=cfg.cubes)
    print(f"grays in the stack's {env.image_size}x{env.image_size} image, starts of seeds 0-{cfg.seeds - 1}:")
    for name, (low, median, high) in body_grays(env, cfg.seeds).items():
        print(f"{name:<14} 5%: {low:5.0f}  median: {median:5.0f}  95%: {high:5.0f}")
    env.close()
    if cfg.figure:
        import imageio.v3 as iio

        rows = [episode_images(cfg.cubes, camera) for camera in (Camera(), None)]
        with output_of("--figure", cfg.figure):
            atomic_write_bytes(cfg.figure, iio.imwrite("<bytes>", np.concatenate(rows, axis=0), extension=".png"))
        print(f"wrote {cfg.figure}")


if __name__ == "__main__":
    guarded(main, (ValueError, OSError), PROG)
