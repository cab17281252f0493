"""Shared conventions of both generators: dancer-to-robot scale, placement, lead-in/out.

* **Scale** (ARCHITECTURE.md): the dancer's horizontal positions (landings, mid-points) and
  squat depths are multiplied by robot leg length / dancer leg length; yaws are unchanged.
* **Placement**: the robot starts in its standing posture centred on the dancer's initial
  feet (their midpoint and mean heading), with its own foot spacing.
* **Lead-in / lead-out**: the motion starts and ends with at least ``lead_s`` [s] of standing
  still; task times are shifted by the lead-in.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from .mocap.capture import Capture
from .tasks.model import MidPoint, Squat, Stand, Step, TaskSequence


def dancer_leg_length(capture: Capture, markers, floor_z: float = 0.0) -> float:
    """Dancer's leg length [m]: median height of the hip points above the floor.

    ``markers`` is a :class:`~ocp_dance.mocap.markers.MarkerMap`. With hip joint centres
    (skeletons) this is the hip height; with ASIS markers it is ~3-5 cm more, a bias shared by
    both methods. Falls back to the pelvis points.
    """
    roles = [r for r in ("left_hip", "right_hip") if markers.has(r)] or ["pelvis"]
    z = np.concatenate([markers.points(capture, r)[:, 2] for r in roles]) - floor_z
    z = z[np.isfinite(z)]
    return float(np.median(z))


def robot_sequence(seq: TaskSequence, robot, scale: float, lead_s: float = 1.0) -> TaskSequence:
    """The dancer's task sequence in the robot's space and time base.

    Args:
        seq: recognized sequence (dancer's lengths and times).
        robot: registry robot (its standing foot spacing ``foot_y`` and ``h_w`` are used).
        scale: length scale (robot / dancer).
        lead_s: [s] standing time added before the first and after the last task.

    Returns:
        a new sequence: times shifted by ``lead_s`` and extended, r_f, r1 and d1 scaled, the
        initial feet at the dancer's initial feet midpoint and heading with the robot's spacing.
    """
    out: list = []
    for t in seq.tasks:
        t = copy.deepcopy(t)
        t.t0 += lead_s
        t.tf += lead_s
        if isinstance(t, Step):
            t.r_f = [scale * x for x in t.r_f]
            if t.mid is not None:
                t.mid = MidPoint(t.mid.t1 + lead_s, [scale * x for x in t.mid.r1], list(t.mid.rpy1))
        elif isinstance(t, Squat):
            t.t1 += lead_s
            t.d1 *= scale
        out.append(t)
    seq_tasks = sorted([t for t in out if not isinstance(t, Squat)], key=lambda x: x.t0)
    # extend the STEP/STAND sequence with the lead-in and lead-out
    if seq_tasks and isinstance(seq_tasks[0], Stand):
        seq_tasks[0].t0 = 0.0
    else:
        out.append(Stand(0.0, lead_s))
    end = max(t.tf for t in out)
    if seq_tasks and isinstance(seq_tasks[-1], Stand):
        seq_tasks[-1].tf = end + lead_s
    else:
        out.append(Stand(end, end + lead_s))
    L = np.asarray(seq.initial["left_sole"], float)
    R = np.asarray(seq.initial["right_sole"], float)
    yaw = math.atan2(math.sin(L[2]) + math.sin(R[2]), math.cos(L[2]) + math.cos(R[2]))
    mid = 0.5 * (L[:2] + R[:2])
    lat = np.array([-math.sin(yaw), math.cos(yaw)]) * robot.foot_y
    initial = {
        "left_sole": [*(mid + lat).tolist(), yaw],
        "right_sole": [*(mid - lat).tolist(), yaw],
        "waist_height": float(robot.execution.h_w),
    }
    extra = dict(seq.extra)
    extra["robot_space"] = {"robot": robot.name, "scale": scale, "lead_s": lead_s}
    return TaskSequence(seq.source, seq.rate_hz, sorted(out, key=lambda x: x.t0), initial, dict(seq.thresholds), extra)
