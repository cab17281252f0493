"""Leg task models (paper §3) and their JSON form ``ocp-dance/tasks@1``.

STEP and STAND form one exclusive sequence covering the capture's time range; SQUATs are
independent of it. Geometric skill parameters of a STEP are on the support-foot frame
Sigma_s: origin at the support foot's reference point on the floor, z up, x along the
support foot's heading (see :mod:`ocp_dance.tasks.recognize` for the reference point).
Units: s, m, rad.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ..errors import TaskFormatError

FORMAT = "ocp-dance/tasks@1"
FEET = ("left", "right")


@dataclass
class MidPoint:
    """Optional mid-point of a STEP's swing foot (paper eq. 3), on Sigma_s."""

    t1: float  # [s]
    r1: list[float]  # [m] (x, y, z)
    rpy1: list[float]  # [rad] roll, pitch, yaw of the swing foot


@dataclass
class Step:
    """One STEP: ``foot`` swings from t0 to tf and lands at (r_f, yaw_f) on Sigma_s."""

    foot: str
    t0: float  # [s]
    tf: float  # [s]
    r_f: list[float]  # [m] landing position (x, y) on Sigma_s
    yaw_f: float  # [rad] landing yaw of the swing foot on Sigma_s (roll, pitch of R_f are 0)
    psi_f: float  # [rad] waist yaw at tf on Sigma_s
    mid: MidPoint | None = None
    type: str = field(default="STEP", init=False)

    @property
    def support(self) -> str:
        """The support foot: the other one."""
        return "right" if self.foot == "left" else "left"


@dataclass
class Stand:
    """Both feet support the body from t0 to tf."""

    t0: float
    tf: float
    type: str = field(default="STAND", init=False)


@dataclass
class Squat:
    """The waist lowers by d1 [m] from t0 to t1 and rises again until tf."""

    t0: float
    t1: float
    tf: float
    d1: float
    type: str = field(default="SQUAT", init=False)


@dataclass
class TaskSequence:
    """A recognized (or ground-truth) task sequence.

    Attributes:
        tasks: STEPs, STANDs and SQUATs ordered by t0.
        initial: ``left_sole``/``right_sole`` as [x, y, yaw] in the world and
            ``waist_height`` [m] at t = 0.
        thresholds: recognition thresholds used (v_step [m/s], l_step [m], d_step [m],
            l_squat [m]).
        extra: further top-level keys (warnings, foot reference point, ...), kept verbatim.
    """

    source: str
    rate_hz: float
    tasks: list[Any]
    initial: dict[str, Any]
    thresholds: dict[str, float] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def steps(self) -> list[Step]:
        return [t for t in self.tasks if isinstance(t, Step)]

    @property
    def stands(self) -> list[Stand]:
        return [t for t in self.tasks if isinstance(t, Stand)]

    @property
    def squats(self) -> list[Squat]:
        return [t for t in self.tasks if isinstance(t, Squat)]

    @property
    def sequence(self) -> list[Step | Stand]:
        """The exclusive STEP/STAND sequence, ordered by time."""
        return sorted([t for t in self.tasks if not isinstance(t, Squat)], key=lambda t: t.t0)

    def counts(self) -> dict[str, int]:
        return {
            "STEP": len(self.steps),
            "STEP_left": sum(s.foot == "left" for s in self.steps),
            "STEP_right": sum(s.foot == "right" for s in self.steps),
            "STEP_mid": sum(s.mid is not None for s in self.steps),
            "STAND": len(self.stands),
            "SQUAT": len(self.squats),
        }

    # ---------------------------------------------------------------- JSON
    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "format": FORMAT,
            "source": self.source,
            "rate_hz": self.rate_hz,
            "thresholds": dict(self.thresholds),
            "initial": self.initial,
            "tasks": [],
        }
        for t in sorted(self.tasks, key=lambda t: (t.t0, t.type)):
            d = asdict(t)
            d = {"type": d.pop("type"), **d}
            out["tasks"].append(d)
        out.update(self.extra)
        return out

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(_rounded(self.to_dict()), indent=1) + "\n")

    @classmethod
    def from_dict(cls, d: Any, source: str = "<tasks>") -> "TaskSequence":
        return _parse(d, source)

    @classmethod
    def load(cls, path: str | Path) -> "TaskSequence":
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as e:
            raise TaskFormatError(p, "", f"cannot read the file ({e.strerror})") from None
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise TaskFormatError(p, f"line {e.lineno}", f"expected JSON ({e.msg})") from None
        return _parse(d, str(p))


def _rounded(x: Any) -> Any:
    if isinstance(x, float):
        return round(x, 6)
    if isinstance(x, dict):
        return {k: _rounded(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_rounded(v) for v in x]
    return x


def _num(src: str, where: str, v: Any, n: int | None = None) -> Any:
    """Check that v is a finite number (n is None) or a list of n finite numbers."""
    def ok(x: Any) -> bool:
        return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)

    if n is None:
        if not ok(v):
            raise TaskFormatError(src, where, f"expected a finite number, got {v!r}")
        return float(v)
    if not (isinstance(v, list) and len(v) == n and all(ok(x) for x in v)):
        raise TaskFormatError(src, where, f"expected a list of {n} numbers, got {v!r}")
    return [float(x) for x in v]


def _parse(d: Any, src: str) -> TaskSequence:
    if not isinstance(d, dict):
        raise TaskFormatError(src, "", "expected a JSON object")
    if d.get("format") != FORMAT:
        raise TaskFormatError(src, "format", f"expected {FORMAT!r}, got {d.get('format')!r}")
    for key in ("tasks", "initial", "rate_hz"):
        if key not in d:
            raise TaskFormatError(src, key, "missing")
    init = d["initial"]
    if not isinstance(init, dict):
        raise TaskFormatError(src, "initial", "expected an object")
    initial = {
        "left_sole": _num(src, "initial.left_sole", init.get("left_sole"), 3),
        "right_sole": _num(src, "initial.right_sole", init.get("right_sole"), 3),
        "waist_height": _num(src, "initial.waist_height", init.get("waist_height")),
    }
    tasks: list[Any] = []
    if not isinstance(d["tasks"], list):
        raise TaskFormatError(src, "tasks", "expected a list")
    for i, t in enumerate(d["tasks"]):
        w = f"tasks[{i}]"
        if not isinstance(t, dict):
            raise TaskFormatError(src, w, "expected an object")
        kind = t.get("type")
        t0 = _num(src, f"{w}.t0", t.get("t0"))
        tf = _num(src, f"{w}.tf", t.get("tf"))
        if not tf > t0:
            raise TaskFormatError(src, w, f"expected tf > t0, got t0={t0} tf={tf}")
        if kind == "STEP":
            if t.get("foot") not in FEET:
                raise TaskFormatError(src, f"{w}.foot", f"expected 'left' or 'right', got {t.get('foot')!r}")
            mid = t.get("mid")
            m = None
            if mid is not None:
                if not isinstance(mid, dict):
                    raise TaskFormatError(src, f"{w}.mid", "expected null or an object")
                t1 = _num(src, f"{w}.mid.t1", mid.get("t1"))
                if not t0 < t1 < tf:
                    raise TaskFormatError(src, f"{w}.mid.t1", f"expected t0 < t1 < tf, got {t1}")
                m = MidPoint(t1, _num(src, f"{w}.mid.r1", mid.get("r1"), 3), _num(src, f"{w}.mid.rpy1", mid.get("rpy1"), 3))
            tasks.append(
                Step(
                    t["foot"], t0, tf, _num(src, f"{w}.r_f", t.get("r_f"), 2),
                    _num(src, f"{w}.yaw_f", t.get("yaw_f")), _num(src, f"{w}.psi_f", t.get("psi_f")), m,
                )
            )
        elif kind == "STAND":
            tasks.append(Stand(t0, tf))
        elif kind == "SQUAT":
            t1 = _num(src, f"{w}.t1", t.get("t1"))
            if not t0 < t1 < tf:
                raise TaskFormatError(src, f"{w}.t1", f"expected t0 < t1 < tf, got {t1}")
            tasks.append(Squat(t0, t1, tf, _num(src, f"{w}.d1", t.get("d1"))))
        else:
            raise TaskFormatError(src, f"{w}.type", f"expected STEP, STAND or SQUAT, got {kind!r}")
    seq = sorted([t for t in tasks if not isinstance(t, Squat)], key=lambda t: t.t0)
    for a, b in zip(seq, seq[1:]):
        if b.t0 < a.tf - 1e-9:
            raise TaskFormatError(src, "tasks", f"STEP/STAND must not overlap: {a.type} ends {a.tf} after {b.type} starts {b.t0}")
    known = {"format", "source", "rate_hz", "thresholds", "initial", "tasks"}
    return TaskSequence(
        source=str(d.get("source", "")),
        rate_hz=_num(src, "rate_hz", d["rate_hz"]),
        tasks=tasks,
        initial=initial,
        thresholds={k: float(v) for k, v in (d.get("thresholds") or {}).items()},
        extra={k: v for k, v in d.items() if k not in known},
    )
