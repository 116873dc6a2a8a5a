"""2D path planning from pixels: a potential-field expert teaches a CNN by DAgger."""

import gymnasium as gym

gym.register(id="Path2D-v0", entry_point="path2d.env:Path2DEnv")
