"""Choosing MuJoCo's offscreen GL backend before mujoco is imported (it binds ``MUJOCO_GL`` at import)."""

from __future__ import annotations

import ctypes.util
import os

__all__ = ["prefer_egl"]


def prefer_egl() -> str | None:
    """Set ``MUJOCO_GL=egl`` when the caller chose no backend and an EGL library is installed.

    Call before anything imports mujoco. Without EGL the variable stays unset, so mujoco still imports and only
    rendering fails (with :class:`~unitracker.eval.mujoco_sim.RenderUnavailableError`), instead of the import.

    Returns:
        The backend in effect (None: mujoco's default).
    """
    if "MUJOCO_GL" not in os.environ and ctypes.util.find_library("EGL"):
        os.environ["MUJOCO_GL"] = "egl"
    return os.environ.get("MUJOCO_GL")
