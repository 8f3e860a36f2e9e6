"""MuJoCo's offscreen renderer, chosen once, before robosuite is imported.

Unless ``MUJOCO_GL`` is already set, importing this module sets it: ``osmesa`` (and
``PYOPENGL_PLATFORM``) where libOSMesa is installed, else ``egl`` where Mesa's libEGL is (the
choice robosuite would make itself), else ``disable``, so that MuJoCo loads no GL library at
all. Never a renderer that is not there: the variable is inherited by every process started
afterwards (collection workers, evaluation workers), and MuJoCo, which TorchRL imports, fails
at import when told to use a library that is missing.
"""

from __future__ import annotations

import ctypes.util
import os

NO_GL = ("disable", "disabled", "off", "false", "0")  # MuJoCo's values for "no renderer"

if "MUJOCO_GL" not in os.environ:
    if ctypes.util.find_library("OSMesa") is not None:
        os.environ["MUJOCO_GL"] = "osmesa"
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    elif ctypes.util.find_library("EGL") is not None:
        os.environ["MUJOCO_GL"] = "egl"
    else:
        os.environ["MUJOCO_GL"] = "disable"


def missing_renderer() -> str | None:
    """Why MuJoCo cannot render offscreen here (and what to install), or None when it can."""
    gl = os.environ.get("MUJOCO_GL", "").lower()
    if gl in NO_GL or (gl == "osmesa" and ctypes.util.find_library("OSMesa") is None):
        return (
            f"an offscreen renderer is needed, and MUJOCO_GL={gl}: libOSMesa is not installed "
            "(apt-get install libosmesa6), or set MUJOCO_GL=egl where EGL works"
        )
    return None
