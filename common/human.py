"""A person as the expert: human-gated DAgger (HG-DAgger, Kelly et al. 2019) in a pygame window.

The student drives. The person watches the world in a window and takes over by holding the
takeover key (space; on path2d also a mouse button); while they hold it they steer with the
task's keys, and when they let go the student drives again. As in HG-DAgger, the labels are the
person's actions during takeovers: a person gives no label for the steps the student drives
alone. So a person is two pieces of the collection (common/gates.py): `PersonGate`, the
gate ("a key is held"), and `TeachingWindow.label`, the labeller ("the keys").

    Esc or Q   quit: the iteration ends here and keeps what was labelled; the run stays resumable
    P          pause and resume

pygame's dummy video driver runs the window headless, so a scripted person can post key events
(`TeachingWindow.before_step`); the window tracks the keys from the events, never from
pygame.key.get_pressed(), which that driver does not feed.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from common.gates import RobotGate, StopCollection, Turn, action_distance, expert_drives

WINDOW_SIDE = 512  # pixels of the world view: large enough to drive by
PANEL_WIDTH = 224  # the policy's image and the status beside it
TAKEOVER_KEYS = ("space",)
WAIT_SLICE = 0.05  # seconds: the longest the window goes unanswered while it keeps a slow pace


@dataclass
class Controls:
    """What the person is doing with the keyboard and the mouse, tracked from pygame's events.

    Attributes:
        held: names of the keys held down (pygame.key.name: "space", "up", "w", ...).
        was_taking_over: the takeover key was held at the last step.
        pointer: where the mouse is over the world view, as fractions (x, y) of its side, or None.
        dragging: a mouse button is held over the world view.
    """

    held: set[str] = field(default_factory=set)
    toggled: set[str] = field(default_factory=set)  # keys pressed an odd number of times this episode
    pointer: tuple[float, float] | None = None
    dragging: bool = False
    was_taking_over: bool = False

    @property
    def taking_over(self) -> bool:
        return self.dragging or any(key in self.held for key in TAKEOVER_KEYS)


@dataclass(frozen=True)
class Teaching:
    """What a task tells the window: how to watch its world and how the keys steer it.

    Attributes:
        env_kwargs: added to the env's kwargs for the window's env (e.g. an overview camera);
            render_mode="rgb_array" is always added.
        steer: (controls, info, bound) -> the action the person gives, inside the action space
            whose upper bound is `bound`.
        keys_for: (action, controls, bound) -> the keys to hold, and those to press once, that
            steer nearest to `action`: what a scripted person presses (ScriptedPerson).
        keys_help: one line per key, shown in the window.
    """

    env_kwargs: dict[str, Any]
    steer: Callable[[Controls, dict[str, Any], np.ndarray], np.ndarray]
    keys_for: Callable[[np.ndarray, Controls, np.ndarray], tuple[set[str], set[str]]]
    keys_help: tuple[str, ...]


def display_problem() -> str | None:
    """Why no window can open here, or None: a person needs a display, whatever SDL's video driver."""
    from common.display import check_env_args

    try:
        check_env_args(["human"], "human", 64, ("DISPLAY", "WAYLAND_DISPLAY"))
    except RuntimeError as e:
        return str(e).replace("render_mode='human'", "--expert human")
    return None


class WindowError(RuntimeError):
    """The window cannot open (a display that refuses, an unusable SDL video driver)."""


class Script(Protocol):
    """Posts key events for a person who is not there (TeachingWindow.before_step)."""

    def begin(self) -> None:
        """Start an iteration afresh."""

    def __call__(self, window: TeachingWindow, info: dict[str, Any]) -> None:
        """Post this step's events into `window`'s queue."""


class TeachingWindow(gym.Wrapper):
    """The collection env, shown to a person in a window at `fps` steps per second.

    Args:
        env: the task's env with render_mode="rgb_array" (its render() is the world view).
        teaching: the task's keys.
        fps: steps per second, a pace a person can follow.
    """

    def __init__(self, env: gym.Env, teaching: Teaching, fps: float) -> None:
        super().__init__(env)
        import pygame  # only a window needs it

        self.pygame, self.teaching, self.fps = pygame, teaching, fps
        self.controls = Controls()
        self.before_step: Script | None = None
        self.robot: RobotGate | None = None  # with --ask-rate: the student asks for help, and waits for it
        self.quit = self.paused = False
        self.iteration = self.steps = self.takeovers = self.labels = 0
        self.driver = "student"
        self.obs: np.ndarray | None = None
        self.last_action: np.ndarray | None = None  # executed at the last step; None after a reset
        try:
            pygame.display.init()
            pygame.font.init()
            self.screen = pygame.display.set_mode((WINDOW_SIDE + PANEL_WIDTH, WINDOW_SIDE))
        except pygame.error as e:
            env.close()
            raise WindowError(f"--expert: cannot open a window ({e})") from None
        pygame.display.set_caption("Teach the policy: hold space to take over")
        self.font = pygame.font.Font(None, 22)
        self.waited_until = time.monotonic()

    def begin(self, iteration: int) -> None:
        """Start the collection of `iteration` afresh: no key held, its counts from zero.

        Keys held or pressed while the student trained are dropped, so that an iteration plays
        the same whether the run went on or was resumed before it.
        """
        self.iteration, self.steps, self.takeovers, self.labels = iteration, 0, 0, 0
        self.controls = Controls()
        self.pygame.event.clear()
        if self.before_step is not None:
            self.before_step.begin()

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        self.obs, info = self.env.reset(**kwargs)
        self.controls.toggled.clear()
        self.last_action = None
        return self.obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.last_action = np.asarray(action)
        self.obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
        return self.obs, reward, terminated, truncated, info

    def label(self, info: dict[str, Any]) -> np.ndarray:
        """The person's action at this state: read the keys, draw the window, keep the pace."""
        if self.before_step is not None:
            self.before_step(self, info)
        self._poll()
        while (self.paused or self.asked) and not self.quit:  # the student waits for the person's hand
            self._draw()
            self._wait(1 / 30)
            self._poll()
        self.driver = "person" if self.controls.taking_over else "student"
        self._draw()
        if self.fps:
            self._wait(1 / self.fps)
        return np.asarray(self.teaching.steer(self.controls, info, self.action_space.high), dtype=np.float32)

    @property
    def asked(self) -> bool:
        """The robot asks for help at this step, and the person has not taken over yet."""
        return self.robot is not None and self.robot.asking and not self.controls.taking_over

    def _wait(self, seconds: float) -> None:
        """Keep the pace: wait until `seconds` after the last wait ended, answering the window as it goes.

        The wait is cut into short sleeps, each followed by a look at the window's events, so that a
        close button, Esc, Ctrl-C or SIGTERM acts within one of them however slow the pace.
        """
        deadline = self.waited_until + seconds
        while not self.quit and (left := deadline - time.monotonic()) > 0:
            time.sleep(min(left, WAIT_SLICE))
            self._poll()
        self.waited_until = max(deadline, time.monotonic()) if not self.quit else time.monotonic()

    def _poll(self) -> None:
        pg = self.pygame
        for event in pg.event.get():
            if event.type == pg.QUIT:
                self.quit = True
            elif event.type == pg.KEYDOWN:
                name = pg.key.name(event.key)
                if name in ("escape", "q"):
                    self.quit = True
                elif name == "p":
                    self.paused = not self.paused
                self.controls.held.add(name)
                self.controls.toggled ^= {name}
            elif event.type == pg.KEYUP:
                self.controls.held.discard(pg.key.name(event.key))
            elif event.type in (pg.MOUSEMOTION, pg.MOUSEBUTTONDOWN, pg.MOUSEBUTTONUP):
                x, y = event.pos
                inside = x < WINDOW_SIDE and y < WINDOW_SIDE
                self.controls.pointer = (x / WINDOW_SIDE, y / WINDOW_SIDE) if inside else None
                if event.type == pg.MOUSEBUTTONDOWN:
                    self.controls.dragging = inside
                elif event.type == pg.MOUSEBUTTONUP or not inside:
                    self.controls.dragging = False  # a drag off the world view ends the takeover

    def _draw(self) -> None:
        pg = self.pygame
        self.screen.fill((32, 32, 32))
        world = np.ascontiguousarray(self.env.render())
        surface = pg.surfarray.make_surface(world.transpose(1, 0, 2))
        self.screen.blit(pg.transform.smoothscale(surface, (WINDOW_SIDE, WINDOW_SIDE)), (0, 0))
        if self.obs is not None:  # the policy's gray images (C, H, W), side by side, enlarged
            gray = np.repeat(np.concatenate(list(self.obs), axis=1)[:, :, None], 3, axis=2)
            small = pg.surfarray.make_surface(np.ascontiguousarray(gray.transpose(1, 0, 2)))
            side = PANEL_WIDTH - 32
            self.screen.blit(pg.transform.scale(small, (side, side // len(self.obs))), (WINDOW_SIDE + 16, 16))
        colour = (255, 160, 64) if self.driver == "person" else (160, 220, 160)
        status = "PAUSED" if self.paused else f"driving: {self.driver}"
        lines = [
            ("ROBOT ASKS FOR HELP", (255, 80, 80)) if self.asked else (status, colour),
            (f"iteration {self.iteration}", None),
            (f"step {self.steps}", None),
            (f"takeovers {self.takeovers}", None),
            (f"labels {self.labels}", None),
            ("", None),
            *((line, (180, 180, 180)) for line in self.teaching.keys_help),
            ("P pause, Esc quit", (180, 180, 180)),
        ]
        y = PANEL_WIDTH
        for text, fg in lines:
            self.screen.blit(self.font.render(text, True, fg or (230, 230, 230)), (WINDOW_SIDE + 16, y))
            y += 20
        pg.display.flip()

    def close(self) -> None:
        self.pygame.display.quit()
        super().close()


class PersonGate:
    """The person acts while holding the takeover key and labels the steps their keys drove; a quit ends collection."""

    def __init__(self, window: TeachingWindow) -> None:
        self.window = window

    def reset(self, seed: int) -> None:
        pass  # a key held across a new episode is still the same takeover

    def __call__(self, proposed: np.ndarray, expert_action: np.ndarray) -> Turn:
        if self.window.quit:
            raise StopCollection("the person quit")
        controls = self.window.controls
        held = controls.taking_over
        labelled = expert_drives(held, proposed, expert_action)  # the person labels only the steps they drive
        if self.window.robot is not None:
            self.window.robot.answered(held)
        turn = Turn(expert_acts=held, labelled=labelled, takes_over=held and not controls.was_taking_over)
        controls.was_taking_over = held
        self.window.takeovers += turn.takes_over
        self.window.labels += labelled
        return turn


def open_window(
    make_env: Callable[..., gym.Env], env_kwargs: dict[str, Any], teaching: Teaching, fps: float, headless: bool
) -> TeachingWindow:
    """The collection env of a person-taught run: the task's env with its teaching view, in a window.

    Args:
        headless: without a display, draw the window with SDL's dummy driver (for a scripted person).
    """
    if headless and display_problem() is not None:
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    return TeachingWindow(make_env(**env_kwargs, **teaching.env_kwargs, render_mode="rgb_array"), teaching, fps)


class ScriptedPerson:
    """A stand-in for a person, for tests and for trying the window: it posts the key events a person would.

    Whenever the student drives off course, it holds the takeover key and the keys nearest to
    the privileged expert's action for `hold` steps, then lets go. Off course: the action executed
    at the last step differs from the expert's at the state before it by more than `tolerance`
    in some component, in units of its bound (common/gates.py's action_distance). It also
    takes over after `patience` steps without a takeover, so that a student on course still
    gets labels and the iteration ends.

    Args:
        expert: the task's privileged expert.
        tolerance: how far off course the student may drive before the script takes over.
        hold: steps of each takeover.
        patience: steps without a takeover after which it takes over anyway.
        quit_after: post Esc once this many steps are played in the run (0: never).
    """

    def __init__(
        self,
        expert: Callable[[dict[str, Any]], np.ndarray],
        tolerance: float = 0.5,
        hold: int = 5,
        patience: int = 100,
        quit_after: int = 0,
    ) -> None:
        self.expert, self.tolerance, self.hold, self.patience = expert, tolerance, hold, patience
        self.quit_after, self.played = quit_after, 0
        self.begin()

    def begin(self) -> None:
        """Start an iteration: no key held, nothing seen."""
        self.left = self.idle = 0
        self.wanted: np.ndarray | None = None  # the expert's action at the last state
        self.held: set[str] = set()

    def __call__(self, window: TeachingWindow, info: dict[str, Any]) -> None:
        """Post this step's key events into `window`'s queue (TeachingWindow.before_step).

        Where the robot asks for help (`window.robot`), it takes over when asked, and only then.
        """
        bound = window.action_space.high
        executed = window.last_action
        if window.robot is not None:
            if self.left == 0 and window.robot.asking:
                self.left = self.hold
        elif self.left == 0 and self.wanted is not None and executed is not None:
            if action_distance(executed, self.wanted, bound) > self.tolerance or self.idle >= self.patience:
                self.left, self.idle = self.hold, 0
        self.idle += self.left == 0
        self.wanted = self.expert(info)
        hold, press = window.teaching.keys_for(self.wanted, window.controls, bound)
        hold = {*TAKEOVER_KEYS, *hold} if self.left > 0 else set()
        self.left = max(0, self.left - 1)
        self.played += 1
        if self.quit_after and self.played >= self.quit_after:
            press = press | {"escape"}
        for name in self.held - hold:
            self._post(window, "KEYUP", name)
        for name in hold - self.held:
            self._post(window, "KEYDOWN", name)
        if not hold:
            press &= {"escape"}  # the toggles are the script's only while it drives
        for name in press:
            self._post(window, "KEYDOWN", name)
            self._post(window, "KEYUP", name)
        self.held = hold

    @staticmethod
    def _post(window: TeachingWindow, kind: str, name: str) -> None:
        pg = window.pygame
        pg.event.post(pg.event.Event(getattr(pg, kind), key=pg.key.key_code(name)))
