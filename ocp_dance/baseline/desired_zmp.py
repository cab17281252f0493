"""The STAND processor's desired ZMP (Nakaoka et al. 2007, §5.5, eqs. 11-14), pure numpy.

* Single support (a STEP): the ZMP is at the support sole centre.
* A STAND between a STEP on support foot A and a STEP on support foot B != A: eq. 11,
  ``f_4<(t0, p0), (t0+t_z, p0), (tf-t_z, pf), (tf, pf)>`` with p0 / pf the centres of A / B;
  if (12) ``(tf - t0) - 4 t_z >= t_p`` the points (13) ``(t0+2t_z, p_c), (tf-2t_z, p_c)`` are
  inserted (f_6), p_c being the centre of both feet.
* A STAND between two STEPs on the same support foot: eq. 14,
  ``f_5<(t0, p0), (t0+t_z, p0), ((t0+tf)/2, p_c), (tf-t_z, p0), (tf, p0)>``; with (12) the
  mid point is replaced by the two points (13) (f_6).

Decisions where the paper is silent:

* "Previous" / "next" STEP means the phase immediately before / after the STAND. A STAND
  without one (first or last task, or next to another STAND or to a gap) uses p_c in its
  place: eq. 11 from p_c, to p_c, or (neither) the constant p_c. This keeps the ZMP
  continuous across consecutive double-support phases.
* Gaps between tasks are implicit STANDs (see :func:`~ocp_dance.tasks.processors.support_phases`).
* A STAND shorter than 3 t_z uses t_z' = (tf - t0) / 3 so that the knot times increase.
* Before the first / after the last task the ZMP holds its end value.
* Positions are those of the STAND's own feet; a sole centre is the foot reference point
  of the task model unless explicit sole-centre tracks are passed.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from ..interp import fn
from ..tasks.model import FEET, TaskSequence
from ..tasks.processors import SupportPhase, TaskTrajectories, support_phases, task_trajectories


def stand_knots(t0: float, tf: float, p0, pf, pc, same_foot: bool, params) -> list[tuple]:
    """Knots ``(t, p)`` of one STAND's desired ZMP (eqs. 11-14, zero knot velocities).

    Args:
        t0, tf: [s] the STAND's interval.
        p0: (2,) [m] centre of the previous STEP's support foot (or p_c).
        pf: (2,) [m] centre of the next STEP's support foot (or p_c).
        pc: (2,) [m] centre of both feet.
        same_foot: eq. 14 (previous and next STEPs on the same support foot) else eq. 11.
        params: :class:`ExecutionParams` (t_z, t_p).

    Returns:
        list of (t, (2,) array), times strictly increasing.
    """
    p0, pf, pc = (np.asarray(p, float)[:2] for p in (p0, pf, pc))
    T = tf - t0
    tz = min(float(params.t_z), T / 3.0)
    pause = T - 4 * params.t_z >= params.t_p  # condition (12)
    head = [(t0, p0), (t0 + tz, p0)]
    if same_foot:
        tail = [(tf - tz, p0), (tf, p0)]
    else:
        tail = [(tf - tz, pf), (tf, pf)]
    if pause:  # (13); (12) implies t_z < T / 4, so tz == t_z here
        middle = [(t0 + 2 * tz, pc), (tf - 2 * tz, pc)]
    elif same_foot:
        middle = [(0.5 * (t0 + tf), pc)]
    else:
        middle = []
    return head + middle + tail


def _feet_at(src, phase: SupportPhase, t: np.ndarray) -> np.ndarray:
    """(2, 2) [left, right] sole centres during a STAND phase."""
    if isinstance(src, TaskTrajectories) or src is None:
        return phase.feet[:, :2]
    i = int(np.clip(np.searchsorted(t, 0.5 * (phase.t0 + phase.tf)), 0, len(t) - 1))
    return np.array([np.asarray(src[s], float)[i, :2] for s in FEET])


def desired_zmp(seq: TaskSequence, traj_or_feet: TaskTrajectories | Mapping[str, np.ndarray] | None,
                params, t: np.ndarray) -> np.ndarray:
    """The desired ZMP trajectory on the floor (paper eqs. 11-14).

    Args:
        seq: the task sequence.
        traj_or_feet: the :class:`TaskTrajectories` of ``seq`` on ``t`` (its STAND feet
            poses are used), or ``{"left": (N, >=2), "right": (N, >=2)}`` world sole-centre
            tracks [m] sampled on ``t`` (e.g. the robot's sole centres), or None (computed
            with :func:`task_trajectories`).
        params: :class:`ExecutionParams` (t_z, t_p).
        t: (N,) [s] increasing sample times.

    Returns:
        (N, 2) [m] desired ZMP (x, y) in the world.
    """
    t = np.asarray(t, float)
    n = len(t)
    src = traj_or_feet
    if src is None:
        src = task_trajectories(seq, params, t)
    phases = support_phases(seq)
    if isinstance(src, TaskTrajectories):
        tracks = {s: src.sole_pos[s][:, :2] for s in FEET}
    else:
        tracks = {s: np.asarray(src[s], float)[:, :2] for s in FEET}
    if not phases:
        return 0.5 * (tracks["left"] + tracks["right"])
    zmp = np.full((n, 2), np.nan)
    for k, ph in enumerate(phases):
        m = (t >= ph.t0) & (t <= ph.tf)
        if not m.any() and ph.is_step:
            continue
        if ph.is_step:
            if isinstance(src, TaskTrajectories):
                zmp[m] = ph.feet[FEET.index(ph.support), :2]
            else:
                zmp[m] = tracks[ph.support][m]
            continue
        feet = _feet_at(src, ph, t)
        pc = feet.mean(axis=0)
        prev = phases[k - 1] if k > 0 and phases[k - 1].is_step else None
        nxt = phases[k + 1] if k + 1 < len(phases) and phases[k + 1].is_step else None
        p0 = feet[FEET.index(prev.support)] if prev else pc
        pf = feet[FEET.index(nxt.support)] if nxt else pc
        same = prev is not None and nxt is not None and prev.support == nxt.support
        if prev is None and nxt is None:
            zmp[m] = pc
            continue
        zmp[m] = fn(*stand_knots(ph.t0, ph.tf, p0, pf, pc, same, params))(t[m])
    # hold the end values outside the sequence
    first = np.searchsorted(t, phases[0].t0, side="left")
    last = np.searchsorted(t, phases[-1].tf, side="right") - 1
    if first < n:
        zmp[:first] = zmp[first]
    if last >= 0:
        zmp[last + 1:] = zmp[last]
    bad = np.isnan(zmp).any(axis=1)  # samples in no phase (grid entirely outside): feet centre
    zmp[bad] = 0.5 * (tracks["left"][bad] + tracks["right"][bad])
    return zmp
