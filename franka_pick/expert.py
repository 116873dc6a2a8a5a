"""The privileged expert: a pick-and-place state machine on the true state.

Units are the env's: metres, one step 0.04 s. The action is panda-gym's end-effector control
(dx, dy, dz, gripper) in [-1, 1]: the arm aims `MAX_EE_STEP` * (dx, dy, dz) from where it is.

The phase is not remembered between calls but read off the state every time, because DAgger
asks the expert about states that the student, not the expert, produced:

    RELEASE_OBJECT  the cube is within the success radius of the goal and not held, or held but
                    lowered onto the table near the goal's centre: open the fingers, and once they
                    are open or away from the cube, rise above it;
    MOVE_TO_GOAL    the cube is held (both fingers touch it and it is within a cube's edge of
                    the fingers' centre): carry it at `carry_height` over the goal and lower it
                    onto the table;
    GRAB_OBJECT     the fingers' centre is at the cube's: close them;
    MOVE_TO_OBJECT  otherwise: open the fingers, fly over the cube, descend onto it.

A cube that drops out of the fingers is therefore fetched again without any bookkeeping.

Under the env's success criterion "placed" the expert lowers the held cube onto the table before
it lets go, and slows down to do so. Its actions differ from those it took before that criterion
existed only where the cube is inside the success radius and held, or has the fingers around it:
under the default criterion, "near", an episode has ended there. A "near" episode meets the radius
only at its start, with a cube drawn inside it (--obj-range above 0.15): lying on the table away
from the fingers, where the expert opens them and rises, as it always did.

The stack variant's expert (`StackExpert`) runs this FSM on the cube its env names in `info`
(franka_pick/stack.py), with a tower's precision onto a cube, and adds two moves of its own.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from functools import cached_property
from typing import Any

import numpy as np

from franka_pick.env import MAX_EE_STEP
from franka_pick.scene import OBJECT_SIZE
from franka_pick.stack import DISTANCE_THRESHOLD, LEVEL_TOLERANCE, STACK_TOLERANCE, level_height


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
        open_width: finger opening below which the gripper does not descend onto the cube, nor
            rise from a cube it lets go of (m).
        place_height: height of a held cube's centre above its resting height on the table below
            which the cube counts as lowered and is let go (m).
        place_tolerance: horizontal offset of a held, lowered cube from the goal's centre below
            which it is let go; further out it is carried towards the centre (m).
        place_speed: largest norm of the move command while a held cube is inside the success
            radius: a cube put down at full speed slid up to 2 cm after it was let go.
        max_speed: largest norm of the move command (dx, dy, dz) elsewhere; the command is
            (target - ee) / MAX_EE_STEP scaled down to it.
        slow_radius: how close to the goal a held cube moves at place_speed (m); None: the
            success radius. A tower's spot is smaller than the zone the cube must slow down in.
        place_align_tolerance: horizontal offset of a carried cube from the goal below which it is
            lowered onto it (m); None: align_tolerance. A cube lowered off its spot onto another
            would drag it along.
    """

    object_size: float = OBJECT_SIZE
    distance_threshold: float = 0.05
    hover_height: float = 0.06
    carry_height: float = 0.08
    align_tolerance: float = 0.02
    height_tolerance: float = 0.015
    descent_slope: float = 3.0
    open_width: float = 0.06
    place_height: float = 0.005
    place_tolerance: float = 0.025
    place_speed: float = 0.3
    max_speed: float = 1.0
    slow_radius: float | None = None
    place_align_tolerance: float | None = None

    def phase(self, info: dict[str, Any]) -> Phase:
        """The phase at the state described by `info`."""
        ee, obj, goal = (np.asarray(info[k], dtype=np.float64) for k in ("ee", "object", "goal"))
        offset = obj - ee
        held = bool(info["grasp"]) and np.linalg.norm(offset) < self.object_size
        if np.linalg.norm(obj - goal) < self.distance_threshold and (not held or self._lowered(obj, goal)):
            return Phase.RELEASE_OBJECT
        if held:
            return Phase.MOVE_TO_GOAL
        if np.linalg.norm(offset[:2]) < self.align_tolerance and abs(offset[2]) < self.height_tolerance:
            return Phase.GRAB_OBJECT
        return Phase.MOVE_TO_OBJECT

    def __call__(self, info: dict[str, Any]) -> np.ndarray:
        """The expert's action (dx, dy, dz, gripper) at the state described by `info` (float32, shape (4,))."""
        ee, obj, goal = (np.asarray(info[k], dtype=np.float64) for k in ("ee", "object", "goal"))
        phase = self.phase(info)
        limit = self.max_speed
        if phase is Phase.RELEASE_OBJECT:
            target, gripper = np.array([ee[0], ee[1], obj[2] + self.hover_height]), 1.0
            if np.linalg.norm(obj - ee) < self.object_size and float(info["fingers"]) < self.open_width:
                # Around the cube and not yet open: rising would lift it again, so stay while they open.
                target = ee.copy()
        elif phase is Phase.MOVE_TO_GOAL:
            # Held cube: the offset of the cube from the fingers is kept, so the cube goes where aimed.
            align = self.align_tolerance if self.place_align_tolerance is None else self.place_align_tolerance
            target, gripper = self._approach(goal, obj, self.carry_height, align) + (ee - obj), -1.0
            if np.linalg.norm(obj - goal) < (self.slow_radius or self.distance_threshold):
                limit = self.place_speed
        elif phase is Phase.GRAB_OBJECT:
            target, gripper = obj, -1.0
        else:
            target, gripper = self._approach(obj, ee, self.hover_height, self.align_tolerance), 1.0
            if float(info["fingers"]) < self.open_width:
                # Closed fingers would land on the cube: stay above it until they are open.
                target[2] = max(target[2], obj[2] + self.hover_height)
        move = (target - ee) / MAX_EE_STEP
        speed = float(np.linalg.norm(move))
        if speed > limit:
            move *= limit / speed
        return np.append(move, gripper).astype(np.float32)

    def _lowered(self, obj: np.ndarray, goal: np.ndarray) -> bool:
        """Whether a held cube is down near the goal's centre, ready to be let go.

        Down: its centre within place_height of the goal's, which is a cube's resting height on
        the table or, for the stack variant, on the tower.
        """
        return bool(obj[2] - goal[2] < self.place_height and np.linalg.norm(obj[:2] - goal[:2]) < self.place_tolerance)

    def _approach(self, destination: np.ndarray, current: np.ndarray, height: float, align: float) -> np.ndarray:
        """Where to aim `current` to reach `destination` from above: over it, then down once aligned.

        Args:
            destination: the point to reach.
            current: the point being moved (the fingers' centre or the held cube).
            height: the largest height above `destination` at which to travel.
            align: the horizontal offset below which `current` goes all the way down.
        """
        offset = float(np.linalg.norm(destination[:2] - current[:2]))
        lift = min(height, self.descent_slope * max(0.0, offset - align))
        return np.array([destination[0], destination[1], destination[2] + lift])


class StackPhase(Enum):
    """What the stack expert does around the pick expert's phases."""

    CLEAR_TOWER = "clear_tower"  # rise off the tower before going for the next cube
    LIFT = "lift"  # lift the cube in the fingers clear of the others before carrying it


@dataclass(frozen=True)
class StackExpert:
    """The pick FSM on the cube `info` names, with a tower's precision, and two moves of its own.

    Args:
        pick: the pick-and-place FSM onto the square, or back to a start.
        align_tolerance, release_tolerance: onto a cube, the cube in the fingers is lowered only once
            its centre is within `align_tolerance` of its spot horizontally, and let go within
            `release_tolerance` (m); the tower counts it within STACK_TOLERANCE.
        clearance: how far above the tallest cube (other than the one held) a carried cube, or
            the fingers leaving the tower, keep their lowest point before moving sideways (m).
        tower_radius: horizontal distance from the tower within which the fingers rise before
            going elsewhere (m).
    """

    pick: FSMExpert = field(default_factory=lambda: FSMExpert(distance_threshold=DISTANCE_THRESHOLD))
    align_tolerance: float = 0.005
    release_tolerance: float = 0.008
    clearance: float = 0.015
    tower_radius: float = 0.06

    @cached_property
    def stack(self) -> FSMExpert:
        """The pick FSM with a tower's precision, for putting a cube on a cube."""
        return FSMExpert(
            distance_threshold=STACK_TOLERANCE,
            place_tolerance=self.release_tolerance,
            slow_radius=0.05,
            place_align_tolerance=self.align_tolerance,
            open_width=0.075,
        )

    def fsm(self, info: dict[str, Any]) -> FSMExpert:
        """The FSM for this move: the precise one onto a cube, the pick one onto the square or back to a start."""
        onto_cube = not info["clearing"] and info["goal"][2] > level_height(0) + LEVEL_TOLERANCE
        return self.stack if onto_cube else self.pick

    def phase(self, info: dict[str, Any]) -> Phase | StackPhase:
        """The phase at the state described by `info`."""
        return self._own_phase(info) or self.fsm(info).phase(info)

    def __call__(self, info: dict[str, Any]) -> np.ndarray:
        """The action (dx, dy, dz, gripper) at the state described by `info` (float32, shape (4,))."""
        own = self._own_phase(info)
        if own is None:
            return self.fsm(info)(info)
        gripper = -1.0 if own is StackPhase.LIFT else 1.0  # keep the cube, or keep the fingers open
        return np.array([0.0, 0.0, self.pick.max_speed, gripper], dtype=np.float32)

    def _own_phase(self, info: dict[str, Any]) -> StackPhase | None:
        ee, cube = np.asarray(info["ee"], dtype=np.float64), int(info["cube"])
        cubes = np.asarray(info["cubes"], dtype=np.float64)
        others = np.delete(cubes, cube, axis=0)
        top = max((c[2] + OBJECT_SIZE / 2 for c in others), default=0.0)
        pick_phase = self.fsm(info).phase(info)
        far = np.linalg.norm(np.asarray(info["object"])[:2] - np.asarray(info["goal"])[:2]) > self.tower_radius
        if pick_phase is Phase.MOVE_TO_GOAL and far and info["object"][2] - OBJECT_SIZE / 2 < top + self.clearance:
            return StackPhase.LIFT
        if pick_phase is Phase.MOVE_TO_OBJECT and info["tower"] and not info["grasp"]:
            tower = cubes[info["tower"][-1]]
            beside = np.linalg.norm(ee[:2] - tower[:2]) < self.tower_radius
            going_elsewhere = np.linalg.norm(ee[:2] - np.asarray(info["object"])[:2]) > self.tower_radius
            if beside and going_elsewhere and ee[2] < tower[2] + OBJECT_SIZE / 2 + self.clearance + MAX_EE_STEP:
                return StackPhase.CLEAR_TOWER
        return None
