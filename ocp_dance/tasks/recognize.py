"""Leg-task recognition from a capture (Nakaoka et al. 2007, §4).

STEP (eq. 1): a segment where the foot speed stays >= ``v_step`` and the distance travelled
is >= ``l_step``. STAND: the complement of the STEPs. Mid-point (eqs. 2-3): the largest
distance between the swing foot and the f_2 interpolation of its end points exceeds
``d_step``. SQUAT (eq. 4): the waist height descends then rises with a vertical path
>= ``l_squat``.

What this implementation adds to the paper, each reported in the output:

* Foot speed is the *smallest* speed of the foot's markers (toe, heel, ankle, 5th
  metatarsal), so a foot counts as moving only when no part of it rests on the floor: heel
  raises and pivots on the ball of the foot do not become STEPs, a STEP starts at toe-off
  and ends at the first contact. Speeds come from a Savitzky-Golay differentiator
  (quadratic, 0.075 s window), which keeps marker noise of a few mm well below ``v_step``.
* Two STEP segments of one foot with a pause in the air between them (the foot never comes
  down to the floor) are one STEP: a kick that holds its pose is not a STAND.
* Waist descents and rises are found on the height signal with a hysteresis of
  ``squat_hysteresis`` (1 cm), so noise does not cut a squat into pieces; t0 and tf are
  where the descent starts and the rise ends.
* Captures outside the paper's target class (both feet off the floor, both feet moving at
  once, a support foot spinning or sliding) are processed; the offending time spans are
  reported as warnings.

Geometry: the floor height is estimated from the lowest foot points; a foot's reference
point is the horizontal midpoint of its heel (else ankle) and toe markers, its yaw the
heading heel -> toe; the waist yaw is the heading of the pelvis's left-right axis turned by
-90 deg (or of the pelvis's back->front markers), its height the mean height of the pelvis
markers above the floor.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.signal import savgol_filter

from ..errors import CaptureError
from ..interp import fn
from ..mocap.capture import Capture
from .model import MidPoint, Squat, Stand, Step, TaskSequence
from ..util import true_runs, wrap_angle

SIDES = ("left", "right")


@dataclass(frozen=True)
class Thresholds:
    """Recognition thresholds (paper §4, §6.2)."""

    v_step: float = 0.04  # [m/s] foot speed above which the foot is moving (eq. 1)
    l_step: float = 0.04  # [m] distance a STEP must travel (eq. 1)
    d_step: float = 0.30  # [m] deviation from f_2 that makes a mid-point (eq. 3); see README
    l_squat: float = 0.12  # [m] vertical waist path of a SQUAT (eq. 4)


@dataclass(frozen=True)
class Options:
    """Robustness settings beyond the paper's thresholds."""

    diff_window_s: float = 0.075  # [s] Savitzky-Golay window of the foot-speed differentiator
    height_window_s: float = 0.2  # [s] smoothing window of the waist height
    air_height: float = 0.03  # [m] foot above its stance level = in the air
    squat_hysteresis: float = 0.01  # [m] waist reversals smaller than this are noise
    squat_rest_speed: float = 0.02  # [m/s] waist slower than this is at rest (squat start/end)
    noise_factor: float = 2.5  # v_step is at least this times the feet's speed noise floor
    max_gap_s: float = 0.25  # [s] longest marker gap filled by interpolation
    spin_warn_rad: float = math.radians(15.0)  # support foot turning more than this: warned
    slide_warn_m: float = 0.05  # support foot sliding more than this: warned


@dataclass
class Recognition:
    """Result of :func:`recognize`: the task sequence and the signals it came from.

    Attributes:
        tasks: the recognized sequence (JSON contract ``ocp-dance/tasks@1``).
        times: (N,) [s].
        speed: side -> (N,) foot speed [m/s] (smallest marker speed).
        height: side -> (N,) foot height above the floor [m] (lowest marker).
        ref: side -> (N, 3) foot reference point (x, y on the floor; z its height) [m].
        yaw: side -> (N,) foot yaw [rad].
        waist_height: (N,) [m]; waist_yaw: (N,) [rad].
        floor_z: floor height in the capture [m].
        warnings: one line each, with time spans.
    """

    tasks: TaskSequence
    times: np.ndarray
    speed: dict[str, np.ndarray]
    height: dict[str, np.ndarray]
    ref: dict[str, np.ndarray]
    yaw: dict[str, np.ndarray]
    waist_height: np.ndarray
    waist_yaw: np.ndarray
    floor_z: float
    warnings: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------- signals
def _odd(n: int, lo: int) -> int:
    n = max(lo, int(round(n)))
    return n if n % 2 else n + 1


def _savgol(x: np.ndarray, window_s: float, rate: float, deriv: int = 0) -> np.ndarray:
    """Savitzky-Golay (quadratic) smoothing or derivative along axis 0, per second."""
    n = len(x)
    w = _odd(window_s * rate, 5)
    if w > n:
        w = n if n % 2 else n - 1
    if w < 3:
        return np.gradient(x, 1.0 / rate, axis=0) if deriv else x.copy()
    order = min(2, w - 1)
    return savgol_filter(x, w, order, deriv=deriv, delta=1.0 / rate, axis=0, mode="interp")


_wrap = wrap_angle


def _heading(v: np.ndarray) -> np.ndarray:
    return np.arctan2(v[..., 1], v[..., 0])


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs [i, j] (inclusive) where mask is True."""
    return true_runs(mask, inclusive=True)


def _spans(times: np.ndarray, runs: list[tuple[int, int]], limit: int = 8) -> str:
    txt = ", ".join(f"{times[i]:.2f}-{times[j]:.2f} s" for i, j in runs[:limit])
    return txt + (f" (+{len(runs) - limit} more)" if len(runs) > limit else "")


# --------------------------------------------------------------------------- main
def recognize(
    capture: Capture,
    thresholds: Thresholds = Thresholds(),
    markers: str | None = None,
    options: Options = Options(),
) -> Recognition:
    """Recognize STEP / STAND / SQUAT tasks and their skill parameters.

    Args:
        capture: marker or skeleton tracks (SI units, z up).
        thresholds: the paper's thresholds.
        markers: marker-set preset name, or None to pick it from the names present.
        options: robustness settings.
    """
    from ..mocap.markers import fill_gaps, resolve_markers

    cap = capture
    mm = resolve_markers(cap, markers)
    rate = cap.rate_hz
    t = cap.times
    warnings: list[str] = []
    needed = sorted({n for r, names in mm.roles.items() if _needed_role(r) for n in names})
    notes = fill_gaps(cap, needed, options.max_gap_s)

    # Foot points, speeds, the floor plane and heights.
    foot_pts: dict[str, list[np.ndarray]] = {}
    for s in SIDES:
        foot_pts[s] = [mm.points(cap, f"{s}_{r}") for r in FOOT_ROLES if mm.has(f"{s}_{r}")]
    speed = {
        s: np.min([np.linalg.norm(_savgol(p, options.diff_window_s, rate, deriv=1), axis=1) for p in foot_pts[s]], axis=0)
        for s in SIDES
    }
    # Noise floor: a support foot's speed estimate never reaches 0 (marker noise, skeleton
    # fits that skate). Where its typical level is above the paper's v_step, v_step is raised.
    floor_speed = float(np.nanpercentile(np.concatenate([speed[s] for s in SIDES]), 20.0))
    v_step = thresholds.v_step
    if options.noise_factor * floor_speed > v_step:
        v_step = options.noise_factor * floor_speed
        warnings.append(
            f"v_step raised from {thresholds.v_step:.3f} to {v_step:.3f} m/s: the support feet's speed noise floor "
            f"(20th percentile {floor_speed:.3f} m/s) is above the paper's value"
        )
    plane, floor_note = _floor_plane(foot_pts, speed, v_step)
    notes.append(floor_note)
    floor_z = float(plane[0])
    height, ref, yaw, stance = {}, {}, {}, {}
    for s in SIDES:
        low = np.argmin(np.stack([p[:, 2] for p in foot_pts[s]]), axis=0)
        lowest = np.stack([p for p in foot_pts[s]])[low, np.arange(len(t))]
        height[s] = lowest[:, 2] - _plane_z(plane, lowest)
        slow = speed[s] < v_step
        stance[s] = float(np.nanmedian(height[s][slow])) if slow.any() else float(np.nanpercentile(height[s], 5))
        back = mm.points(cap, f"{s}_heel") if mm.has(f"{s}_heel") else mm.points(cap, f"{s}_ankle")
        toe = mm.points(cap, f"{s}_toe")
        mid = 0.5 * (back + toe)
        mid[:, 2] -= _plane_z(plane, mid)
        ref[s] = mid
        yaw[s] = _heading(toe - back)

    pel = mm.points(cap, "pelvis")
    wh = _savgol(pel[:, 2] - _plane_z(plane, pel), options.height_window_s, rate)
    waist_yaw = _waist_yaw(cap, mm)

    # STEP segments per foot (eq. 1), with pauses in the air merged.
    raw: list[tuple[str, int, int]] = []
    airborne = {s: height[s] > stance[s] + options.air_height for s in SIDES}
    for s in SIDES:
        segs = _runs(speed[s] >= v_step)
        merged: list[list[int]] = []
        for i, j in segs:
            if merged and np.all(airborne[s][merged[-1][1] + 1 : i]):
                merged[-1][1] = j
            else:
                merged.append([i, j])
        for i, j in merged:
            length = float(np.trapezoid(speed[s][i : j + 1], dx=1.0 / rate)) if j > i else 0.0
            if length >= thresholds.l_step and j > i:
                raw.append((s, i, j))
    raw.sort(key=lambda r: r[1])

    steps = _exclusive(raw, t, warnings)
    flat = {}
    for s in SIDES:
        fastest = np.max([np.linalg.norm(_savgol(p, options.diff_window_s, rate, deriv=1), axis=1) for p in foot_pts[s]], axis=0)
        flat[s] = (fastest < 2 * v_step) & ~airborne[s]
    _target_class_warnings(t, airborne, flat, steps, ref, yaw, options, warnings)

    # Skill parameters.
    n = len(t)
    tasks: list = []
    for k, (s, i, j) in enumerate(steps):
        sup = "right" if s == "left" else "left"
        nxt = steps[k + 1][1] if k + 1 < len(steps) else n
        prv = steps[k - 1][2] if k > 0 else -1
        ws = slice(max(i - 2, prv + 1), min(j + 3, n))  # support foot still during the step
        origin = np.nanmean(ref[sup][ws, :2], axis=0)
        syaw = _circmean(yaw[sup][ws])
        land = slice(j, max(j + 1, min(j + 1 + int(0.05 * rate), nxt)))
        r_f = _to_local(np.nanmean(ref[s][land, :2], axis=0), origin, syaw)
        yaw_f = float(_wrap(_circmean(yaw[s][land]) - syaw))
        psi_f = float(_wrap(waist_yaw[j] - syaw))
        mid = _mid_point(t, ref[s], foot_pts, s, i, j, origin, syaw, thresholds.d_step, mm, cap, floor_z)
        tasks.append(Step(s, float(t[i]), float(t[j]), r_f.tolist(), yaw_f, psi_f, mid))
    # STANDs: the complement.
    edges = [0] + [x for _, i, j in steps for x in (i, j)] + [n - 1]
    for a, b in zip(edges[0::2], edges[1::2]):
        if b > a:
            tasks.append(Stand(float(t[a]), float(t[b])))
    tasks += _squats(t, wh, thresholds.l_squat, options.squat_hysteresis, options.squat_rest_speed)

    avg0 = slice(0, max(1, min(n, int(0.1 * rate))))
    initial = {
        f"{s}_sole": [*np.nanmean(ref[s][avg0, :2], axis=0).tolist(), float(_circmean(yaw[s][avg0]))] for s in SIDES
    }
    initial["waist_height"] = float(np.nanmean(wh[avg0]))
    seq = TaskSequence(
        source=cap.source,
        rate_hz=rate,
        tasks=sorted(tasks, key=lambda x: x.t0),
        initial=initial,
        thresholds=asdict(thresholds),
        extra={
            "markers": mm.preset,
            "floor_z": floor_z,
            "foot_point": "horizontal midpoint of heel (else ankle) and toe; yaw heel->toe",
            "notes": list(dict.fromkeys(list(cap.notes) + list(notes))),
            "warnings": warnings,
        },
    )
    seq.extra["v_step_used"] = v_step
    return Recognition(seq, t, speed, height, ref, yaw, wh, waist_yaw, floor_z, warnings)


FOOT_ROLES = ("toe", "heel", "ankle", "mt5", "ball")


def _plane_z(plane: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Floor height under the points p (..., 3): plane = (a, b, c) for z = a + b x + c y."""
    return plane[0] + plane[1] * p[..., 0] + plane[2] * p[..., 1]


def _floor_plane(foot_pts, speed, v_step) -> tuple[np.ndarray, str]:
    """Fit the floor z = a + b x + c y to the lowest foot point while a foot rests.

    Slopes are fitted only along horizontal directions where the resting feet spread over
    more than 1 m (elsewhere a tilt cannot be told from posture); the lower half of the
    residuals is kept for a second fit, so lifted heels do not raise the floor.
    """
    pts = []
    for s in SIDES:
        stack = np.stack(foot_pts[s])  # (M, N, 3)
        low = np.argmin(stack[:, :, 2], axis=0)
        lowest = stack[low, np.arange(stack.shape[1])]
        keep = (speed[s] < v_step) & np.isfinite(lowest).all(axis=1)
        pts.append(lowest[keep])
    P = np.concatenate(pts) if pts else np.zeros((0, 3))
    if len(P) < 10:
        P = np.concatenate([np.stack(foot_pts[s]).reshape(-1, 3) for s in SIDES])
        P = P[np.isfinite(P).all(axis=1)]
        return np.array([float(np.percentile(P[:, 2], 1.0)), 0.0, 0.0]), "floor: too few resting-foot samples; level floor at the 1st percentile"
    xy = P[:, :2] - P[:, :2].mean(axis=0)
    w, V = np.linalg.eigh(np.cov(xy.T))
    spans = [float(np.ptp(xy @ V[:, k])) for k in range(2)]
    dirs = [V[:, k] for k in range(2) if spans[k] > 1.0]
    z = P[:, 2]
    for _ in range(2):
        A = np.column_stack([np.ones(len(P))] + [xy @ d for d in dirs])
        coef, *_ = np.linalg.lstsq(A, z, rcond=None)
        r = z - A @ coef
        keep = r <= np.median(r)
        A, z_fit = A[keep], z[keep]
        coef, *_ = np.linalg.lstsq(A, z_fit, rcond=None)
    slope = np.zeros(2)
    for d, c in zip(dirs, coef[1:]):
        slope += c * d
    a = coef[0] - slope @ P[:, :2].mean(axis=0)
    tilt = math.degrees(math.atan(np.linalg.norm(slope)))
    return np.array([a, slope[0], slope[1]]), f"floor (resting level of the lowest foot marker): z = {a:.3f} m at the origin, tilt {tilt:.2f} deg, from {len(P)} resting-foot samples"


def _needed_role(role: str) -> bool:
    return role == "pelvis" or role.endswith(("_toe", "_heel", "_ankle", "_mt5", "_ball", "_hip"))


def _circmean(a: np.ndarray) -> float:
    a = np.asarray(a)[np.isfinite(a)]
    return float(np.arctan2(np.mean(np.sin(a)), np.mean(np.cos(a)))) if a.size else 0.0


def _to_local(p: np.ndarray, origin: np.ndarray, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    d = np.asarray(p)[:2] - origin
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])


def _waist_yaw(cap: Capture, mm) -> np.ndarray:
    if mm.has("left_hip") and mm.has("right_hip"):
        lat = mm.points(cap, "left_hip") - mm.points(cap, "right_hip")
        return np.unwrap(np.arctan2(-lat[:, 0], lat[:, 1]))
    raise CaptureError(cap.source, "pelvis", "expected left and right hip/pelvis markers to measure the waist yaw")


def _exclusive(raw, t, warnings):
    """Make L/R STEP segments mutually exclusive; overlaps (both feet moving) are warned."""
    out: list[list] = []
    overlaps = []
    for s, i, j in raw:
        if out and i <= out[-1][2]:
            ps, pi, pj = out[-1]
            overlaps.append((i, min(j, pj)))
            if j <= pj:  # contained in the previous step: drop the shorter one
                continue
            i = pj + 1
            if j - i < 2:
                continue
        out.append([s, i, j])
    if overlaps:
        warnings.append(
            f"both feet moving at once (flight or sliding; outside the paper's target class) at {_spans(t, overlaps)}: "
            "the later STEP was started when the earlier one landed"
        )
    return [tuple(x) for x in out]


def _target_class_warnings(t, airborne, flat, steps, ref, yaw, options, warnings):
    """Warn about spans outside the paper's target class (§3.1).

    Spin and slide are measured only where the foot is flat and resting (every marker slow,
    not lifted), so the heel-to-toe roll at lift-off and landing is not mistaken for them.
    """
    both_air = airborne["left"] & airborne["right"]
    runs = [(i, j) for i, j in _runs(both_air) if j - i >= 2]
    if runs:
        warnings.append(f"both feet off the floor (flight phase) at {_spans(t, runs)}")
    n = len(t)
    moving = {s: np.zeros(n, bool) for s in SIDES}
    for s, i, j in steps:
        moving[s][i : j + 1] = True
    for s in SIDES:
        spins, slides = [], []
        for i, j in _runs(~moving[s]):
            sel = np.arange(i, j + 1)[flat[s][i : j + 1]]
            if len(sel) < 3:
                continue
            ys, ps = yaw[s][sel], ref[s][sel, :2]
            dyaw = np.nanmax(np.abs(_wrap(ys - _circmean(ys))))
            dpos = np.nanmax(np.linalg.norm(ps - np.nanmedian(ps, axis=0), axis=1))
            if 2 * dyaw > options.spin_warn_rad:
                spins.append((i, j))
            if 2 * dpos > options.slide_warn_m:
                slides.append((i, j))
        if spins:
            warnings.append(f"{s} foot turns by more than {math.degrees(options.spin_warn_rad):.0f} deg while supporting at {_spans(t, spins)}")
        if slides:
            warnings.append(f"{s} foot slides by more than {options.slide_warn_m * 100:.0f} cm while supporting at {_spans(t, slides)}")


def _mid_point(t, ref_s, foot_pts, s, i, j, origin, syaw, d_step, mm, cap, floor_z):
    """Eq. (3): mid-point where the swing foot is farthest from its f_2 interpolation."""
    if j - i < 2:
        return None
    p = ref_s[i : j + 1]
    model = fn((t[i], p[0]), (t[j], p[-1]))(t[i : j + 1])
    d = np.linalg.norm(p - model, axis=1)
    k = int(np.nanargmax(d))
    if not d[k] > d_step:
        return None
    k_abs = i + k
    r1 = _to_local(p[k, :2], origin, syaw)
    back = mm.points(cap, f"{s}_heel") if mm.has(f"{s}_heel") else mm.points(cap, f"{s}_ankle")
    v = mm.points(cap, f"{s}_toe")[k_abs] - back[k_abs]
    pitch = -math.atan2(v[2], math.hypot(v[0], v[1]))
    yaw1 = float(_wrap(math.atan2(v[1], v[0]) - syaw))
    return MidPoint(float(t[k_abs]), [float(r1[0]), float(r1[1]), float(p[k, 2])], [0.0, pitch, yaw1])


def _squats(t, h, l_squat, eps, v_flat):
    """Eq. (4) on the smoothed waist height h [m].

    Descents and rises are the alternating extremes of h with a hysteresis of eps [m] (so
    noise does not cut a squat into pieces). The descent starts where the waist last rested
    before its steepest descent (|dh/dt| < v_flat [m/s]), or at the preceding peak; the rise
    ends likewise. A waist that sinks into the squat straight from a step's bob therefore
    starts its SQUAT where it came to rest, as eq. (4) does on noise-free data.
    """
    dt = float(t[1] - t[0])
    v = np.gradient(h, dt)
    ext = _zigzag(h, eps)  # alternating extremes: (index, +1 peak / -1 trough)
    out = []
    for a, b, c in zip(ext, ext[1:], ext[2:]):
        if not (a[1] == 1 and b[1] == -1 and c[1] == 1):
            continue
        i0, i1, i2 = a[0], b[0], c[0]
        k_down = i0 + int(np.argmin(v[i0 : i1 + 1]))
        k_up = i1 + int(np.argmax(v[i1 : i2 + 1]))
        rest_before = np.flatnonzero(np.abs(v[i0 : k_down + 1]) < v_flat)
        rest_after = np.flatnonzero(np.abs(v[k_up : i2 + 1]) < v_flat)
        s0 = i0 + int(rest_before[-1]) if rest_before.size else i0
        s2 = k_up + int(rest_after[0]) if rest_after.size else i2
        path = (h[s0] - h[i1]) + (h[s2] - h[i1])
        if path >= l_squat and s0 < i1 < s2:
            out.append(Squat(float(t[s0]), float(t[i1]), float(t[s2]), float(h[s0] - h[i1])))
    return out


def _zigzag(x: np.ndarray, eps: float) -> list[tuple[int, int]]:
    """Alternating peaks (+1) and troughs (-1) of x, each reversal larger than eps."""
    n = len(x)
    ext: list[tuple[int, int]] = []
    if n == 0:
        return ext
    i_max = i_min = 0
    trend = 0  # 0 unknown, -1 descending, +1 rising
    for k in range(1, n):
        if x[k] > x[i_max]:
            i_max = k
        if x[k] < x[i_min]:
            i_min = k
        if trend >= 0 and x[k] < x[i_max] - eps:
            ext.append((i_max, 1))
            trend, i_min = -1, k
        elif trend <= 0 and x[k] > x[i_min] + eps:
            ext.append((i_min, -1))
            trend, i_max = 1, k
    if trend == 1:
        ext.append((i_max, 1))
    elif trend == -1:
        ext.append((i_min, -1))
    return ext


def sweep(capture: Capture, name: str, values, thresholds: Thresholds = Thresholds(), markers: str | None = None):
    """Counts of STEPs and STEPs with mid-point for each value of one threshold (Fig. 9)."""
    rows = []
    for v in values:
        th = Thresholds(**{**asdict(thresholds), name: float(v)})
        r = recognize(capture, th, markers)
        c = r.tasks.counts()
        rows.append((float(v), c["STEP"], c["STEP_mid"]))
    return rows
