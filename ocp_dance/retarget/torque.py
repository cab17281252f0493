"""Keep the retargeted upper body inside the joints' torque limits.

A dancer lifts her arms sideways without effort; Talos's shoulder roll (22 N m in its URDF)
cannot hold its 7-joint arm much above 45 degrees from vertical, and its torso pitch joint
(78 N m) cannot hold the whole upper body leaning far forward. A position servo asked for more
than its limit sags, and the arm's fall disturbs the balance (on the default dance the
shoulder rolls would need up to 2.4 times their limit, the torso pitch 1.7 times).

:func:`limit_upper_body_torque` scales each part of the upper body back toward the robot's
standing upper body where its inverse-dynamics torques exceed ``(1 - margin)`` of the effort
limits:

1. the parts are the upper body's subtrees: each arm (and the head) below the torso, and the
   torso joints above them (which carry the arms: handled after the arms);
2. per sample, the torques are ``rnea(q, v, a)`` of the upper body moving (its velocities and
   accelerations by central differences) on the standing legs and base at rest, or on the
   given ``body_q``; the base's own accelerations are what ``margin`` leaves room for;
3. a part over its limit at sample k gets the largest factor ``alpha_k`` in [0, 1] (bisection)
   with ``q = rest + alpha_k (q_retargeted - rest)`` inside the limits (for the torso, the
   factor scales the whole upper body: arms held forward load the torso pitch whatever the
   torso's own angle);
4. the factors are smoothed to stay smooth in time (a running minimum over ``6 sigma``, then a
   Gaussian of ``sigma``, so the smoothed factor is below the one needed at every sample), and
   the whole check repeats on the new trajectory (its accelerations changed) until nothing is
   over the limit or ``max_rounds``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["TorqueLimitReport", "limit_upper_body_torque", "upper_body_parts"]


@dataclass
class TorqueLimitReport:
    """What the limiter did: per part, the smallest factor applied and the samples scaled; the
    worst torque ratio |tau| / effort before and after."""

    parts: dict = field(default_factory=dict)
    ratio_before: float = 0.0
    ratio_after: float = 0.0
    rounds: int = 0


def upper_body_parts(robot) -> dict[str, list[int]]:
    """Columns of ``robot.upper_body_joints`` per part: ``torso``, the joints at or above the
    upper body's branching points (a joint with more than one upper-body child), and one part
    per branch below them (an arm, the head), named after the branch's first joint."""
    model = robot.model
    ids = [model.getJointId(n) for n in robot.upper_body_joints]
    col = {j: c for c, j in enumerate(ids)}
    branching = [j for j in ids if sum(1 for k in ids if model.parents[k] == j) > 1]
    torso = [j for j in ids if any(j in model.supports[b] for b in branching)]
    parts: dict[str, list[int]] = {}
    if torso:
        parts["torso"] = sorted(col[j] for j in torso)
    for j in ids:
        if j in torso or model.parents[j] in ids and model.parents[j] not in torso:
            continue  # a torso joint, or inside a branch (not its first joint)
        parts[model.names[j]] = sorted(col[k] for k in ids if j in model.supports[k])
    return parts


def _rnea_upper(robot, data, q_body, uk, vk, ak, q_idx, v_idx) -> np.ndarray:
    """Upper-body torques of one sample: the upper body at ``uk``, ``vk``, ``ak`` on the base and
    legs of ``q_body`` at rest."""
    import pinocchio as pin

    model = robot.model
    q = q_body.copy()
    q[q_idx] = uk
    v, a = np.zeros(model.nv), np.zeros(model.nv)
    v[v_idx], a[v_idx] = vk, ak
    return pin.rnea(model, data, q, v, a)[v_idx]


def limit_upper_body_torque(robot, t: np.ndarray, upper_q: np.ndarray, margin: float = 0.3,
                            body_q: np.ndarray | None = None, sigma_s: float = 0.15,
                            max_rounds: int = 6) -> tuple[np.ndarray, TorqueLimitReport]:
    """Scale the parts of the upper body back toward the standing upper body where their torques
    exceed ``(1 - margin)`` of the URDF effort limits (see the module docstring).

    Args:
        robot: registry robot.
        t: (N,) [s] uniform sample times.
        upper_q: (N, J) upper-body joint angles in ``robot.upper_body_joints`` order.
        margin: fraction of each effort limit left for the base's accelerations.
        body_q: (N, nq) configurations giving base and legs per sample (default: standing).
        sigma_s: [s] smoothing of the factors.
        max_rounds: check-and-scale rounds at most.

    Returns:
        ``(upper_q_out, report)``.
    """
    from scipy.ndimage import gaussian_filter1d, minimum_filter1d

    t = np.asarray(t, float)
    uq0 = np.array(upper_q, float)
    n = len(t)
    if n < 3:
        return uq0, TorqueLimitReport()
    dt = float(t[1] - t[0])
    model = robot.model
    data = model.createData()
    q_idx = np.asarray(robot.upper_body_q)
    v_idx = np.asarray(robot.upper_body_v)
    effort = np.asarray(model.effortLimit, float)[v_idx]
    limited = effort > 0
    cap = np.where(limited, (1.0 - margin) * effort, np.inf)
    stand = robot.standing_q()
    rest = stand[q_idx]
    body = np.tile(stand, (n, 1)) if body_q is None else np.asarray(body_q, float)
    parts = upper_body_parts(robot)
    order = [p for p in parts if p != "torso"] + (["torso"] if "torso" in parts else [])
    alpha = {p: np.ones(n) for p in order}
    report = TorqueLimitReport(parts={p: {"min_factor": 1.0, "samples_scaled": 0} for p in order})
    w = max(1, int(round(6 * sigma_s / dt)))

    every = np.arange(uq0.shape[1])
    blend = {p: (every if p == "torso" else np.asarray(parts[p])) for p in order}  # the torso carries it all

    def current():
        uq = uq0.copy()
        for p in order:  # branches first, then the torso's factor on the whole upper body
            c = blend[p]
            uq[:, c] = rest[c] + alpha[p][:, None] * (uq[:, c] - rest[c])
        return uq

    uq = uq0
    for rnd in range(max_rounds + 1):
        V = np.gradient(uq, dt, axis=0)
        A = np.gradient(V, dt, axis=0)
        tau = np.array([_rnea_upper(robot, data, body[k], uq[k], V[k], A[k], q_idx, v_idx) for k in range(n)])
        ratio = np.abs(tau) / np.where(limited, effort, np.inf)
        if rnd == 0:
            report.ratio_before = float(ratio.max())
        over = np.abs(tau) > cap
        report.ratio_after, report.rounds = float(ratio.max()), rnd
        if not over.any() or rnd == max_rounds:
            break
        for p in order:
            c, b = parts[p], blend[p]
            rows = np.flatnonzero(over[:, c].any(axis=1))
            if len(rows) == 0:
                continue
            need = np.ones(n)
            for k in rows:  # bisection on the factor (the part's rates scaled alike)
                lo, hi = 0.0, 1.0
                for _ in range(10):
                    mid = 0.5 * (lo + hi)
                    uk, vk, ak = uq[k].copy(), V[k].copy(), A[k].copy()
                    uk[b] = rest[b] + mid * (uq[k, b] - rest[b])
                    vk[b] *= mid
                    ak[b] *= mid
                    tk = _rnea_upper(robot, data, body[k], uk, vk, ak, q_idx, v_idx)
                    lo, hi = (mid, hi) if np.all(np.abs(tk[c]) <= cap[c]) else (lo, mid)
                need[k] = lo
            # a running minimum over +-3 sigma, then the Gaussian: below `need` at every sample
            alpha[p] = alpha[p] * gaussian_filter1d(minimum_filter1d(need, w, mode="nearest"), sigma_s / dt,
                                                    mode="nearest")
            report.parts[p]["min_factor"] = float(alpha[p].min())
            report.parts[p]["samples_scaled"] = int(np.sum(alpha[p] < 1 - 1e-9))
        uq = current()
    return uq, report
