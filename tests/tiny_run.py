"""Path2d training runs small enough for a test: seconds, not minutes."""

from path2d.dagger_path2d import Config

TINY_FLAGS = ["--steps-per-iter", "40", "--batch-size", "16", "--val-episodes", "2", "--image-size", "32"]
TINY_FLAGS += ["--device", "cpu"]


def tiny_config(run_dir, **overrides):
    """The same run as TINY_FLAGS, 2 iterations of 15 steps, with its files in run_dir/models and run_dir/data."""
    settings = dict(
        iterations=2,
        steps_per_iter=40,
        train_steps=15,
        batch_size=16,
        val_episodes=2,
        image_size=32,
        models_dir=str(run_dir / "models"),
        data_dir=str(run_dir / "data"),
        device="cpu",
    )
    return Config(**(settings | overrides))
