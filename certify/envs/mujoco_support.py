"""Small helpers shared by the MuJoCo environments: headless GL default, packaged assets.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when ``mujoco`` is first
imported, and without a display an unset ``MUJOCO_GL`` aborts the process on the
first render. ``import_mujoco`` therefore defaults ``MUJOCO_GL`` to ``egl`` on a
Linux machine without ``DISPLAY`` (a value the user set is never changed).
"""

from __future__ import annotations

import os
import sys
from importlib import resources
from pathlib import Path
from types import ModuleType


def import_mujoco() -> ModuleType:
    """``import mujoco``, first defaulting ``MUJOCO_GL=egl`` where no display exists."""
    if "mujoco" not in sys.modules and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    return mujoco


def asset_path(name: str) -> Path:
    """Path of a file shipped in ``certify/envs/assets`` (package data)."""
    path = Path(str(resources.files("certify.envs") / "assets" / name))
    if not path.is_file():
        raise FileNotFoundError(f"certify asset {name!r} is missing (expected at {path}); "
                                "is the package installed with its package data?")
    return path
