"""Small numeric helpers shared across the package."""

from __future__ import annotations

import numpy as np


def wrap_angle(a):
    """Angle(s) [rad] wrapped to [-pi, pi)."""
    return (np.asarray(a, float) + np.pi) % (2 * np.pi) - np.pi


def planar_pose(M) -> np.ndarray:
    """(3,) [x, y, yaw] of a placement (``pin.SE3``): translation x, y and ``atan2(R[1,0], R[0,0])``."""
    R = M.rotation
    return np.array([M.translation[0], M.translation[1], float(np.arctan2(R[1, 0], R[0, 0]))])


def true_runs(mask: np.ndarray, inclusive: bool = False) -> list[tuple[int, int]]:
    """Index runs where the boolean ``mask`` (N,) is True: ``[start, stop)``, or
    ``[start, last]`` with ``inclusive``."""
    d = np.diff(np.concatenate([[0], np.asarray(mask).astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    if inclusive:
        stops = stops - 1
    return list(zip(starts.tolist(), stops.tolist()))


def cpu_count() -> int:
    """The CPUs this process may run on (its affinity on Linux, else the machine's)."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def env_count(name: str) -> int | None:
    """The positive integer in environment variable ``name``, or None if it is unset or empty.

    Raises:
        InputError: set to anything but a positive integer (names the variable).
    """
    import os

    env = os.environ.get(name)
    if not env:
        return None
    try:
        n = int(env)
    except ValueError:
        n = 0
    if n < 1:
        from .errors import InputError

        raise InputError("environment", name, f"a positive integer, got {env!r}")
    return n
