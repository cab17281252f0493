"""Where installed resources live (example-robot-data's robots folder, shared captures)."""

from __future__ import annotations

import os
import sys
from functools import lru_cache
from pathlib import Path

from .errors import OcpDanceError


@lru_cache(maxsize=1)
def erd_robots_dir() -> Path:
    """The ``robots/`` folder of the installed example-robot-data package.

    The PyPI wheel installs it under ``<site-packages>/cmeel.prefix/share/example-robot-data``;
    ``EXAMPLE_ROBOT_DATA_MODEL_DIR`` overrides.
    """
    env = os.environ.get("EXAMPLE_ROBOT_DATA_MODEL_DIR")
    candidates = [Path(env)] if env else []
    for p in sys.path:
        candidates.append(Path(p) / "cmeel.prefix" / "share" / "example-robot-data" / "robots")
    candidates += [Path(sys.prefix) / "share" / "example-robot-data" / "robots", Path("/opt/openrobots/share/example-robot-data/robots")]
    for c in candidates:
        if (c / "talos_data").is_dir():
            return c
    raise OcpDanceError("example-robot-data: robots folder not found; install it with 'pip install example-robot-data'")


def erd_path(relative: str) -> Path:
    """Absolute path of a file given relative to example-robot-data's ``robots/`` folder."""
    p = Path(relative)
    return p if p.is_absolute() else erd_robots_dir() / p


def shared_mocap_dir() -> Path | None:
    """The real-capture folder: ``$OCP_DANCE_DATA`` or ``../shared/mocap`` beside the repo."""
    env = os.environ.get("OCP_DANCE_DATA")
    if env:
        return Path(env) if Path(env).is_dir() else None
    here = Path(__file__).resolve().parents[1]
    for c in (here.parent / "shared" / "mocap", Path.cwd().parent / "shared" / "mocap"):
        if c.is_dir():
            return c
    return None
