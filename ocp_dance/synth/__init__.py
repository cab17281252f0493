"""The synthetic dancer: the project's embedded default input.

``synthesize(seed)`` returns a 35 s, 120 Hz marker capture (Vicon Plug-in Gait names, metres,
z up, floor z = 0) of example-robot-data's ``human`` model dancing four repetitions of a
folk-dance-like pattern (:mod:`.plan`), and its ground-truth task sequence
(``ocp-dance/tasks@1``) measured on the noise-free markers with the recognizer's
conventions:

* foot reference point = horizontal midpoint of the HEE and TOE markers; foot yaw = heading
  of the horizontal vector HEE -> TOE; Sigma_s = support foot's reference point on the floor,
  x along its yaw, z up;
* STEP t0/tf = the instants the swing foot leaves / lands (its markers are still outside
  [t0, tf]); r_f, yaw_f, psi_f measured at tf (waist yaw = heading of
  mid(LASI, RASI) - mid(LPSI, RPSI)); kicks carry ``mid`` (t1, r1 = 3-D reference point
  with z = height of the HEE/TOE midpoint above the floor, rpy1 of the sole on Sigma_s);
* STANDs = complement of the STEPs over [0, duration];
* SQUAT t0, t1, tf, d1 as designed; waist height = mean z of the four pelvis markers.

The capture has sigma = 1 mm Gaussian noise on every coordinate and a few short gaps (NaN).
Everything is deterministic per seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ..tasks.model import MidPoint, Squat, Stand, Step, TaskSequence
from ..mocap.c3d import write_c3d
from ..mocap.capture import Capture
from .body import HumanBody, PELVIS_MARKERS, HEEL_UP, TOE_UP
from .motion import Motion, generate_motion
from .plan import Plan, build_plan
from ..util import wrap_angle

NOISE_SIGMA = 0.001  # [m]
FOOT_MARKERS = ("LHEE", "LTOE", "LANK", "RHEE", "RTOE", "RANK")
GENERATOR_VERSION = 1

_BODY: HumanBody | None = None


def _body() -> HumanBody:
    global _BODY
    if _BODY is None:
        _BODY = HumanBody()
    return _BODY


@dataclass
class SynthResult:
    """Full output of one generation (for tests and diagnostics).

    Attributes:
        capture: the noisy capture with gaps (what a recognizer sees).
        truth: the ground-truth task sequence.
        clean: marker name -> (N, 3) noise-free, gap-free positions [m].
        motion: configurations, designed sole placements, IK residuals.
        plan: the designed choreography.
        gaps: (marker, first frame, n frames) of each gap.
    """

    capture: Capture
    truth: TaskSequence
    clean: dict[str, np.ndarray]
    motion: Motion
    plan: Plan
    gaps: list[tuple[str, int, int]]


_wrap = wrap_angle


def foot_reference(clean: dict[str, np.ndarray], s: str) -> tuple[np.ndarray, np.ndarray]:
    """Reference point (N, 3) [m] (HEE/TOE midpoint; z = its height) and yaw (N,) [rad]."""
    hee, toe = clean[f"{s}HEE"], clean[f"{s}TOE"]
    d = toe - hee
    return 0.5 * (hee + toe), np.arctan2(d[:, 1], d[:, 0])


def waist_signals(clean: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Waist height (N,) [m] (mean z of the pelvis markers) and waist yaw (N,) [rad]."""
    h = np.mean([clean[n][:, 2] for n in PELVIS_MARKERS], axis=0)
    fwd = 0.5 * (clean["LASI"] + clean["RASI"]) - 0.5 * (clean["LPSI"] + clean["RPSI"])
    return h, np.arctan2(fwd[:, 1], fwd[:, 0])


def _truth(plan: Plan, motion: Motion, clean: dict[str, np.ndarray], seed: int, source: str, extra: dict) -> TaskSequence:
    rate = plan.rate_hz
    ref = {}
    yaw = {}
    for side, s in (("left", "L"), ("right", "R")):
        ref[side], yaw[side] = foot_reference(clean, s)
    h, wyaw = waist_signals(clean)
    idx = lambda t: int(round(t * rate))  # noqa: E731  (designed times are on the frame grid)
    tasks: list[Any] = []
    for sw in plan.swings:
        sup = "right" if sw.foot == "left" else "left"
        i0, i_f = idx(sw.t0), idx(sw.tf)
        o = ref[sup][i0, :2]
        ys = float(yaw[sup][i0])
        c, s_ = math.cos(ys), math.sin(ys)
        Rt = np.array([[c, s_], [-s_, c]])  # world -> Sigma_s (horizontal)
        r_f = Rt @ (ref[sw.foot][i_f, :2] - o)
        mid = None
        if sw.mid is not None:
            i1 = idx(sw.mid[0])
            r1xy = Rt @ (ref[sw.foot][i1, :2] - o)
            Rs = pin.utils.rotate("z", ys)
            rpy1 = pin.rpy.matrixToRpy(Rs.T @ motion.sole_rot[sw.foot][i1])
            mid = MidPoint(t1=i1 / rate, r1=[float(r1xy[0]), float(r1xy[1]), float(ref[sw.foot][i1, 2])],
                           rpy1=[float(x) for x in rpy1])
        tasks.append(Step(sw.foot, i0 / rate, i_f / rate, [float(r_f[0]), float(r_f[1])],
                          float(_wrap(yaw[sw.foot][i_f] - ys)), float(_wrap(wyaw[i_f] - ys)), mid))
    # STANDs: the complement of the STEPs over [0, duration]
    T = float(motion.times[-1])
    edges = [0.0] + [x for st in plan.swings for x in (st.t0, st.tf)] + [T]
    for a, b in zip(edges[0::2], edges[1::2]):
        if b - a > 1e-9:
            tasks.append(Stand(a, b))
    for sq in plan.squats:
        tasks.append(Squat(sq.t0, sq.t1, sq.tf, sq.d1))
    initial = {
        "left_sole": [float(ref["left"][0, 0]), float(ref["left"][0, 1]), float(yaw["left"][0])],
        "right_sole": [float(ref["right"][0, 0]), float(ref["right"][0, 1]), float(yaw["right"][0])],
        "waist_height": float(h[0]),
    }
    tasks.sort(key=lambda t: (t.t0, t.type))
    return TaskSequence(source=source, rate_hz=rate, tasks=tasks, initial=initial, thresholds={}, extra=extra)


def _gaps(rng: np.random.Generator, names: list[str], n: int, rate: float) -> list[tuple[str, int, int]]:
    """3-6 gaps of 2-12 frames, at least one on a foot marker, away from the first/last 0.5 s."""
    k = int(rng.integers(3, 7))
    margin = int(0.5 * rate)
    out: list[tuple[str, int, int]] = []
    for j in range(k):
        name = str(rng.choice(FOOT_MARKERS)) if j == 0 else str(rng.choice(names))
        length = int(rng.integers(2, 13))
        if n - 2 * margin - length <= 0:
            break
        start = int(rng.integers(margin, n - margin - length))
        out.append((name, start, length))
    return sorted(out, key=lambda g: (g[1], g[0]))


def generate(seed: int = 1, duration_s: float = 35.0, rate_hz: float = 120.0) -> SynthResult:
    """Generate the synthetic dancer with every intermediate product (see :class:`SynthResult`)."""
    seed = int(seed)
    if not (duration_s > 2.5):
        raise ValueError(f"duration_s must exceed 2.5 s, got {duration_s}")
    if not (rate_hz > 0):
        raise ValueError(f"rate_hz must be positive, got {rate_hz}")
    ss = np.random.SeedSequence([abs(seed), int(seed < 0), 0xDA7CE])
    ss_arms, ss_noise, ss_gaps = ss.spawn(3)
    rng_noise, rng_gaps = np.random.default_rng(ss_noise), np.random.default_rng(ss_gaps)
    body = _body()
    plan = build_plan(seed, float(duration_s), float(rate_hz))
    lo, hi = body.limits()
    knees = [body.idx_q("left_knee_Z"), body.idx_q("right_knee_Z")]
    for attempt in range(6):
        motion = generate_motion(body, plan, np.random.default_rng(ss_arms))
        ok = (
            motion.ik_err.max() < 1e-7
            and np.all(motion.q[:, 7:] >= lo[7:] - 1e-9)
            and np.all(motion.q[:, 7:] <= hi[7:] + 1e-9)
            and motion.q[:, knees].min() > np.radians(10.0)
        )
        if ok:
            break
        # a leg would stretch (or a joint leave its range): stand 1 cm lower and redo
        plan.waist_height -= 0.01
    else:
        raise RuntimeError(f"synthetic dancer seed={seed}: leg IK did not converge within the joint limits")
    names = body.marker_names
    clean = {nm: motion.markers[:, j, :].copy() for j, nm in enumerate(names)}
    n = len(motion.times)
    points = {nm: clean[nm] + rng_noise.normal(0.0, NOISE_SIGMA, size=(n, 3)) for nm in names}
    gaps = _gaps(rng_gaps, names, n, rate_hz)
    for nm, a, k in gaps:
        points[nm][a:a + k] = np.nan
    source = f"synthetic seed={seed}"
    notes = [
        f"synthetic dancer (ocp_dance.synth v{GENERATOR_VERSION}), seed={seed}: example-robot-data 'human' model, "
        f"{plan.n_reps} repetitions of a 13-beat pattern at {plan.beat:.3f} s/beat, Plug-in Gait markers",
        f"Gaussian noise sigma = {NOISE_SIGMA * 1000:.1f} mm on every coordinate",
        f"{len(gaps)} gaps marked NaN: " + ", ".join(f"{nm} frames {a}-{a + k - 1}" for nm, a, k in gaps),
        "world z up, metres, floor z = 0 (soles on the floor)",
    ]
    cap = Capture(times=motion.times.copy(), points=points, rate_hz=float(rate_hz), source=source, kind="markers", notes=notes)
    rest_h = 0.5 * (HEEL_UP + TOE_UP)
    extra = {
        "synthetic": {
            "seed": seed,
            "generator_version": GENERATOR_VERSION,
            "duration_s": float(motion.times[-1]),
            "beat_s": plan.beat,
            "repetitions": plan.n_reps,
            "pattern_beats": 13,
            "noise_sigma_m": NOISE_SIGMA,
            "gaps": [{"marker": nm, "first_frame": a, "frames": k} for nm, a, k in gaps],
            "foot_reference": "horizontal midpoint of noise-free HEE and TOE; yaw = heading HEE->TOE",
            "foot_marker_rest_height_m": rest_h,
            "waist": "mean of LASI RASI LPSI RPSI (height = mean z, yaw = heading of ASIS mid - PSIS mid)",
            "waist_nominal_height_m": float(np.mean([clean[k][0, 2] for k in PELVIS_MARKERS])),
            "kick_steps": [i for i, sw in enumerate(plan.swings) if sw.mid is not None],
            "ik_max_error": float(motion.ik_err.max()),
            "waist_lowered_m": 0.01 * attempt,
        }
    }
    truth = _truth(plan, motion, clean, seed, source, extra)
    return SynthResult(cap, truth, clean, motion, plan, gaps)


def synthesize(seed: int = 1, duration_s: float = 35.0, rate_hz: float = 120.0) -> tuple[Capture, TaskSequence]:
    """The synthetic capture (noisy markers, gaps as NaN) and its ground-truth task sequence.

    Args:
        seed: any int; seeds vary step lengths, directions, turns, timing and arm phases.
        duration_s: length [s] (35 s holds four repetitions of the pattern).
        rate_hz: sampling rate [Hz].
    """
    r = generate(seed, duration_s, rate_hz)
    return r.capture, r.truth


def write_synthetic(out_dir: str | Path, seed: int = 1, **kw: Any) -> dict[str, Path]:
    """Write ``synth_seed{N}.c3d`` (mm) and ``synth_seed{N}_truth.json`` into ``out_dir``.

    Extra keyword arguments go to :func:`synthesize`. Returns ``{"c3d": path, "truth": path}``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cap, truth = synthesize(seed, **kw)
    c3d = out / f"synth_seed{int(seed)}.c3d"
    js = out / f"synth_seed{int(seed)}_truth.json"
    write_c3d(cap, c3d, units="mm")
    truth.save(js)
    return {"c3d": c3d, "truth": js}
