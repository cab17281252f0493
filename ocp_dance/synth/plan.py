"""The synthetic dancer's choreography: one folk-dance-like pattern repeated at a steady beat.

The pattern (13 beats, 10 STEPs, one kick, one squat) in the dancer's own frame:

====  ======  ==============================================  =====  ==========
beat  foot    move                                            beats  arms
====  ======  ==============================================  =====  ==========
1     L       forward step (22-30 cm)                         1      swing
2     R       forward step (22-30 cm)                         1      swing
3     L       short forward step (12-20 cm)                   1      swing
4     R       kick: foot up to ~0.3 m, 35-45 cm ahead, lands  2      up
              beside the support foot (mid-point)
5     R       backward step (same foot twice, STAND between)  1      swing
6     L       backward step                                   1      swing
7     R       side step out, turning ~30 deg                  1      side
8     L       closing step, turning ~30 deg                   1      side
9     R       side step out, turning ~30 deg                  1      side
10    L       closing step                                    1      side
11    --      STAND with a SQUAT (waist down 15-22 cm)        2      forward
====  ======  ==============================================  =====  ==========

Each repetition turns the dancer by a quarter turn (sign set by the seed), so four
repetitions face the four walls. A step's landing is given on the support foot's heading
frame (x forward, y to the left), lengths in metres, angles in radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from ..util import wrap_angle

#: Beats in one repetition of the pattern.
PATTERN_BEATS = 13
#: Nominal lateral distance between the feet reference points [m].
NOMINAL_WIDTH = 0.19


@dataclass
class FootPose:
    """A foot on the floor: reference point (x, y) [m] and yaw [rad] in the world."""

    x: float
    y: float
    yaw: float

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])


@dataclass
class SwingPlan:
    """One STEP as designed: the sole frame moves from ``start`` to ``end`` over [t0, tf].

    ``mid`` (kicks only): (t1 [s], sole-origin position (3,) [m] in the world, sole rpy (3,)
    [rad] in the world (yaw absolute), velocity (3,) [m/s] at t1).
    """

    foot: str
    t0: float
    tf: float
    start: FootPose
    end: FootPose
    lift: float  # [m] sole lift of a normal step
    kind: str  # "forward", "backward", "side", "close", "kick", "turn"
    mid: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None
    pelvis_twist: float = 0.0  # [rad] extra waist yaw at tf


@dataclass
class SquatPlan:
    """A designed SQUAT: waist from h down by d1 at t1 and back at tf [s, m]."""

    t0: float
    t1: float
    tf: float
    d1: float


@dataclass
class Plan:
    """The whole designed performance."""

    duration: float
    rate_hz: float
    beat: float
    initial: dict[str, FootPose]
    swings: list[SwingPlan]
    squats: list[SquatPlan]
    arm_modes: list[tuple[float, float, str]]  # (t_start, t_end, mode)
    waist_height: float  # [m] nominal pelvis-marker centroid height
    splay: float  # [rad] toe-out of each foot
    alpha: float  # [-] share of the pelvis shift over the support foot in single support
    bob: float  # [m] waist rise at mid single support
    n_reps: int
    params: dict = field(default_factory=dict)


_wrap = wrap_angle


class _Builder:
    def __init__(self, rng: np.random.Generator, rate_hz: float, splay: float):
        self.rng = rng
        self.rate = rate_hz
        self.splay = splay

    def snap(self, t: float) -> float:
        """Round a time to the frame grid [s]."""
        return round(t * self.rate) / self.rate

    def heading(self, side: str, pose: FootPose) -> float:
        """Body heading implied by a foot's yaw (its toe-out removed)."""
        return pose.yaw - (self.splay if side == "left" else -self.splay)

    def land(self, swing: str, support: FootPose, dx: float, width: float, turn: float) -> FootPose:
        """Landing pose of ``swing`` on the support foot's heading frame.

        dx [m] forward, width [m] lateral distance (positive = the swing foot's own side),
        turn [rad] heading change.
        """
        sup_side = "right" if swing == "left" else "left"
        th = self.heading(sup_side, support)
        side = 1.0 if swing == "left" else -1.0
        c, s = math.cos(th), math.sin(th)
        lx, ly = dx, side * width
        x = support.x + c * lx - s * ly
        y = support.y + s * lx + c * ly
        new_th = th + turn
        yaw = new_th + (self.splay if swing == "left" else -self.splay)
        return FootPose(x, y, yaw)


def build_plan(seed: int, duration_s: float, rate_hz: float) -> Plan:
    """Design the choreography for ``seed`` over ``duration_s`` [s] (deterministic per seed)."""
    rng = np.random.default_rng(np.random.SeedSequence([abs(int(seed)), int(seed < 0), 0x5EED]))
    u = lambda a, b: float(rng.uniform(a, b))  # noqa: E731
    splay = math.radians(u(2.0, 5.0))
    b = _Builder(rng, rate_hz, splay)
    hold0 = u(1.15, 1.4)
    hold_end = u(1.2, 1.5)
    rep_nominal = PATTERN_BEATS * 0.6
    n_reps = int(max(0, math.floor((duration_s - hold0 - hold_end) / (PATTERN_BEATS * 0.56))))
    if n_reps >= 1:
        beat = min(0.63, (duration_s - hold0 - hold_end) / (PATTERN_BEATS * n_reps))
    else:
        beat = 0.6
    turn_sign = 1.0 if rng.random() < 0.5 else -1.0
    width = NOMINAL_WIDTH + u(-0.015, 0.015)
    h_w = u(1.0, 1.01)
    stand_frac = u(0.3, 0.36)
    heading0 = u(-0.3, 0.3)
    initial = {
        "left": FootPose(-0.5 * width * math.sin(heading0), 0.5 * width * math.cos(heading0), heading0 + splay),
        "right": FootPose(0.5 * width * math.sin(heading0), -0.5 * width * math.cos(heading0), heading0 - splay),
    }
    feet = dict(initial)
    swings: list[SwingPlan] = []
    squats: list[SquatPlan] = []
    arm_modes: list[tuple[float, float, str]] = [(0.0, hold0, "rest")]
    t = hold0
    t_end_max = duration_s - 1.0
    rep = 0
    first = True

    def step(foot: str, nbeats: float, kind: str, dx: float, w: float, turn: float, lift: float,
             kick: dict | None = None, arms: str = "swing") -> bool:
        nonlocal t, first
        dur = nbeats * beat
        if t + dur > t_end_max + 1e-9:
            return False
        sup = "right" if foot == "left" else "left"
        stand = max(0.16, stand_frac * beat + u(-0.015, 0.015))
        t0 = b.snap(t + (0.0 if first else u(-0.02, 0.02)))
        tf = b.snap(t + dur - stand)
        end = b.land(foot, feet[sup], dx, w, turn)
        twist = -0.3 * dx * (1.0 if foot == "left" else -1.0)
        sp = SwingPlan(foot, t0, tf, feet[foot], end, lift, kind, pelvis_twist=twist)
        if kick is not None:
            t1 = b.snap(t0 + kick["frac"] * (tf - t0))
            sup_pose = feet[sup]
            th = b.heading(sup, sup_pose)
            c, s = math.cos(th), math.sin(th)
            side = 1.0 if foot == "left" else -1.0
            lx, ly = kick["x"], side * kick["y"]
            p1 = np.array([sup_pose.x + c * lx - s * ly, sup_pose.y + s * lx + c * ly, kick["z"]])
            yaw1 = th + kick["yaw"] * side
            rpy1 = np.array([0.0, kick["pitch"], yaw1])
            back = end.xy - p1[:2]
            back = back / max(np.linalg.norm(back), 1e-9)
            v1 = np.array([*(kick["v"] * back), 0.0])
            sp.mid = (t1, p1, rpy1, v1)
        swings.append(sp)
        feet[foot] = end
        arm_modes.append((t, t + dur, arms))
        t += dur
        first = False
        return True

    def squat(nbeats: float) -> bool:
        nonlocal t
        dur = nbeats * beat
        if t + dur > t_end_max + 1e-9:
            return False
        st0 = swings[-1].tf if swings else 0.0
        st1 = t + dur  # next liftoff (approximately)
        q0 = b.snap(st0 + u(0.1, 0.15))
        qf = b.snap(st1 - u(0.12, 0.16))
        q1 = b.snap(q0 + u(0.42, 0.55) * (qf - q0))
        squats.append(SquatPlan(q0, q1, qf, u(0.15, 0.22)))
        arm_modes.append((t, t + dur, "forward"))
        t += dur
        return True

    def repetition() -> bool:
        turns = np.array([u(0.9, 1.1) for _ in range(3)])
        turns = turn_sign * (math.pi / 2) * turns / turns.sum()
        ok = (
            step("left", 1, "forward", u(0.22, 0.3), width + u(-0.01, 0.01), u(-0.05, 0.05), u(0.045, 0.075))
            and step("right", 1, "forward", u(0.22, 0.3), width + u(-0.01, 0.01), u(-0.05, 0.05), u(0.045, 0.075))
            and step("left", 1, "forward", u(0.12, 0.2), width + u(-0.01, 0.01), 0.0, u(0.04, 0.06))
            and step("right", 2, "kick", u(0.0, 0.06), width + u(-0.01, 0.01), 0.0, 0.0,
                     kick={"x": u(0.36, 0.44), "y": u(0.1, 0.14), "z": u(0.29, 0.34), "pitch": u(0.3, 0.55),
                           "yaw": u(-0.1, 0.1), "frac": u(0.45, 0.55), "v": u(0.35, 0.5)}, arms="up")
            and step("right", 1, "backward", -u(0.18, 0.25), width + u(-0.01, 0.01), 0.0, u(0.04, 0.06))
            and step("left", 1, "backward", -u(0.16, 0.22), width + u(-0.01, 0.01), 0.0, u(0.04, 0.06))
            and step("right", 1, "side", u(-0.03, 0.03), width + u(0.15, 0.21), float(turns[0]), u(0.04, 0.06), arms="side")
            and step("left", 1, "close", u(-0.02, 0.02), width + u(-0.01, 0.01), float(turns[1]), u(0.04, 0.06), arms="side")
            and step("right", 1, "side", u(-0.03, 0.03), width + u(0.15, 0.21), float(turns[2]), u(0.04, 0.06), arms="side")
            and step("left", 1, "close", u(-0.02, 0.02), width + u(-0.01, 0.01), 0.0, u(0.04, 0.06), arms="side")
            and squat(2)
        )
        return bool(ok)

    if n_reps >= 1:
        for _ in range(n_reps):
            if not repetition():
                break
            rep += 1
    else:  # too short for a whole repetition: as much of the pattern as fits
        repetition()
    arm_modes.append((t, duration_s + 1.0, "rest"))
    return Plan(
        duration=duration_s, rate_hz=rate_hz, beat=beat, initial=initial, swings=swings, squats=squats,
        arm_modes=arm_modes, waist_height=h_w, splay=splay, alpha=u(0.5, 0.65), bob=u(0.006, 0.012),
        n_reps=rep, params={"hold_start": hold0, "turn_sign": turn_sign, "width": width, "stand_frac": stand_frac,
                            "rep_nominal_s": rep_nominal},
    )
