"""Which OpenGL backend MuJoCo renders the cameras with, chosen before MuJoCo is imported.

MuJoCo reads ``MUJOCO_GL`` once, at import. Unset, it uses GLFW, which needs a display: on a
machine without one (a server, CI, a container) the camera process cannot create a context
and dies. So when neither ``MUJOCO_GL`` nor a display (``DISPLAY``, ``WAYLAND_DISPLAY``) is
set, the rig uses EGL (headless; on the CPU through Mesa where there is no GPU). A
``MUJOCO_GL`` that is set is always kept.
"""

from __future__ import annotations

import logging
import os
import sys

log = logging.getLogger(__name__)


def choose_gl_backend() -> str:
    """Set ``MUJOCO_GL=egl`` when it is unset and there is no display; return the backend
    (``glfw`` for MuJoCo's own default). Call it before ``import mujoco`` in this process, or
    before starting a process that renders (a child inherits the environment)."""
    backend = os.environ.get("MUJOCO_GL", "").strip().lower()
    if not backend:
        if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
            return "glfw"
        os.environ["MUJOCO_GL"] = backend = "egl"
        if "mujoco" in sys.modules:  # too late for this process; its children still get it
            log.debug("MUJOCO_GL=egl set after mujoco was imported here")
        log.info("no display and MUJOCO_GL unset: rendering with EGL")
    return backend
