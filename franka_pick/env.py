"""The Franka pick-and-place world: a Panda arm on a table must carry a cube onto a goal square.

Units: metres in PyBullet's world frame, z up, the table top at z = 0, the robot base at
(-0.6, 0, 0) as in panda-gym. One step is panda-gym's: 20 physics substeps of 2 ms, so 0.04 s.
The action is panda-gym's end-effector control (dx, dy, dz, gripper) in [-1, 1]: the arm aims
0.05 m * (dx, dy, dz) from where the end effector is, the fingers 0.2 m * gripper wider than
they are. The policy sees only a grayscale image from a fixed camera; the true state travels
in `info` for the expert.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from common.display import check_env_args
from common.image import to_grayscale
from common.native_output import redirected_output
from franka_pick.scene import (
    OBJECT_SIZE,
    ROBOT_BASE,
    LowPolyPanda,
    PickScene,
    PyBullet,
    Task,
    p,
)

MAX_EE_STEP = 0.05  # panda-gym's Panda: the arm target moves at most 0.05 m per unit of action
# When an episode succeeds. "near": the cube's centre is within the success radius of the goal's,
# the report's criterion, met while the cube is still carried in the fingers some centimetres above
# the square. "placed": the cube has been put down there and let go (see FrankaPickEnv._placed).
SUCCESS_MODES = ("near", "placed")
# Episode lengths by criterion. 50 is the report's; 80 gives a student more than twice the expert's
# slowest placing episode, time to fetch a dropped cube again (docs/studies/franka_placed.md).
MAX_STEPS = {"near": 50, "placed": 80}
# The placed criterion (FrankaPickEnv._placed), its thresholds read off the expert's episodes
# (docs/studies/franka_placed.md, "The criterion's thresholds"): on the goal, as for "near"; lying
# on the table, its centre within PLACED_HEIGHT_TOLERANCE of its resting height, so that a cube
# held above it, propped on a finger or tipped onto an edge is not; at rest, slower than
# PLACED_MAX_SPEED, which a carried or bouncing cube exceeds; let go, touched by no link of the
# robot and the fingers open wider than PLACED_MIN_FINGERS, so that closed fingers beside or on
# top of it do not count; all of it for PLACED_STEPS consecutive steps, so that a cube still
# rocking, or nudged by the rising fingers, does not pass on one lucky step.
PLACED_HEIGHT_TOLERANCE = 0.003
PLACED_MAX_SPEED = 0.01
PLACED_MIN_FINGERS = OBJECT_SIZE + 0.005
PLACED_STEPS = 5
# The end effector's aim is kept in this box (metres), which the camera sees: a student that
# steers away cannot take the fingers out of the image, from where it could not find its way back.
WORKSPACE_LOW = (-0.05, -0.22, 0.0)
WORKSPACE_HIGH = (0.3, 0.22, 0.2)
# A test-time push (`push` > 0): for PUSH_STEPS steps from a step drawn in PUSH_START, the arm's aim
# moves `push` metres in all along a horizontal direction drawn per episode, whatever the driver
# commands (it still opens or closes the fingers); the hand lags its aim. PUSH_START lies within the
# expert's episodes, so the push lands while reaching, grasping or carrying (docs/studies/franka_push.md).
PUSH_START = (3, 12)
PUSH_STEPS = 2
# Colours whose grays (common.image.to_grayscale, lit from the camera) keep the parts apart in the


@dataclass(frozen=True)
class Camera:
    """A fixed pinhole camera, as PyBullet's computeViewMatrixFromYawPitchRoll takes it.

    The default looks down at 55 degrees from beyond the goal (the +x side), back at the robot,
    framed tightly (by looking at rendered frames) around the start range and the goal so that
    the cube is about 4 pixels wide in a 64 x 64 image; from this side the cube stays visible
    below the fingers while they grasp and carry it (from the old 45-degree front-right view,
    0.75 m away, it was about 3 pixels wide and the hand hid it).

    Attributes:
        target: the point looked at (x, y, z).
        distance: from the camera to `target`.
        yaw: degrees about z; 0 puts the camera on the -y side looking along +y, 90 on the +x
            side looking back at the robot.
        pitch: degrees, negative looks down.
        fov: vertical field of view, degrees.
    """

    target: tuple[float, float, float] = (0.08, 0.0, 0.09)
    distance: float = 0.5
    yaw: float = 90.0
    pitch: float = -55.0
    fov: float = 45.0

    def view_matrix(self) -> tuple[float, ...]:
        """The 4x4 view matrix, column-major as PyBullet wants it."""
        return tuple(
            p.computeViewMatrixFromYawPitchRoll(
                cameraTargetPosition=self.target,
                distance=self.distance,
                yaw=self.yaw,
                pitch=self.pitch,
                roll=0.0,
                upAxisIndex=2,
            )
        )

    def eye(self) -> np.ndarray:
        """The camera's position (x, y, z)."""
        view = np.array(self.view_matrix()).reshape(4, 4).T
        return -view[:3, :3].T @ view[:3, 3]

    def projection_matrix(self) -> tuple[float, ...]:
        """The 4x4 projection matrix for a square image."""
        # Near and far planes close around the scene for depth precision (the goal square lies 1 mm
        # above the table), the far one still beyond the floor's edge.
        return tuple(p.computeProjectionMatrixFOV(fov=self.fov, aspect=1.0, nearVal=0.05, farVal=10.0))

    def light_direction(self) -> tuple[float, ...]:
        """Light from the camera: every face it sees is about equally bright, so the cube's sides do
        not darken to the goal's gray (with PyBullet's default light they did: 87 against 80)."""
        return tuple(self.eye() - np.array(self.target))


# A wide view from the front-left that shows the whole arm, the start range and the goal: for videos
# a person watches, where the policy's camera, behind the goal, shows the arm mostly from its hand.
OVERVIEW_CAMERA = Camera(target=(-0.15, 0.0, 0.15), distance=1.1, yaw=40.0, pitch=-30.0, fov=45.0)
RENDER_VIEWS = ("policy", "overview", "both")


def _check_args(
    render_modes: list[str], render_mode: str | None, image_size: int, render_view: str, success: str, push: float
) -> None:
    """Raise ValueError naming the first of FrankaPickEnv's arguments that is out of its range."""
    # PyBullet's GUI needs an X server; without one it does not fail but ends the whole process.
    check_env_args(render_modes, render_mode, image_size, ("DISPLAY",))
    if render_view not in RENDER_VIEWS:
        raise ValueError(f"render_view must be one of {', '.join(RENDER_VIEWS)}, got {render_view!r}")
    if success not in SUCCESS_MODES:
        raise ValueError(f"success must be one of {', '.join(SUCCESS_MODES)}, got {success!r}")
    if not 0 <= push <= PUSH_STEPS * MAX_EE_STEP:  # further, the arm's action bound would cut it short
        raise ValueError(f"push must be in [0, {PUSH_STEPS * MAX_EE_STEP:g}] metres, got {push}")


class FrankaPickEnv(gym.Env):
    """Pick the cube and put it on the goal square, seen through a fixed grayscale camera.

    Built like panda-gym's RobotTaskEnv from a robot and a task (here `PickScene`, `self.scene`),
    but with image observations instead of its Dict of state vectors.

    Args:
        image_size: side of the square observation image, in pixels.
        max_steps: steps before the episode is truncated; None: MAX_STEPS of the success criterion.
        obj_range: the cube starts uniformly at 0 <= x <= obj_range, -obj_range <= y <= obj_range.
        distance_threshold: success when the cube centre is closer than this to the goal.
        render_mode: None, "rgb_array" (render() returns a `render_size` RGB frame) or "human"
            (the PyBullet GUI; needs a display).
        render_size: side of the frames render() returns.
        camera: the fixed camera of the observation.
        render_view: what render() shows: "policy" (the observation's camera), "overview"
            (OVERVIEW_CAMERA, the whole arm, object and goal) or "both" side by side.
        variant: "pick" (the cube to the goal) or "sort" (a cube or a sphere, each to its own goal).
        goal_mode: "fixed" (DEFAULT_GOAL), or "random": the pick variant's goal square is drawn anew each episode.
        success: "near" (the cube's centre within `distance_threshold` of the goal, even in the
            fingers: the report's criterion) or "placed" (put down there and let go, see `_placed`).
        push: if > 0, every episode's end effector is pushed this far (metres) at a seeded step
            in a seeded direction (PUSH_START, PUSH_STEPS): a perturbation that every driver of an
            episode seed meets alike, for testing recovery. Training leaves it at 0.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 25}

    def __init__(
        self,
        image_size: int = 64,
        max_steps: int | None = None,
        obj_range: float = 0.15,
        distance_threshold: float = 0.05,
        render_mode: str | None = None,
        render_size: int = 256,
        camera: Camera | None = None,
        render_view: str = "policy",
        variant: str = "pick",
        goal_mode: str = "fixed",
        success: str = "near",
        push: float = 0.0,
    ) -> None:
        _check_args(self.metadata["render_modes"], render_mode, image_size, render_view, success, push)
        self.success = success
        self.push = float(push)
        self._push_at, self._push_step = -1, np.zeros(3)  # when, and the aim's move per step
        self.image_size = int(image_size)
        self.max_steps = MAX_STEPS[success] if max_steps is None else int(max_steps)
        self.render_size = int(render_size)
        self.camera = camera or Camera()
        self.render_view = render_view
        # PyBullet's GUI only for a window; otherwise DIRECT with the CPU (Tiny) renderer.
        with redirected_output():  # PyBullet's banner at connect
            self.sim = PyBullet(render_mode="human" if render_mode == "human" else "rgb_array", renderer="Tiny")
        self.render_mode = render_mode
        self.robot = LowPolyPanda(self.sim, block_gripper=False, base_position=np.array(ROBOT_BASE), control_type="ee")
        self.scene = self._make_scene(obj_range, distance_threshold, variant, goal_mode)
        # getCameraImage's arguments, computed once per camera.
        self._views = {
            name: (cam.view_matrix(), cam.projection_matrix(), cam.light_direction())
            for name, cam in (("policy", self.camera), ("overview", OVERVIEW_CAMERA))
        }
        if render_mode == "human":
            self.sim.place_visualizer(
                np.array(self.camera.target), self.camera.distance, self.camera.yaw, self.camera.pitch
            )
        self.observation_space = gym.spaces.Box(0, 255, (1, self.image_size, self.image_size), np.uint8)
        self.action_space = self.robot.action_space
        self._steps = 0
        self._placed_steps = 0  # consecutive steps the cube has lain placed (see _placed)

    def _make_scene(self, obj_range: float, distance_threshold: float, variant: str, goal_mode: str) -> Task:
        """The scene's bodies and goals (a variant with other bodies builds its own)."""
        return PickScene(
            self.sim, obj_range=obj_range, distance_threshold=distance_threshold, variant=variant, goal_mode=goal_mode
        )

    @property
    def distance_threshold(self) -> float:
        """Success radius around the goal, metres."""
        return self.scene.distance_threshold

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a new episode: the arm in panda-gym's neutral pose (fingers closed), the cube at rest.

        Args:
            seed: seeds the cube's start draw.
            options: {"object_xy": (x, y)} places the object instead of drawing its start;
                {"shape": "cube" | "sphere"} chooses the sort task's object.

        Returns:
            (observation, info).
        """
        gym.Env.reset(self, seed=seed)
        # The scene draws from the env's generator: panda-gym's RobotTaskEnv.reset gives it fresh
        # entropy on an unseeded reset, which would make episodes after the first irreproducible.
        self.scene.np_random = self.np_random
        with self.sim.no_rendering():
            self.robot.reset()
            self.scene.reset((options or {}).get("object_xy"), (options or {}).get("shape"))
        if self.push > 0:  # drawn after the scene, so that the episode's start is the unpushed one's
            self._push_at = int(self.np_random.integers(PUSH_START[0], PUSH_START[1] + 1))
            angle = self.np_random.uniform(0.0, 2.0 * np.pi)
            self._push_step = self.push / PUSH_STEPS * np.array([np.cos(angle), np.sin(angle), 0.0])
        self._steps = 0
        self._placed_steps = 0
        return self._get_obs(), self._info(self._placed())

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply the end-effector action for one step (0.04 s), its aim kept in the workspace box.

        Returns:
            (observation, reward, terminated, truncated, info): reward is panda-gym's sparse one,
            0 on success and -1 otherwise; terminated on success, by the `success` criterion.
        """
        a = np.asarray(action, dtype=np.float32).reshape(self.action_space.shape)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {action!r}")
        a = np.clip(a, self.action_space.low, self.action_space.high)
        ee = self.robot.get_ee_position()
        pushed = self.push > 0 and self._push_at <= self._steps < self._push_at + PUSH_STEPS
        aim = np.clip(ee + (self._push_step if pushed else MAX_EE_STEP * a[:3]), WORKSPACE_LOW, WORKSPACE_HIGH)
        a[:3] = (aim - ee) / MAX_EE_STEP
        self.robot.set_action(a)
        self.sim.step()
        self._steps += 1
        placed = self._placed()
        self._placed_steps = self._placed_steps + 1 if placed else 0
        info = self._info(placed)
        terminated = info["success"]
        truncated = not terminated and self._steps >= self.max_steps
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), 0.0 if terminated else -1.0, terminated, truncated, info

    def _info(self, placed: bool) -> dict[str, Any]:
        """The true state; `placed` is whether the cube lies placed at this step (see _placed)."""
        obj = self.sim.get_base_position("object")
        goal = self.scene.get_goal()
        distance = float(np.linalg.norm(obj - goal))
        near = distance < self.scene.distance_threshold
        return {
            "ee": self.robot.get_ee_position(),
            "fingers": float(self.robot.get_fingers_width()),
            "object": obj,
            "goal": goal,
            "distance": distance,
            "grasp": self._grasped(),
            "shape": self.scene.shape,
            "placed": placed,
            "success": near if self.success == "near" else self._placed_steps >= PLACED_STEPS,
        }

    def _placed(self) -> bool:
        """Whether the cube lies placed on the goal at this step (the "placed" criterion, once held PLACED_STEPS steps).

        That is: its centre within the success radius of the goal's and within PLACED_HEIGHT_TOLERANCE
        of its resting height, slower than PLACED_MAX_SPEED, touched by no link of the robot, and
        the fingers open wider than PLACED_MIN_FINGERS.
        """
        client = self.sim.physics_client
        robot, obj = self.sim._bodies_idx["panda"], self.sim._bodies_idx["object"]
        position = self.sim.get_base_position("object")
        return bool(
            np.linalg.norm(position - self.scene.get_goal()) < self.scene.distance_threshold
            and abs(position[2] - OBJECT_SIZE / 2) < PLACED_HEIGHT_TOLERANCE
            and np.linalg.norm(client.getBaseVelocity(obj)[0]) < PLACED_MAX_SPEED
            and self.robot.get_fingers_width() > PLACED_MIN_FINGERS
            and not client.getContactPoints(bodyA=robot, bodyB=obj)
        )

    def _grasped(self) -> bool:
        """Whether both fingers touch the cube."""
        client = self.sim.physics_client
        robot, obj = self.sim._bodies_idx["panda"], self.sim._bodies_idx["object"]
        return all(
            len(client.getContactPoints(bodyA=robot, bodyB=obj, linkIndexA=int(finger))) > 0
            for finger in self.robot.fingers_indices
        )

    def _camera_image(self, size: int, view: str = "policy") -> np.ndarray:
        """The RGB image (size, size, 3) of the policy's camera or of the overview camera."""
        return self.camera_image(size, view)[0]

    def _view_arguments(self, view: str) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """getCameraImage's view matrix, projection matrix and light direction for the camera `view`."""
        return self._views[view]

    def camera_image(
        self, size: int, view: str = "policy", bodies: bool = False
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The RGB image (size, size, 3) of a camera and, if `bodies`, the body id each pixel shows (-1: none).

        Without shadows, and without the body mask unless asked for: both cost render time and
        the observation needs neither.
        """
        view_matrix, projection, light = self._view_arguments(view)
        _, _, rgba, _, mask = self.sim.physics_client.getCameraImage(
            size,
            size,
            viewMatrix=view_matrix,
            projectionMatrix=projection,
            lightDirection=light,
            shadow=0,
            flags=0 if bodies else p.ER_NO_SEGMENTATION_MASK,
            renderer=p.ER_TINY_RENDERER,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[..., :3]
        return rgb, np.asarray(mask).reshape(size, size) if bodies else None

    def close(self) -> None:
        self.sim.close()

    def _get_obs(self) -> np.ndarray:
        return to_grayscale(self._camera_image(self.image_size))

    def render(self) -> np.ndarray | None:
        """rgb_array: the render_view's RGB frame, (render_size, render_size, 3), twice as wide for "both".

        human: keep the GUI at real time.
        """
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode")
            return None
        if self.render_mode == "rgb_array":
            views = ("policy", "overview") if self.render_view == "both" else (self.render_view,)
            return np.concatenate([self._camera_image(self.render_size, v) for v in views], axis=1)
        time.sleep(self.sim.dt)
        return None
