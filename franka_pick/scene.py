"""The Franka world's bodies: the table, the goal squares, the object (a panda-gym Task) and the drawn arm.

Units: metres in PyBullet's world frame, z up, the table top at z = 0, the robot base at
ROBOT_BASE as in panda-gym.
"""

from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
from typing import Any

import numpy as np

from common.native_output import redirected_output

with redirected_output():  # PyBullet prints its build time when first imported
    import pybullet as p
    import pybullet_data
    from panda_gym.envs.core import Task
    from panda_gym.envs.robots.panda import Panda
    from panda_gym.pybullet import PyBullet

OBJECT_SIZE = 0.04
DEFAULT_GOAL = (0.2, 0.0, OBJECT_SIZE / 2)
VARIANTS = ("pick", "sort")
GOAL_MODES = ("fixed", "random")
# Where a random goal's centre is drawn (x, y ranges, metres): its square stays on the table and in
# view, and a start closer than MIN_START_TO_GOAL is drawn again, so no episode begins solved.
RANDOM_GOAL_LOW, RANDOM_GOAL_HIGH = (0.0, -0.15), (0.2, 0.15)
MIN_START_TO_GOAL = 0.1
# The sort task's goals by shape: cubes to the +y side, spheres to the -y side.
SORT_GOALS = {"cube": (0.2, 0.07, OBJECT_SIZE / 2), "sphere": (0.2, -0.07, OBJECT_SIZE / 2)}
ROBOT_BASE = (-0.6, 0.0, 0.0)
# observation: near-black fingers (about 33), the red goal (75), the green cube (110-125), the
# arm, the white table (210); values read off rendered 64 x 64 observations.
OBJECT_RGBA = (0.1, 0.9, 0.1, 1.0)
GOAL_RGBA = (0.9, 0.1, 0.1, 1.0)
ARM_RGBA = (0.75, 0.75, 0.8, 1.0)
HAND_RGBA = (0.15, 0.15, 0.15, 1.0)
HAND_LINKS = (8, 9, 10)  # panda_hand and both fingers (a link has the index of the joint above it)


def write_low_poly_urdf(folder: str) -> str:
    """Write a copy of pybullet_data's Panda URDF whose visual shapes are its collision meshes.

    The stock visual meshes hold about 100k triangles and the collision meshes about 3.5k (face
    counts of pybullet_data/franka_panda/meshes/*/*.obj). The arm keeps its silhouette and a
    64 x 64 Tiny frame without shadows took 1.4 ms instead of 17.8 ms (getCameraImage in a loop,
    one core shared with another job). Colours are set after loading, in `LowPolyPanda`.

    Args:
        folder: where to write the file; mesh paths in it are absolute, so only this file is written.

    Returns:
        The URDF's path.
    """
    source = os.path.join(pybullet_data.getDataPath(), "franka_panda", "panda.urdf")
    root = ET.parse(source).getroot()
    for link in root.iter("link"):
        visual, collision = link.find("visual"), link.find("collision")
        if visual is None or collision is None:
            continue
        geometry = visual.find("geometry")
        index = list(visual).index(geometry)
        visual.remove(geometry)
        visual.insert(index, collision.find("geometry"))
    for mesh in root.iter("mesh"):
        relative = mesh.get("filename").removeprefix("package://")
        mesh.set("filename", os.path.join(os.path.dirname(source), relative))
    path = os.path.join(folder, "panda_low_poly.urdf")
    ET.ElementTree(root).write(path)
    return path


class LowPolyPanda(Panda):
    """panda-gym's Panda (same joints, control and dynamics) drawn with its collision meshes."""

    def _load_robot(self, file_name: str, base_position: np.ndarray) -> None:
        # PyBullet reads the URDF and its meshes during loadURDF only, so the copy can go at once.
        with tempfile.TemporaryDirectory() as folder:
            super()._load_robot(write_low_poly_urdf(folder), base_position)
        body = self.sim._bodies_idx[self.body_name]
        client = self.sim.physics_client
        for link in range(-1, client.getNumJoints(body)):
            rgba = HAND_RGBA if link in HAND_LINKS else ARM_RGBA
            client.changeVisualShape(body, link, rgbaColor=rgba, specularColor=(0.0, 0.0, 0.0))


class PickScene(Task):
    """An object to bring onto its goal on the table (a panda-gym Task: the scene's bodies and goals).

    In "pick" the object is always the cube and its goal `goal`. In "sort" each episode draws a
    cube or a sphere of the same colour and width, with a goal for each shape (SORT_GOALS), both
    drawn: which one to carry it to can be told only from the object's shape.

    Args:
        sim: the simulation.
        obj_range: the object starts uniformly at 0 <= x <= obj_range, -obj_range <= y <= obj_range.
        distance_threshold: success when the object's centre is closer than this to its goal.
        goal: the pick variant's goal (x, y, z); z is the object centre's height when it rests on the table.
        variant: "pick" or "sort".
        goal_mode: "fixed", or "random": the pick variant's goal is drawn on the table every episode.
    """

    def __init__(
        self,
        sim: PyBullet,
        obj_range: float = 0.15,
        distance_threshold: float = 0.05,
        goal: tuple[float, float, float] = DEFAULT_GOAL,
        variant: str = "pick",
        goal_mode: str = "fixed",
    ) -> None:
        super().__init__(sim)
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
        if goal_mode not in GOAL_MODES:
            raise ValueError(f"goal_mode must be one of {', '.join(GOAL_MODES)}, got {goal_mode!r}")
        if goal_mode == "random" and variant != "pick":
            raise ValueError("a random goal is for the pick variant only")
        self.random_goal = goal_mode == "random"
        self.obj_range = float(obj_range)
        self.distance_threshold = float(distance_threshold)
        self.goals = {"cube": tuple(goal)} if variant == "pick" else dict(SORT_GOALS)
        self.shape = "cube"
        self.goal = np.array(self.goals[self.shape], dtype=np.float64)
        with self.sim.no_rendering():
            self.sim.create_plane(z_offset=-0.4)
            self.sim.create_table(length=1.1, width=0.7, height=0.4, x_offset=-0.3)
            # panda-gym's target is a ghost cube that the Tiny renderer draws as an opaque twin
            # of the object; a flat square as wide as the success region cannot be mistaken for it.
            for shape, (x, y, _) in self.goals.items():
                self.sim.create_box(
                    body_name=f"goal_marker_{shape}",
                    half_extents=np.array([self.distance_threshold, self.distance_threshold, 0.001]),
                    mass=0.0,
                    ghost=True,
                    position=np.array([x, y, 0.001]),
                    rgba_color=np.array(GOAL_RGBA),
                )
        self._object_shapes = {shape: _object_shape(self.sim.physics_client, shape) for shape in self.goals}

    def reset(self, object_xy: tuple[float, float] | None = None, shape: str | None = None) -> None:
        """Place the object at rest: its shape and start as given, or drawn from `self.np_random`."""
        if shape is None:
            shapes = sorted(self.goals)
            shape = shapes[int(self.np_random.integers(len(shapes)))] if len(shapes) > 1 else shapes[0]
        if shape not in self.goals:
            raise ValueError(f"shape must be one of {', '.join(sorted(self.goals))}, got {shape!r}")
        self.shape = shape
        self.goal = np.array(self.goals[shape], dtype=np.float64)
        if self.random_goal:
            self.goal[:2] = self.np_random.uniform(RANDOM_GOAL_LOW, RANDOM_GOAL_HIGH)
            marker = np.array([self.goal[0], self.goal[1], 0.001])
            self.sim.set_base_pose("goal_marker_cube", marker, np.array([0.0, 0.0, 0.0, 1.0]))
        if object_xy is None:
            object_xy = self._draw_start()
        position = (float(object_xy[0]), float(object_xy[1]), OBJECT_SIZE / 2)
        # A new body rather than a moved one: PyBullet keeps the contact points of a body that
        # stays in touch (the object on the table) to warm start its solver, so a moved object
        # would carry a trace of the last episode into this one.
        client = self.sim.physics_client
        if "object" in self.sim._bodies_idx:
            client.removeBody(self.sim._bodies_idx["object"])
        body = client.createMultiBody(baseMass=1.0, basePosition=position, **self._object_shapes[shape])
        if shape == "sphere":
            # A rubber ball: gripped a little off its equator, a ball with the default friction
            # squeezed out of the fingers (8 of 200 expert episodes); without rolling friction
            # one nudged by a finger rolled on for ever.
            client.changeDynamics(body, -1, lateralFriction=1.5, rollingFriction=0.001, spinningFriction=0.001)
        self.sim._bodies_idx["object"] = body

    def _draw_start(self) -> np.ndarray:
        """A uniform start in the range; with a random goal, at least MIN_START_TO_GOAL from it."""
        while True:
            xy = self.np_random.uniform((0.0, -self.obj_range), (self.obj_range, self.obj_range))
            if not self.random_goal or np.linalg.norm(xy - self.goal[:2]) >= MIN_START_TO_GOAL:
                return xy

    def get_obs(self) -> np.ndarray:
        """The object's position."""
        return self.sim.get_base_position("object")

    def get_achieved_goal(self) -> np.ndarray:
        """The object's position."""
        return self.sim.get_base_position("object")

    def is_success(
        self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: dict[str, Any] | None = None
    ) -> np.ndarray:
        """Whether the object is within `distance_threshold` of the goal."""
        d = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
        return np.array(d < self.distance_threshold, dtype=bool)

    def compute_reward(
        self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: dict[str, Any] | None = None
    ) -> np.ndarray:
        """panda-gym's sparse reward: 0 on success, -1 otherwise (FrankaPickEnv.step gives the same)."""
        return self.is_success(achieved_goal, desired_goal).astype(np.float32) - 1.0


def _object_shape(client: Any, shape: str) -> dict[str, int]:
    """createMultiBody's visual and collision shapes of the object, a "cube" or a "sphere" OBJECT_SIZE wide."""
    half = OBJECT_SIZE / 2
    geometry = {
        "cube": {"shapeType": p.GEOM_BOX, "halfExtents": np.full(3, half)},
        "sphere": {"shapeType": p.GEOM_SPHERE, "radius": half},
    }[shape]
    return {
        "baseVisualShapeIndex": client.createVisualShape(rgbaColor=OBJECT_RGBA, specularColor=(0, 0, 0), **geometry),
        "baseCollisionShapeIndex": client.createCollisionShape(**geometry),
    }
