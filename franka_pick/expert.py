"""The privileged expert: a pick-and-place state machine on the true state.

Units are the env's: metres, one step 0.04 s. The action is panda-gym's end-effector control
(dx, dy, dz, gripper) in [-1, 1]: the arm aims `MAX_EE_STEP` * (dx, dy, dz) from where it is.

The phase is not remembered between calls but read off the state every time, because DAgger
asks the expert about states that the student, not the expert, produced:

    RELEASE_OBJECT  the cube is within the success radius of the goal: open the fingers and rise
                    (FrankaPickEnv ends the episode as the cube gets there);
    MOVE_TO_GOAL    the cube is held (both fingers touch it and it is within a cube's edge of
                    the fingers' centre): carry it at `carry_height` over the goal and lower it;
    GRAB_OBJECT     the fingers' centre is at the cube's: close them;
    MOVE_TO_OBJECT  otherwise: open the fingers, fly over the cube, descend onto it.

A cube that drops out of the fingers is therefore fetched again without any bookkeeping.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np

from franka_pick.env import MAX_EE_STEP, OBJECT_SIZE


class Phase(Enum):
    """What the expert is doing."""

    MOVE_TO_OBJECT = "move_to_object"
    GRAB_OBJECT = "grab_object"
    MOVE_TO_GOAL = "move_to_goal"
    RELEASE_OBJECT = "release_object"


@dataclass(frozen=True)
class FSMExpert:
    """Stateless pick-and-place controller reading ee, fingers, object, goal and grasp from `info`.

    Args:
        object_size: edge of the cube (m).
        distance_threshold: the env's success radius around the goal (m).
        hover_height: height above the cube centre from which the gripper descends (m).
        carry_height: height above the goal at which the cube is carried (m).
        align_tolerance: horizontal offset of the cube from the fingers' centre below which the
            gripper descends onto it and closes (m).
        height_tolerance: vertical offset of the cube from the fingers' centre below which the
            fingers close (m).
        descent_slope: while descending, the target height above the cube grows by this many
            metres per metre of horizontal offset, so the fingers come down only once aligned.
        open_width: finger opening below which the gripper does not descend onto the cube (m).
        max_speed: largest norm of the move command (dx, dy, dz); the command is (target - ee) / MAX_EE_STEP
            scaled down to it.
    """

    object_size: float = OBJECT_SIZE
    distance_threshold: float = 0.05
    hover_height: float = 0.06
    carry_height: float = 0.08
    align_tolerance: float = 0.02
    height_tolerance: float = 0.015
    descent_slope: float = 3.0
    open_width: float = 0.06
    max_speed: float = 1.0

    def phase(self, info: dict[str, Any]) -> Phase:
        """The phase at the state described by `info`."""
        ee, obj, goal = (np.asarray(info[k], dtype=np.float64) for k in ("ee", "object", "goal"))
        if np.linalg.norm(obj - goal) < self.distance_threshold:
            return Phase.RELEASE_OBJECT
        offset = obj - ee
        if bool(info["grasp"]) and np.linalg.norm(offset) < self.object_size:
            return Phase.MOVE_TO_GOAL
        if np.linalg.norm(offset[:2]) < self.align_tolerance and abs(offset[2]) < self.height_tolerance:
            return Phase.GRAB_OBJECT
        return Phase.MOVE_TO_OBJECT

    def __call__(self, info: dict[str, Any]) -> np.ndarray:
        """The expert's action (dx, dy, dz, gripper) at the state described by `info` (float32, shape (4,))."""
        ee, obj, goal = (np.asarray(info[k], dtype=np.float64) for k in ("ee", "object", "goal"))
        phase = self.phase(info)
        if phase is Phase.RELEASE_OBJECT:
            target, gripper = np.array([ee[0], ee[1], obj[2] + self.hover_height]), 1.0
        elif phase is Phase.MOVE_TO_GOAL:
            # Held cube: the offset of the cube from the fingers is kept, so the cube goes where aimed.
            target, gripper = self._approach(goal, obj, self.carry_height) + (ee - obj), -1.0
        elif phase is Phase.GRAB_OBJECT:
            target, gripper = obj, -1.0
        else:
            target, gripper = self._approach(obj, ee, self.hover_height), 1.0
            if float(info["fingers"]) < self.open_width:
                # Closed fingers would land on the cube: stay above it until they are open.
                target[2] = max(target[2], obj[2] + self.hover_height)
        move = (target - ee) / MAX_EE_STEP
        speed = float(np.linalg.norm(move))
        if speed > self.max_speed:
            move *= self.max_speed / speed
        return np.append(move, gripper).astype(np.float32)

    def _approach(self, destination: np.ndarray, current: np.ndarray, height: float) -> np.ndarray:
        """Where to aim `current` to reach `destination` from above: over it, then down once aligned.

        Args:
            destination: the point to reach.
            current: the point being moved (the fingers' centre or the held cube).
            height: the largest height above `destination` at which to travel.
        """
        offset = float(np.linalg.norm(destination[:2] - current[:2]))
        lift = min(height, self.descent_slope * max(0.0, offset - self.align_tolerance))
        return np.array([destination[0], destination[1], destination[2] + lift])
