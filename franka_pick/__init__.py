"""Franka pick-and-place from pixels: a state-machine expert teaches a CNN by DAgger."""

import gymnasium as gym

gym.register(id="FrankaPick-v0", entry_point="franka_pick.task:make_env")
