"""The stack variant: build a tower of N cubes on the goal square.

Which cube goes where is one of two rules (`--order`, ORDERS), each read off the true state at
every step, as the pick expert reads its phase, so that it holds on states a student produced.

"shade": cube 0 goes on the square, cube k on cube k - 1. The cubes have distinct grays in the
policy's image, so which cube comes next, and which are already stacked, can be read off it.

- a cube in the fingers stays the one moved: to the tower if it is the next one, else back to
  where it started;
- otherwise a loose cube that lies where the next cube must go (a toppled tower, a cube put on
  the wrong one) is cleared away to its start first;
- otherwise the next cube, the first one not in place, goes on top of the tower.

"nearest": any cube may stand at any level, so the policy need not tell the cubes apart.

- a cube in the fingers stays the one moved, and goes on top of the tower;
- otherwise a loose cube that lies where the next cube must go is the next one;
- otherwise the loose cube nearest the fingers is.

`info` carries that cube as "object" and where it goes as "goal", so the pick expert's phases
(common to both variants: franka_pick/expert.py) carry it; `StackExpert`, there too, adds what a
tower needs around them: rise off the tower before the next cube, and lift a cube clear of the
others before carrying it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

from common.image import to_grayscale
from franka_pick.env import PLACED_MAX_SPEED, PLACED_MIN_FINGERS, PLACED_STEPS, Camera, FrankaPickEnv
from franka_pick.scene import DEFAULT_GOAL, GOAL_RGBA, OBJECT_SIZE, Task, p

MAX_CUBES = 3
ORDERS = ("shade", "nearest")  # which cube goes next: see the module's docstring
# Each cube's centre within this of the one below it, horizontally: a third of a cube's width.
STACK_TOLERANCE = OBJECT_SIZE / 3
# ... and within this of its level's height, OBJECT_SIZE / 2 + k OBJECT_SIZE: a cube resting on
# another, not tipped onto an edge nor held above it.
LEVEL_TOLERANCE = 0.005
# Starts: centres this far apart at least, so that open fingers (8 cm) descend between them, and
# this far behind the goal's centre along x: the hand spans about 20 cm along y, and reaching for a
# cube closer to a tower two cubes high it struck the tower.
MIN_CUBE_SPACING = 0.09
MIN_START_BEHIND_GOAL = 0.09
DISTANCE_THRESHOLD = 0.05  # the goal square's half width by default, as the pick variant's success radius
# Green, dark blue and yellow: three grays in the policy's image that stay apart from each other,
# from the hand's, the goal's and the table's (python -m bench.stack_view prints them). An orange
# third cube was as gray as the green one at its edges.
CUBE_RGBA = ((0.1, 0.9, 0.1, 1.0), (0.15, 0.15, 0.75, 1.0), (0.95, 0.85, 0.2, 1.0))
# The policy sees the tower through three cameras, one image each (VIEWS). From the -y side,
# looking along +y, the tower's height, the loose cubes and the fingers are in view and the arm
# spans the image's width instead of coming between the camera and the table; but a cube's y is
# its depth there, so a hand beside a cube looks as if it held it. The pick variant's camera,
# beyond the goal, sees y across its image and x down it, and the hand over the tower hides the
# loose cubes behind it, which the side view shows. From the front left a student's raised arm
# filled the image (python -m bench.stack_view --model ...). Neither fixed camera resolves a
# cube, about 4 pixels wide, finely enough to grasp it among others: the camera in the hand
# (WristCamera) sees the cube below the fingers grow as they come down, and between them once
# they are around it.
STACK_CAMERA = Camera(target=(0.08, 0.0, 0.06), distance=0.55, yaw=0.0, pitch=-35.0, fov=45.0)
SECOND_CAMERA = Camera()
# --second-camera tower: from beyond the goal and to its side, close on the tower, so that a cube
# held over the tower and the one below it show their offset along x and y at twice the beyond
# camera's pixels per centimetre; the loose cubes are left to the side view and the hand's.
TOWER_CAMERA = Camera(target=(0.19, 0.0, 0.09), distance=0.4, yaw=70.0, pitch=-30.0, fov=30.0)
SECOND_CAMERAS = {"beyond": SECOND_CAMERA, "tower": TOWER_CAMERA}
STACK_VIEWS = ("policy", "second", "wrist")  # FrankaStackEnv's cameras, in the observation's order
VIEWS = len(STACK_VIEWS)
# Episode limits by the number of cubes: at least twice the 95th percentile of the expert's
# successful episodes, so that a student has time to recover (docs/studies/stack.md).
MAX_STEPS = {1: 80, 2: 280, 3: 450}
# The stack's training settings, which --variant stack sets unless they are given: 12,000 labels
# per cube of a tower of 3, at the pick's half an Adam step per label, and 10 validation episodes,
# since a student's failing episodes last the 450 steps of the limit (docs/studies/stack.md).
STACK_TRAINING = {"iterations": 30, "steps_per_iter": 1200, "train_steps": 600, "val_episodes": 10}
# The pick variant's cube mass (lighter cubes swayed more in the fingers); twice PyBullet's default
# friction, so that a cube lowered onto another does not slide off it.
CUBE_MASS = 1.0
CUBE_FRICTION = 1.0


@dataclass(frozen=True)
class WristCamera:
    """A camera fixed to the hand, `height` above the fingers' centre, looking straight down.

    panda-gym's end-effector control keeps the hand's orientation, so the camera follows the
    fingers' centre alone; the image's top points along +x, away from the robot's base.

    Args:
        height: how far above the fingers' centre the camera sits (m): between the fingers, below the palm.
        fov: vertical field of view (degrees): wide enough to see the cube beside the fingers as they descend.
    """

    height: float = 0.07
    fov: float = 70.0

    def view_arguments(self, ee: np.ndarray) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """getCameraImage's view matrix, projection matrix and light direction, the fingers' centre at `ee`."""
        eye = np.asarray(ee, dtype=np.float64) + (0.0, 0.0, self.height)
        view = p.computeViewMatrix(eye.tolist(), (eye - (0.0, 0.0, 1.0)).tolist(), (1.0, 0.0, 0.0))
        projection = p.computeProjectionMatrixFOV(fov=self.fov, aspect=1.0, nearVal=0.01, farVal=2.0)
        return tuple(view), tuple(projection), (0.0, 0.0, 1.0)  # lit from the camera, as the fixed ones


WRIST_CAMERA = WristCamera()


def level_height(level: int) -> float:
    """The height of the centre of a cube resting at `level` of the tower (0: on the table)."""
    return OBJECT_SIZE / 2 + level * OBJECT_SIZE


def tower(cubes: np.ndarray, goal: np.ndarray, radius: float, order: str = "shade") -> list[int]:
    """The cubes that stand stacked, bottom first: on the square, then each on the one below.

    Args:
        cubes: (N, 3) the cubes' centres, in their order.
        goal: the goal square's centre.
        radius: how far from the square's centre the bottom cube may stand.
        order: "shade": cube k must be the tower's k-th; "nearest": any cube may stand at any level (of
            two that could, the one nearest the centre below).
    """
    below, built = np.asarray(goal, dtype=np.float64)[:2], []
    for level in range(len(cubes)):
        tolerance = radius if level == 0 else STACK_TOLERANCE
        candidates = [level] if order == "shade" else [j for j in range(len(cubes)) if j not in built]
        offsets = {j: float(np.linalg.norm(cubes[j][:2] - below)) for j in candidates}
        standing = [
            j for j in candidates if offsets[j] < tolerance and abs(cubes[j][2] - level_height(level)) < LEVEL_TOLERANCE
        ]
        if not standing:
            break
        built.append(min(standing, key=offsets.__getitem__))
        below = cubes[built[-1]][:2]
    return built


def tower_height(cubes: np.ndarray, goal: np.ndarray, radius: float, order: str = "shade") -> int:
    """How many cubes stand stacked (`tower`)."""
    return len(tower(cubes, goal, radius, order))


class Move(NamedTuple):
    """The cube to move now and where its centre goes."""

    cube: int
    target: np.ndarray
    clearing: bool  # the cube is in the way or in the fingers out of turn: it goes back to its start


def next_move(
    cubes: np.ndarray,
    starts: np.ndarray,
    goal: np.ndarray,
    radius: float,
    held: int | None,
    order: str = "shade",
    fingers: np.ndarray | None = None,
) -> Move:
    """The cube to move at this state and where to (the rules in the module's docstring).

    Args:
        cubes: (N, 3) the cubes' centres.
        starts: (N, 3) where each cube started.
        goal: the goal square's centre.
        radius: the square's success radius, for the bottom cube.
        held: the cube in the fingers, if one is.
        order: "shade" or "nearest" (ORDERS).
        fingers: the fingers' centre, which "nearest" measures from.
    """
    built = tower(cubes, goal, radius, order)
    k = len(built)

    def spot(level: int) -> np.ndarray:
        below = np.asarray(goal, dtype=np.float64)[:2] if level == 0 else cubes[built[level - 1]][:2]
        return np.array([below[0], below[1], level_height(level)])

    if held is not None:
        if held in built[-1:]:  # just put on top and still in the fingers, to be let go
            return Move(held, spot(k - 1), False)
        if order == "nearest":
            return Move(held, spot(built.index(held) if held in built else k), False)
        if held == k:
            return Move(held, spot(k), False)
        return Move(held, starts[held].copy(), True)  # out of turn: back to its start
    if k == len(cubes):  # built: the top cube, where it stands
        return Move(built[-1], spot(k - 1), False)
    return _next_loose(cubes, starts, built, spot(k), order, goal if fingers is None else fingers)


def _next_loose(
    cubes: np.ndarray, starts: np.ndarray, built: list[int], target: np.ndarray, order: str, fingers: np.ndarray
) -> Move:
    """With no cube in the fingers and the tower `built` short of complete: the loose cube to move first."""
    loose = [j for j in range(len(cubes)) if j not in built]
    in_the_way = [
        j
        for j in loose
        if np.linalg.norm(cubes[j][:2] - target[:2]) < OBJECT_SIZE * 1.5 and cubes[j][2] < target[2] + OBJECT_SIZE
    ]
    if order == "shade":
        for j in in_the_way:
            if j > len(built):
                return Move(j, starts[j].copy(), True)
        return Move(len(built), target, False)
    # Nearest: a cube where the next one goes is the next one; else the loose cube nearest the fingers.
    reach = np.asarray(fingers, dtype=np.float64)
    return Move(min(in_the_way or loose, key=lambda j: float(np.linalg.norm(cubes[j] - reach))), target, False)


class StackScene(Task):
    """N cubes at seeded, non-overlapping starts and the goal square (a panda-gym Task).

    Args:
        sim: the simulation.
        cubes: how many, 1 to MAX_CUBES.
        obj_range: the cubes start at 0 <= x <= obj_range, -obj_range <= y <= obj_range.
        distance_threshold: the goal square's half width: cube 0 must stand within it of its centre.
    """

    def __init__(self, sim: Any, cubes: int, obj_range: float, distance_threshold: float) -> None:
        super().__init__(sim)
        if not 1 <= cubes <= MAX_CUBES:
            raise ValueError(f"cubes must be in [1, {MAX_CUBES}], got {cubes}")
        self.cubes, self.obj_range, self.distance_threshold = cubes, float(obj_range), float(distance_threshold)
        self.goal = np.array(DEFAULT_GOAL, dtype=np.float64)
        self.starts = np.zeros((cubes, 3))
        with self.sim.no_rendering():
            self.sim.create_plane(z_offset=-0.4)
            self.sim.create_table(length=1.1, width=0.7, height=0.4, x_offset=-0.3)
            half = np.array([self.distance_threshold, self.distance_threshold, 0.001])
            goal_square = np.array([self.goal[0], self.goal[1], 0.001])
            self.sim.create_box("goal_marker", half, 0.0, goal_square, rgba_color=np.array(GOAL_RGBA), ghost=True)
        client = self.sim.physics_client
        box = {"shapeType": p.GEOM_BOX, "halfExtents": np.full(3, OBJECT_SIZE / 2)}
        self._shapes = [
            {
                "baseVisualShapeIndex": client.createVisualShape(rgbaColor=rgba, specularColor=(0, 0, 0), **box),
                "baseCollisionShapeIndex": client.createCollisionShape(**box),
            }
            for rgba in CUBE_RGBA[:cubes]
        ]

    def reset(self, object_xy: Any = None, shape: Any = None) -> None:
        """Put every cube at rest at a new start (new bodies, as PickScene does, for the same reason)."""
        client = self.sim.physics_client
        self.starts = self._draw_starts()
        for k, start in enumerate(self.starts):
            name = cube_name(k)
            if name in self.sim._bodies_idx:
                client.removeBody(self.sim._bodies_idx[name])
            body = client.createMultiBody(baseMass=CUBE_MASS, basePosition=start, **self._shapes[k])
            client.changeDynamics(body, -1, lateralFriction=CUBE_FRICTION, spinningFriction=0.001)
            self.sim._bodies_idx[name] = body

    def _draw_starts(self) -> np.ndarray:
        """N starts in the range, MIN_CUBE_SPACING apart and MIN_START_BEHIND_GOAL behind the goal, drawn in turn."""
        starts: list[np.ndarray] = []
        high = (min(self.obj_range, self.goal[0] - MIN_START_BEHIND_GOAL), self.obj_range)
        while len(starts) < self.cubes:
            xy = self.np_random.uniform((0.0, -self.obj_range), high)
            if all(np.linalg.norm(xy - s[:2]) >= MIN_CUBE_SPACING for s in starts):
                starts.append(np.array([xy[0], xy[1], level_height(0)]))
        return np.array(starts)

    def positions(self) -> np.ndarray:
        """(N, 3) the cubes' centres, in their order."""
        return np.array([self.sim.get_base_position(cube_name(k)) for k in range(self.cubes)])

    def get_obs(self) -> np.ndarray:
        return self.positions().ravel()

    def get_achieved_goal(self) -> np.ndarray:
        return self.positions()[-1]

    def is_success(self, achieved_goal: Any, desired_goal: Any, info: dict[str, Any] | None = None) -> np.ndarray:
        """Unused: the env decides success from the whole tower (FrankaStackEnv._placed)."""
        return np.array(False)

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: dict[str, Any] | None = None) -> np.ndarray:
        return np.array(-1.0, dtype=np.float32)


def cube_name(k: int) -> str:
    """The body name of cube k."""
    return f"cube_{k}"


class FrankaStackEnv(FrankaPickEnv):
    """Stack N cubes into a tower on the goal square, seen through three cameras (STACK_VIEWS).

    Success: all N cubes stacked (tower_height), every cube slower than PLACED_MAX_SPEED, touched
    by no link of the robot, the fingers open wider than PLACED_MIN_FINGERS, for PLACED_STEPS
    consecutive steps: a tower still held, or still rocking, is no success, and neither is a pile.

    Args:
        cubes: how many cubes, 1 to MAX_CUBES.
        order: which cube goes next, one of ORDERS (the module's docstring).
        second_camera: the second view's camera, a key of SECOND_CAMERAS.
        max_steps: steps before the episode is truncated; None: MAX_STEPS of the number of cubes.
        kwargs: FrankaPickEnv's image_size, obj_range, distance_threshold, render_mode, render_size,
            camera (by default STACK_CAMERA), render_view and push.
    """

    def __init__(
        self,
        cubes: int = 3,
        order: str = "shade",
        second_camera: str = "beyond",
        max_steps: int | None = None,
        **kwargs: Any,
    ) -> None:
        if not 1 <= cubes <= MAX_CUBES:
            raise ValueError(f"cubes must be in [1, {MAX_CUBES}], got {cubes}")
        if order not in ORDERS:
            raise ValueError(f"order must be one of {ORDERS}, got {order!r}")
        if second_camera not in SECOND_CAMERAS:
            raise ValueError(f"second_camera must be one of {tuple(SECOND_CAMERAS)}, got {second_camera!r}")
        self.cubes, self.order = int(cubes), order
        kwargs.setdefault("camera", STACK_CAMERA)
        super().__init__(max_steps=MAX_STEPS[self.cubes] if max_steps is None else max_steps, **kwargs)
        second = SECOND_CAMERAS[second_camera]
        self._views["second"] = (second.view_matrix(), second.projection_matrix(), second.light_direction())
        self.wrist = WRIST_CAMERA
        self.observation_space = gym.spaces.Box(0, 255, (VIEWS, self.image_size, self.image_size), np.uint8)

    def _view_arguments(self, view: str) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        if view == "wrist":
            return self.wrist.view_arguments(self.robot.get_ee_position())
        return super()._view_arguments(view)

    def _get_obs(self) -> np.ndarray:
        """The gray images of STACK_VIEWS' cameras, one over the other, (VIEWS, size, size)."""
        return np.concatenate([to_grayscale(self._camera_image(self.image_size, view)) for view in STACK_VIEWS])

    def _make_scene(self, obj_range: float, distance_threshold: float, variant: str, goal_mode: str) -> StackScene:
        if goal_mode != "fixed":
            raise ValueError("the stack variant's goal is fixed")
        return StackScene(self.sim, self.cubes, obj_range, distance_threshold)

    def _touching(self, body: int) -> tuple[bool, bool]:
        """Whether the robot touches `body` at all, and with both fingers."""
        client, robot = self.sim.physics_client, self.sim._bodies_idx["panda"]
        fingers = [
            bool(client.getContactPoints(bodyA=robot, bodyB=body, linkIndexA=int(f)))
            for f in self.robot.fingers_indices
        ]
        return bool(client.getContactPoints(bodyA=robot, bodyB=body)), all(fingers)

    def _bodies(self) -> list[int]:
        return [self.sim._bodies_idx[cube_name(k)] for k in range(self.cubes)]

    def _placed(self) -> bool:
        """Whether the tower stands complete, at rest and let go, at this step."""
        client = self.sim.physics_client
        cubes = self.scene.positions()
        return bool(
            tower_height(cubes, self.scene.goal, self.distance_threshold, self.order) == self.cubes
            and all(np.linalg.norm(client.getBaseVelocity(b)[0]) < PLACED_MAX_SPEED for b in self._bodies())
            and self.robot.get_fingers_width() > PLACED_MIN_FINGERS
            and not any(self._touching(b)[0] for b in self._bodies())
        )

    def _info(self, placed: bool) -> dict[str, Any]:
        """The true state: every cube, the cube to move now as "object" and where it goes as "goal"."""
        cubes = self.scene.positions()
        grasps = [self._touching(b)[1] for b in self._bodies()]
        ee = self.robot.get_ee_position()
        # Fingers closed on the top of the tower may touch the cube below too: the held one is the nearest.
        reach = [np.linalg.norm(cubes[k] - ee) if grasps[k] else np.inf for k in range(self.cubes)]
        nearest = int(np.argmin(reach))
        held = nearest if reach[nearest] < OBJECT_SIZE else None
        move = next_move(cubes, self.scene.starts, self.scene.goal, self.distance_threshold, held, self.order, ee)
        built = tower(cubes, self.scene.goal, self.distance_threshold, self.order)
        return {
            "ee": ee,
            "fingers": float(self.robot.get_fingers_width()),
            "object": cubes[move.cube],
            "goal": move.target,
            "distance": float(np.linalg.norm(cubes[move.cube] - move.target)),
            "grasp": grasps[move.cube],
            "shape": "cube",
            "placed": placed,
            "success": self._placed_steps >= PLACED_STEPS,
            "cubes": cubes,
            "cube": move.cube,
            "clearing": move.clearing,
            "stacked": len(built),
            "tower": built,
        }
