"""Upper-body retargeting: the dancer's anatomical angles -> robot joint trajectories (§6.3).

Nakaoka et al. (2007) §6.3: "each joint angle of the robot is determined from positions of
the several markers related to the joint", then the trajectories are brought under the
angle-range limits (partial scaling) and the angular-velocity limits (Pollard et al. 2002).
Here:

1. :func:`dancer_angles` builds segment frames from marker (or skeleton joint) positions and
   measures the anatomical angles of :data:`ocp_dance.robots.registry.ANATOMICAL_ANGLES`.
2. :func:`retarget_upper_body` maps them through the robot's ``[upper_body_map]``
   (``q = sign * angle + offset``), resamples, and applies :mod:`.limits`.

Frames (all right-handed, columns = x forward, y left, z up in the neutral pose):

* pelvis: y = left_hip - right_hip made horizontal, z = world up, x = y x z.
* chest: y = left_shoulder - right_shoulder, z = the thorax axis made orthogonal to y, x =
  y x z. Thorax axis: mid(CLAV, C7) - mid(STRN, T10) for Plug-in Gait thorax markers, else
  neck - thorax (skeletons), else mid-shoulders - thorax (or pelvis).
* head: with four head markers named ``L?F*``/``R?F*``/``L?B*``/``R?B*`` (Plug-in Gait
  LFHD RFHD LBHD RBHD): y = left - right, x = front - back made orthogonal to y. With a single
  head point: z = head - neck (mid-shoulders without a neck), y = chest y made orthogonal;
  the head yaw is then not observable and ``neck_yaw`` is absent.
* upper arm: z = -(elbow - shoulder) (points up the arm), x = the forearm direction
  (wrist - elbow) made orthogonal to the upper arm; neutral = chest frame (arm hanging, elbow
  flexed straight forward).
* forearm: upper-arm frame rotated by the elbow flexion about its -y axis.

Angles:

* torso yaw/pitch/roll = chest relative to pelvis, neck yaw/pitch/roll = head relative to
  chest, both decomposed as ``Rz(yaw) Ry(pitch) Rx(roll)``.
* shoulder: the upper-arm rotation in the chest frame decomposed in the robot's order:
  ``"yxz"`` = ``Ry(pitch) Rx(roll) Rz(yaw)`` (G1-like), ``"zxz"`` = ``Rz(azimuth) Rx(roll)
  Rz(yaw)`` (Talos-like; roll >= 0 on the left, <= 0 on the right, so the same abduction
  has the same sign as in ``"yxz"``). The first angle comes from the arm direction alone,
  the twist (``shoulder_yaw``) from the forearm plane.
* elbow = angle between upper arm and forearm (0 = straight, >= 0).
* wrist pitch/roll: the hand direction (wrist -> hand) in the forearm frame,
  ``Ry(pitch) Rx(roll)`` applied to the forearm axis; wrist yaw (pronation) from a two-marker
  wrist bar (first track - second track = radial - ulnar styloid, Plug-in Gait WRA/WRB),
  about the forearm axis, 0 with the radial styloid forward (palm facing the thigh).

Singular configurations (arm along the first axis, elbow straight, wrist bar along the
forearm) make an angle unobservable: there it is blended into a time interpolation of its
well-observed neighbours (weight ramping from 0 to 1 over a band of the observability
measure); an angle never well observed is absent.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.signal import butter, filtfilt

from ..errors import InputError
from ..mocap.capture import Capture
from ..mocap.markers import MarkerMap, resolve_markers
from .limits import limit_range, limit_velocity
from ..util import wrap_angle

SIDES = ("left", "right")
#: [Hz] cut-off of the zero-phase low-pass on marker positions (noise ~1 mm).
CUTOFF_HZ = 8.0
#: observability band (measure -> weight 0 .. 1) of the singular angles.
DIR_BAND = (0.10, 0.35)      # |arm direction off the first axis| (sine)
TWIST_BAND = (0.17, 0.50)    # sin(elbow flexion): 10 .. 30 deg
#: [1/s] cost rate of the unusual shoulder-pitch branch (|roll| > pi/2), see _track_pitch.
BRANCH_B_COST = 1.0
#: [rad] upper end of the principal window of the shoulder pitch (backward swing beyond it is
#: anatomically out of reach, so the window's cut never splits a real motion).
PITCH_WINDOW = 2.0
#: [rad] default margin from the position limits; fraction of the URDF speed limit used.
MARGIN = 0.02
V_FRACTION = 0.9


# --------------------------------------------------------------------------------------------
# small geometry helpers, all vectorised over N samples


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def _frame_y(y_hint: np.ndarray, z_hint: np.ndarray) -> np.ndarray:
    """(N, 3, 3) frames, columns x y z: y = y_hint, z = z_hint made orthogonal, x = y x z."""
    y = _unit(y_hint)
    z = _unit(z_hint - np.sum(z_hint * y, -1, keepdims=True) * y)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


def _frame_z(z_hint: np.ndarray, y_hint: np.ndarray) -> np.ndarray:
    """(N, 3, 3) frames: z = z_hint, y = y_hint made orthogonal, x = y x z."""
    z = _unit(z_hint)
    y = _unit(y_hint - np.sum(y_hint * z, -1, keepdims=True) * z)
    return np.stack([np.cross(y, z), y, z], axis=-1)


def _rot(axis: str, a: np.ndarray) -> np.ndarray:
    """(N, 3, 3) elementary rotations about x, y or z by ``a`` (N,) [rad]."""
    a = np.asarray(a, float)
    c, s = np.cos(a), np.sin(a)
    o, i = np.zeros_like(a), np.ones_like(a)
    if axis == "x":
        m = [[i, o, o], [o, c, -s], [o, s, c]]
    elif axis == "y":
        m = [[c, o, s], [o, i, o], [-s, o, c]]
    else:
        m = [[c, -s, o], [s, c, o], [o, o, i]]
    return np.moveaxis(np.array(m), (0, 1), (-2, -1))


def _tr(R: np.ndarray) -> np.ndarray:
    return np.swapaxes(R, -1, -2)


def _apply(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("nij,nj->ni", R, v)


def _zyx(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """yaw, pitch, roll (N,) of ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    pitch = np.arcsin(np.clip(-R[:, 2, 0], -1, 1))
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    return yaw, pitch, roll


_wrap = wrap_angle


def _weight(measure: np.ndarray, band: tuple[float, float]) -> np.ndarray:
    return np.clip((measure - band[0]) / (band[1] - band[0]), 0.0, 1.0)


def _blend(raw: np.ndarray, w: np.ndarray, t: np.ndarray, unwrap: bool = True) -> np.ndarray | None:
    """Angle ``raw`` (N,) trusted with weight ``w``: unwrap over the fully trusted samples
    (unless ``raw`` is already continuous), interpolate them in time, blend the raw value in
    where 0 < w < 1. None if never trusted."""
    good = w >= 1.0
    if not good.any():
        return None
    g = raw[good]
    ref = np.interp(t, t[good], np.unwrap(g) if unwrap else g)
    return ref + w * (_wrap(raw - ref) if unwrap else raw - ref)


def _track_pitch(u: np.ndarray, dt: float) -> np.ndarray:
    """y-x-z shoulder pitch (N,) of arm directions ``u`` (N, 3) (chest frame), on the best branch.

    ``u = Ry(p) Rx(r) (0, 0, -1)`` has two solutions: A = (p, r) with |r| <= pi/2 and
    B = (p + pi, +-pi - r). An arm raised sideways above the horizontal is continuous only
    on B, but B's values are unusual (|r| > pi/2). A two-state Viterbi pass picks the branch
    per sample minimising the jumps between samples, ``(cos r * dp)^2 + dr^2`` [rad^2], plus
    ``BRANCH_B_COST * dt * (|r| - pi/2)^2`` per sample spent on B: short excursions above the
    horizontal stay continuous, long ones switch back to A at the singular crossing.
    Returned values are principal (wrapped), see :data:`PITCH_WINDOW`.
    """
    n = len(u)
    p1 = np.arctan2(-u[:, 0], -u[:, 2])
    r1 = np.arctan2(u[:, 1], np.hypot(u[:, 0], u[:, 2]))
    P = np.stack([p1, p1 + np.pi], axis=1)
    R = np.stack([r1, np.where(r1 >= 0, np.pi, -np.pi) - r1], axis=1)
    node = np.zeros((n, 2))
    node[:, 1] = BRANCH_B_COST * dt * (np.abs(R[:, 1]) - np.pi / 2) ** 2
    cost = node[0].copy()
    back = np.zeros((n, 2), dtype=np.int8)
    for k in range(1, n):
        # trans[i, j]: from branch i at k-1 to branch j at k
        dp = _wrap(P[k][None, :] - P[k - 1][:, None])
        c = np.abs(np.cos(0.5 * (R[k][None, :] + R[k - 1][:, None])))
        trans = (c * dp) ** 2 + (R[k][None, :] - R[k - 1][:, None]) ** 2
        tot = cost[:, None] + trans
        back[k] = np.argmin(tot, axis=0)
        cost = tot[back[k], [0, 1]] + node[k]
    b = np.empty(n, dtype=np.int64)
    b[-1] = int(np.argmin(cost))
    for k in range(n - 1, 0, -1):
        b[k - 1] = back[k, b[k]]
    return P[np.arange(n), b]


def _window(a: np.ndarray, hi: float) -> np.ndarray:
    """Angles wrapped into (hi - 2 pi, hi]."""
    return hi - np.mod(hi - a, 2 * np.pi)


def _canon(a: np.ndarray) -> np.ndarray:
    """Unwrapped angle shifted by 2 pi k so that its median lies in [-pi, pi)."""
    a = np.unwrap(a)
    return a - 2 * np.pi * np.round(np.median(a) / (2 * np.pi))


# --------------------------------------------------------------------------------------------
# marker points


def _lowpass(p: np.ndarray, rate: float) -> np.ndarray:
    fc = min(CUTOFF_HZ, 0.4 * rate)
    b, a = butter(2, fc / (0.5 * rate))
    if len(p) <= 3 * max(len(a), len(b)):
        return p
    return filtfilt(b, a, p, axis=0)


def _filled(p: np.ndarray, t: np.ndarray) -> np.ndarray | None:
    """NaN rows linearly interpolated in time (edges held); None when no valid sample."""
    ok = np.isfinite(p).all(axis=1)
    if not ok.any():
        return None
    if ok.all():
        return p.copy()
    return np.stack([np.interp(t, t[ok], p[ok, k]) for k in range(3)], axis=1)


class _Points:
    """Filtered role points of one capture, computed on demand (None = not available)."""

    def __init__(self, capture: Capture, markers: MarkerMap):
        self.c, self.m, self.t = capture, markers, capture.times
        self._cache: dict[str, np.ndarray | None] = {}

    def track(self, name: str) -> np.ndarray | None:
        key = "#" + name
        if key not in self._cache:
            p = _filled(self.c.point(name), self.t)
            self._cache[key] = None if p is None else _lowpass(p, self.c.rate_hz)
        return self._cache[key]

    def __call__(self, role: str) -> np.ndarray | None:
        if role not in self._cache:
            p = None
            if self.m.has(role):
                p = _filled(self.m.points(self.c, role), self.t)
                if p is not None:
                    p = _lowpass(p, self.c.rate_hz)
            self._cache[role] = p
        return self._cache[role]


def _head_quadrants(names: list[str]) -> dict[str, list[str]] | None:
    """Plug-in-Gait-like head marker names -> {'L','R','F','B'} groups, or None."""
    g: dict[str, list[str]] = {"L": [], "R": [], "F": [], "B": []}
    for n in names:
        u = n.upper()
        if len(u) < 2 or u[0] not in "LR":
            return None
        g[u[0]].append(n)
        rest = u[1:]
        if rest.startswith("F"):
            g["F"].append(n)
        elif rest.startswith("B"):
            g["B"].append(n)
        else:
            return None
    return g if all(g.values()) else None


#: Plug-in Gait thorax markers: the thorax axis runs from mid(STRN, T10) up to mid(CLAV, C7).
_PIG_THORAX = ({"CLAV", "C7"}, {"STRN", "T10"})


def _chest_up(P: "_Points", markers: MarkerMap, ls: np.ndarray, rs: np.ndarray) -> np.ndarray | None:
    """(N, 3) chest 'up' hint: Plug-in Gait thorax axis mid(CLAV, C7) - mid(STRN, T10) when
    those tracks make the thorax role; else neck - thorax (skeleton spine); else
    mid-shoulders - (thorax or pelvis); None when nothing is available."""
    names = {n.upper(): n for n in markers.names("thorax")}
    top, bot = _PIG_THORAX
    if top | bot <= set(names):
        tt = [P.track(names[n]) for n in sorted(top)]
        bb = [P.track(names[n]) for n in sorted(bot)]
        if all(v is not None for v in tt + bb):
            return np.mean(tt, axis=0) - np.mean(bb, axis=0)
    th, nk = P("thorax"), P("neck")
    if th is not None and nk is not None:
        return nk - th
    base = th if th is not None else P("pelvis")
    return None if base is None else 0.5 * (ls + rs) - base


# --------------------------------------------------------------------------------------------
# anatomical angles


def _shoulder(order: str, side: str, u: np.ndarray, R_ua: np.ndarray | None, w_tw: np.ndarray,
              t: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
    """Shoulder angles from the arm direction ``u`` (N, 3) and upper-arm frame ``R_ua`` (chest
    coordinates); returns the angles and the reconstructed upper-arm frame (None if no twist)."""
    out: dict[str, np.ndarray] = {}
    if order == "yxz":
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
        first_raw = _track_pitch(u, dt)
        w = _weight(np.hypot(u[:, 0], u[:, 2]), DIR_BAND)
        first = _blend(first_raw, w, t)
        if first is None:
            return out, None
        R1 = _rot("y", first)
        v = _apply(_tr(R1), u)
        roll = np.arctan2(v[:, 1], -v[:, 2])
        names = (f"{side}_shoulder_pitch", f"{side}_shoulder_roll")
    elif order == "zxz":
        sg = 1.0 if side == "left" else -1.0
        first_raw = np.arctan2(-sg * u[:, 0], sg * u[:, 1])
        w = _weight(np.hypot(u[:, 0], u[:, 1]), DIR_BAND)
        first = _blend(first_raw, w, t)
        if first is None:
            return out, None
        R1 = _rot("z", first)
        v = _apply(_tr(R1), u)
        roll = np.arctan2(v[:, 1], -v[:, 2])
        names = (f"{side}_shoulder_azimuth", f"{side}_shoulder_roll")
    else:
        raise InputError("dancer_angles", "shoulder_order", f"'yxz' or 'zxz', got {order!r}")
    out[names[0]] = first
    out[names[1]] = roll
    R12 = R1 @ _rot("x", roll)
    if R_ua is None:
        return out, None
    M = _tr(R12) @ R_ua
    yaw = _blend(np.arctan2(M[:, 1, 0], M[:, 0, 0]), w_tw, t)
    if yaw is None:
        return out, None
    out[f"{side}_shoulder_yaw"] = yaw
    return out, R12 @ _rot("z", yaw)


def dancer_angles(capture: Capture, markers: MarkerMap,
                  shoulder_order: str | dict[str, str] = "yxz") -> dict[str, np.ndarray]:
    """The dancer's anatomical angles (see ANATOMICAL_ANGLES) measured from marker positions.

    Marker tracks are gap-filled by linear interpolation and low-passed (2nd-order
    Butterworth, ``CUTOFF_HZ``, zero phase) before the frames are built (module docstring).
    Angles are unwrapped and shifted by 2 pi k so that their median is in [-pi, pi), except
    the shoulder pitch (wrapped into ``(PITCH_WINDOW - 2 pi, PITCH_WINDOW]``) and the shoulder
    and wrist twists (wrapped into (-pi, pi]): their cut lies outside the human range, so
    branch switches at singular crossings cannot accumulate full turns.

    Args:
        capture: the capture (metres, world z up).
        markers: its resolved roles (:func:`ocp_dance.mocap.markers.resolve_markers`).
        shoulder_order: ``"yxz"`` (pitch-roll-yaw) or ``"zxz"`` (azimuth-roll-yaw), or a
            dict side -> order. ``{s}_shoulder_roll`` and ``{s}_shoulder_yaw`` depend on it.
    Returns:
        angle name -> (N,) [rad] at ``capture.times``, for every angle the available roles
        determine; angles that cannot be determined are absent. Needs: torso = both hips,
        both shoulders; neck = chest + head (+ neck); shoulder = chest + shoulder + elbow
        (+ wrist for the twist); elbow = shoulder, elbow, wrist; wrist = arm frame + hand
        (+ a two-track wrist role for wrist_yaw).
    """
    orders = {s: shoulder_order for s in SIDES} if isinstance(shoulder_order, str) else dict(shoulder_order)
    t = capture.times
    P = _Points(capture, markers)
    out: dict[str, np.ndarray] = {}
    up = np.array([0.0, 0.0, 1.0])

    lh, rh = P("left_hip"), P("right_hip")
    R_p = None
    if lh is not None and rh is not None:
        lat = lh - rh
        lat[:, 2] = 0.0
        R_p = _frame_y(lat, np.broadcast_to(up, lat.shape).copy())

    ls, rs = P("left_shoulder"), P("right_shoulder")
    R_c = None
    if ls is not None and rs is not None:
        z_c = _chest_up(P, markers, ls, rs)
        if z_c is not None:
            R_c = _frame_y(ls - rs, z_c)
    if R_c is not None and R_p is not None:
        yaw, pitch, roll = _zyx(_tr(R_p) @ R_c)
        out.update(torso_yaw=yaw, torso_pitch=pitch, torso_roll=roll)

    # head
    if R_c is not None and markers.has("head"):
        quads = _head_quadrants(markers.names("head"))
        tracks = {n: P.track(n) for n in markers.names("head")}
        if quads is not None and all(v is not None for v in tracks.values()):
            mean = {k: np.mean([tracks[n] for n in v], axis=0) for k, v in quads.items()}
            R_h = _frame_y(mean["L"] - mean["R"], np.cross(mean["F"] - mean["B"], mean["L"] - mean["R"]))
            yaw, pitch, roll = _zyx(_tr(R_c) @ R_h)
            out.update(neck_yaw=yaw, neck_pitch=pitch, neck_roll=roll)
        else:
            head = P("head")
            low = P("neck")
            if low is None:
                low = 0.5 * (ls + rs)
            if head is not None:
                R_h = _frame_z(head - low, R_c[:, :, 1])
                _, pitch, roll = _zyx(_tr(R_c) @ R_h)
                out.update(neck_pitch=pitch, neck_roll=roll)

    # arms
    for side in SIDES:
        sh, el, wr, ha = (P(f"{side}_{r}") for r in ("shoulder", "elbow", "wrist", "hand"))
        if sh is None or el is None:
            continue
        u_w = _unit(el - sh)
        f_w = None if wr is None else _unit(wr - el)
        if f_w is not None:
            out[f"{side}_elbow"] = np.arccos(np.clip(np.sum(u_w * f_w, -1), -1, 1))
        if R_c is None:
            continue
        u = _apply(_tr(R_c), u_w)
        R_ua, w_tw = None, np.zeros(len(t))
        if f_w is not None:
            f = _apply(_tr(R_c), f_w)
            fp = f - np.sum(f * u, -1, keepdims=True) * u
            w_tw = _weight(np.linalg.norm(fp, axis=-1), TWIST_BAND)
            x = _unit(fp)
            z = -u
            R_ua = np.stack([x, np.cross(z, x), z], axis=-1)
        ang, R_full = _shoulder(orders[side], side, u, R_ua, w_tw, t)
        out.update(ang)
        if R_full is None or f_w is None:
            continue
        R_fa = R_full @ _rot("y", -out[f"{side}_elbow"])
        if ha is not None:
            h = _apply(_tr(R_fa), _apply(_tr(R_c), _unit(ha - wr)))
            w = _weight(np.hypot(h[:, 0], h[:, 2]), DIR_BAND)
            wp = _blend(np.arctan2(-h[:, 0], -h[:, 2]), w, t)
            if wp is not None:
                v = _apply(_tr(_rot("y", wp)), h)
                out[f"{side}_wrist_pitch"] = wp
                out[f"{side}_wrist_roll"] = np.arctan2(v[:, 1], -v[:, 2])
        wn = markers.names(f"{side}_wrist")
        if len(wn) == 2:
            a, b = P.track(wn[0]), P.track(wn[1])
            if a is not None and b is not None:
                bar = _apply(_tr(R_fa), _apply(_tr(R_c), a - b))
                w = _weight(np.hypot(bar[:, 0], bar[:, 1]) / np.maximum(np.linalg.norm(bar, axis=-1), 1e-12), DIR_BAND)
                wy = _blend(np.arctan2(bar[:, 1], bar[:, 0]), w, t)
                if wy is not None:
                    out[f"{side}_wrist_yaw"] = wy
    res = {}
    for k, v in out.items():
        if k.endswith("_shoulder_pitch"):
            res[k] = _window(v, PITCH_WINDOW)
        elif k.endswith("_shoulder_yaw") or k.endswith("_wrist_yaw"):
            res[k] = _window(v, np.pi)
        else:
            res[k] = _canon(v)
    return res


# --------------------------------------------------------------------------------------------
# robot mapping


@dataclass
class UpperBody:
    """Retargeted upper-body joint trajectories.

    Attributes:
        t: (N,) sample times [s].
        joints: the robot's ``upper_body_joints`` (column order of ``q``).
        q: (N, J) [rad] joint values within the position limits (minus the margin) and the
            speed limits (``V_FRACTION`` of the URDF's).
        raw_q: (N, J) [rad] the mapped angles before any limit.
        report: ``joints`` -> per joint {source: driven/held/undetermined, angle,
            range_fraction, velocity_fraction, max_correction [rad], correlation}; ``held``,
            ``undetermined`` (joint lists), ``angles`` (measured angle names), ``shoulder_order``,
            ``margin`` [rad], ``v_fraction``, ``notes`` (lines).
    """

    t: np.ndarray
    joints: tuple[str, ...]
    q: np.ndarray
    raw_q: np.ndarray
    report: dict = field(default_factory=dict)


def _orders(robot) -> dict[str, str]:
    used = {d.angle for d in robot.upper_body_map.values()}
    return {s: "zxz" if f"{s}_shoulder_azimuth" in used else "yxz" for s in SIDES}


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    if np.std(a) < 1e-12 or np.std(b) < 1e-12:
        return 1.0 if np.allclose(a, b) else 0.0
    return float(np.corrcoef(a, b)[0, 1])


def retarget_upper_body(capture: Capture, robot, markers: str | None = None, t: np.ndarray | None = None,
                        margin: float = MARGIN, v_fraction: float = V_FRACTION) -> UpperBody:
    """Upper-body joint trajectories of ``robot`` that follow the dancer, within its limits.

    Steps: :func:`dancer_angles` (shoulder order from the robot's map: ``zxz`` when it drives
    ``{s}_shoulder_azimuth``), ``q = sign * angle + offset`` per driven joint; joints in
    ``upper_body_hold`` and joints whose angle is undetermined stay at their
    ``standing_upper_body`` value (0 if absent); linear resampling onto ``t``; then per
    driven joint :func:`~.limits.limit_range` (limits ``q_lower + margin``, ``q_upper -
    margin``) and :func:`~.limits.limit_velocity` (``v_fraction * v_max``), which re-applies
    the range.

    Args:
        capture: the dancer's capture.
        robot: a :class:`~ocp_dance.robots.registry.Robot`.
        markers: marker preset name (None: picked automatically).
        t: (N,) uniform output times [s] (default ``capture.times``); the mapped angles are
            linearly interpolated, and held at the first/last sample outside the capture.
        margin: [rad] distance kept from the position limits.
        v_fraction: fraction of the URDF speed limit used.
    Returns:
        :class:`UpperBody`.
    Raises:
        InputError: ``t`` not increasing and uniform.
        CaptureError: the markers do not resolve (:func:`resolve_markers` needs the feet and
            pelvis roles even though only the upper body is used here).
    """
    mm = resolve_markers(capture, markers)
    orders = _orders(robot)
    ang = dancer_angles(capture, mm, orders)
    tc = capture.times
    t = tc.copy() if t is None else np.asarray(t, float)
    if len(t) >= 2:
        dts = np.diff(t)
        if np.any(dts <= 0) or np.ptp(dts) > 1e-6 * max(np.mean(dts), 1e-12) + 1e-9:
            raise InputError("retarget_upper_body", "t", "increasing, uniformly spaced times [s]")
        dt = float(np.mean(dts))
    else:
        dt = 1.0
    joints = tuple(robot.upper_body_joints)
    J = len(joints)
    raw = np.zeros((len(t), J))
    q = np.zeros((len(t), J))
    rep_j: dict[str, dict] = {}
    held, undet = [], []
    for k, (j, iq, iv) in enumerate(zip(joints, robot.upper_body_q, robot.upper_body_v)):
        stand = float(robot.standing_upper_body.get(j, 0.0))
        drive = robot.upper_body_map.get(j)
        if drive is None or drive.angle not in ang:
            src = "held" if drive is None else "undetermined"
            (held if drive is None else undet).append(j)
            raw[:, k] = q[:, k] = stand
            rep_j[j] = dict(source=src, angle=None if drive is None else drive.angle, range_fraction=0.0,
                            velocity_fraction=0.0, max_correction=0.0, correlation=1.0)
            continue
        x = drive.sign * np.interp(t, tc, ang[drive.angle]) + drive.offset
        lo, hi = float(robot.q_lower[iq - 7]), float(robot.q_upper[iq - 7])
        vmax = v_fraction * float(robot.v_max[iv - 6])
        xr = limit_range(x, lo, hi, margin)
        xv = limit_velocity(xr, dt, vmax, lo, hi, margin)
        raw[:, k], q[:, k] = x, xv
        rep_j[j] = dict(source="driven", angle=drive.angle,
                        range_fraction=float(np.mean(xr != x)),
                        velocity_fraction=float(np.mean(np.abs(xv - xr) > 1e-12)),
                        max_correction=float(np.max(np.abs(xv - x))) if len(x) else 0.0,
                        correlation=_corr(xv, x))
    notes = []
    if held:
        notes.append(f"held at the standing pose (upper_body_map.hold): {', '.join(held)}")
    if undet:
        need = sorted({robot.upper_body_map[j].angle for j in undet})
        notes.append(f"not determined by the capture's markers ({', '.join(need)}); held at the standing pose: "
                     f"{', '.join(undet)}")
    report = dict(joints=rep_j, held=held, undetermined=undet, angles=sorted(ang), shoulder_order=orders,
                  margin=margin, v_fraction=v_fraction, preset=mm.preset, notes=notes)
    return UpperBody(t=t, joints=joints, q=q, raw_q=raw, report=report)


__all__ = ["UpperBody", "dancer_angles", "retarget_upper_body"]
