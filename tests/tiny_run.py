"""The flags of a path2d training run small enough for a test: seconds, not minutes."""

TINY_FLAGS = ["--steps-per-iter", "40", "--batch-size", "16", "--val-episodes", "2", "--image-size", "32"]
TINY_FLAGS += ["--no-progress", "--device", "cpu"]
