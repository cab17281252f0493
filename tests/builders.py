"""Hand-built captures with known tasks (independent of the synthetic dancer)."""

from __future__ import annotations

import math

import numpy as np

from ocp_dance.interp import fn
from ocp_dance.mocap.capture import Capture

RATE = 120.0
FOOT_LEN = 0.24  # heel -> toe [m]


def foot_markers(prefix: str, ref: np.ndarray, yaw: np.ndarray) -> dict[str, np.ndarray]:
    """Heel/toe/ankle markers of a flat foot whose reference point (heel-toe midpoint) is ref.

    ref: (N, 3) with z the height of the sole; yaw: (N,) [rad].
    """
    fwd = np.stack([np.cos(yaw), np.sin(yaw), 0 * yaw], axis=1)
    lat = np.stack([-np.sin(yaw), np.cos(yaw), 0 * yaw], axis=1) * (1 if prefix == "L" else -1)
    up = np.array([0, 0, 1.0])
    return {
        f"{prefix}HEE": ref - 0.5 * FOOT_LEN * fwd + 0.03 * up,
        f"{prefix}TOE": ref + 0.5 * FOOT_LEN * fwd + 0.03 * up,
        f"{prefix}ANK": ref - 0.3 * FOOT_LEN * fwd + 0.035 * lat + 0.08 * up,
    }


def step_track(t, t0, tf, p0, pf, lift=0.06, mid=None):
    """(N, 3) reference-point track: still, f_n swing from p0 to pf in [t0, tf], still."""
    p0, pf = np.asarray(p0, float), np.asarray(pf, float)
    out = np.empty((len(t), 3))
    knots = [(t0, p0), ((t0 + tf) / 2, (p0 + pf) / 2 + [0, 0, lift]), (tf, pf)]
    if mid is not None:
        knots[1] = (mid[0], np.asarray(mid[1], float))
    f = fn(*knots)
    out[:] = np.where((t < t0)[:, None], p0, pf)
    m = (t >= t0) & (t <= tf)
    out[m] = f(t[m])
    return out


def two_step_capture(noise: float = 0.0, seed: int = 0, duration: float = 6.0, kick_hold: float = 0.0):
    """Left step forward (1.0-1.6 s), right kick then step (2.2-2.9+hold s), a squat (3.5-4.7 s).

    Returns (capture, truth dict).
    """
    t = np.arange(0, duration, 1 / RATE)
    lp = step_track(t, 1.0, 1.6, [0, 0.1, 0], [0.3, 0.12, 0])
    r_t1 = 2.55
    rp = step_track(t, 2.2, 2.9, [0, -0.1, 0], [0.45, -0.05, 0], mid=(r_t1, [0.35, -0.1, 0.40]))
    if kick_hold > 0:  # hold the kick pose in the air for kick_hold seconds
        t_hold = t.copy()
        t_hold[t > r_t1] = np.maximum(r_t1, t[t > r_t1] - kick_hold)
        rp = step_track(t_hold, 2.2, 2.9, [0, -0.1, 0], [0.45, -0.05, 0], mid=(r_t1, [0.35, -0.1, 0.40]))
    ryaw = fn((2.2, 0.0), (2.9 + kick_hold, math.radians(30)))(t)
    pts = {}
    pts.update(foot_markers("L", lp, np.zeros_like(t)))
    pts.update(foot_markers("R", rp, ryaw))
    h = 0.9 * np.ones_like(t)
    sq = fn((3.5, 0.9), (4.1, 0.7), (4.7, 0.9))
    m = (t > 3.5) & (t < 4.7)
    h[m] = sq(t[m])
    c = 0.5 * (lp + rp)
    wyaw = 0.5 * ryaw
    fwd = np.stack([np.cos(wyaw), np.sin(wyaw), 0 * t], 1)
    lat = np.stack([-np.sin(wyaw), np.cos(wyaw), 0 * t], 1)
    base = np.stack([c[:, 0], c[:, 1], h], 1)
    pts["LASI"] = base + 0.05 * fwd + 0.12 * lat
    pts["RASI"] = base + 0.05 * fwd - 0.12 * lat
    pts["LPSI"] = base - 0.10 * fwd + 0.05 * lat
    pts["RPSI"] = base - 0.10 * fwd - 0.05 * lat
    pts["C7"] = base + [0, 0, 0.5]
    pts["LFHD"] = base + [0.05, 0.05, 0.75]
    pts["RFHD"] = base + [0.05, -0.05, 0.75]
    if noise:
        rng = np.random.default_rng(seed)
        pts = {k: v + rng.normal(0, noise, v.shape) for k, v in pts.items()}
    truth = {
        "steps": [
            ("left", 1.0, 1.6, [0.3, 0.22], 0.0),
            ("right", 2.2, 2.9 + kick_hold, [0.15, -0.17], math.radians(30)),
        ],
        "mid": [False, True],
        "squat": (3.5, 4.1, 4.7, 0.2),
        "psi_f_right": math.radians(15),
    }
    return Capture(t, pts, RATE, "two_step_test"), truth
