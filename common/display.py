"""Checks every task's env constructor opens with: its render mode, its image size, a reachable display."""

from __future__ import annotations

import os
import socket
import sys
from pathlib import Path

from common.image import MAX_IMAGE_SIZE, MIN_IMAGE_SIZE

CONNECT_TIMEOUT = 2.0  # seconds: a display that does not answer by then is taken as unreachable


def check_env_args(
    render_modes: list[str], render_mode: str | None, image_size: int, display_vars: tuple[str, ...]
) -> None:
    """The checks every task's env constructor opens with.

    Args:
        render_modes: the env's metadata["render_modes"].
        render_mode: the one asked for.
        image_size: side of the observation image.
        display_vars: environment variables of which one must be set for render_mode="human".

    Raises:
        ValueError: an unknown render mode or an image size outside [MIN_IMAGE_SIZE, MAX_IMAGE_SIZE].
        RuntimeError: render_mode="human" on Linux without a display, or with one that does not answer.
    """
    if render_mode is not None and render_mode not in render_modes:
        raise ValueError(f"render_mode must be one of {render_modes}, got {render_mode!r}")
    if not MIN_IMAGE_SIZE <= image_size <= MAX_IMAGE_SIZE:
        raise ValueError(f"image_size must be in [{MIN_IMAGE_SIZE}, {MAX_IMAGE_SIZE}], got {image_size}")
    if render_mode != "human" or not sys.platform.startswith("linux"):
        return
    named = {var: os.environ[var] for var in display_vars if os.environ.get(var)}
    if not named:
        raise RuntimeError(
            f"render_mode='human' opens a window, which needs a display; {' and '.join(display_vars)} "
            f"{'is' if len(display_vars) == 1 else 'are'} not set"
        )
    if not any(_reachable(var, value) for var, value in named.items()):
        shown = ", ".join(f"{var}={value}" for var, value in named.items())
        raise RuntimeError(f"render_mode='human': the display ({shown}) cannot be reached")


def _reachable(var: str, value: str) -> bool:
    """Whether the X11 or Wayland display that `var` names accepts a connection.

    Without this check an unreachable X server makes PyBullet's GUI hang, or end the process.
    """
    if var == "WAYLAND_DISPLAY":
        path = Path(value) if os.path.isabs(value) else Path(os.environ.get("XDG_RUNTIME_DIR", "/tmp")) / value
        return _connects(socket.AF_UNIX, str(path))
    host, _, number = value.rpartition(":")
    number = number.split(".")[0]
    if not number.isdigit():
        return False
    if host in ("", "unix"):
        return _connects(socket.AF_UNIX, f"/tmp/.X11-unix/X{number}")
    return _connects(socket.AF_INET, (host, 6000 + int(number)))


def _connects(family: int, address: str | tuple[str, int]) -> bool:
    try:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.settimeout(CONNECT_TIMEOUT)
            s.connect(address)
    except OSError:
        return False
    return True
