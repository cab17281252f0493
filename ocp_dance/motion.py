"""The Motion contract (``motion.npz``), written by both generation methods.

Keys (ARCHITECTURE.md): ``t`` (N,) [s] at the output step; ``q`` (N, nq) Pinocchio
configurations (free-flyer ``[x y z qx qy qz qw]`` then joints in model order);
``joint_names`` (nq - 7,); ``robot`` (registry name); ``contact`` (N, 2) bool [left, right];
``zmp_ref`` (N, 2) [m] desired ZMP; ``urdf`` (path inside example-robot-data's ``robots/``
or absolute); ``sole_frames`` (2,); ``sole_offsets`` (2, 3) [m]; ``sole_size`` (2,) [m];
``method`` ("ocp" | "baseline"); ``stats_json`` (solver statistics and timings, JSON).
Anyone can check a Motion with Pinocchio alone.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError

KEYS = ("t", "q", "joint_names", "robot", "contact", "zmp_ref", "urdf", "sole_frames", "sole_offsets", "sole_size", "method", "stats_json")


class MotionFormatError(InputError):
    """A motion.npz file does not follow the contract."""


@dataclass
class Motion:
    """A generated robot motion (see the module docstring for the fields)."""

    t: np.ndarray
    q: np.ndarray
    joint_names: list[str]
    robot: str
    contact: np.ndarray
    zmp_ref: np.ndarray
    urdf: str
    sole_frames: list[str]
    sole_offsets: np.ndarray
    sole_size: np.ndarray
    method: str
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0]) if len(self.t) > 1 else 0.0

    def save(self, path: str | Path) -> None:
        """Write ``motion.npz`` (uncompressed npz; strings as unicode arrays)."""
        p = Path(path)
        tmp = p.with_name(f".{p.name}.tmp.npz")
        np.savez(
            tmp,
            t=np.asarray(self.t, float),
            q=np.asarray(self.q, float),
            joint_names=np.asarray(self.joint_names, dtype=str),
            robot=np.asarray(self.robot),
            contact=np.asarray(self.contact, bool),
            zmp_ref=np.asarray(self.zmp_ref, float),
            urdf=np.asarray(self.urdf),
            sole_frames=np.asarray(self.sole_frames, dtype=str),
            sole_offsets=np.asarray(self.sole_offsets, float),
            sole_size=np.asarray(self.sole_size, float),
            method=np.asarray(self.method),
            stats_json=np.asarray(json.dumps(self.stats, default=json_default)),
        )
        tmp.replace(p)

    def save_csv(self, path: str | Path) -> None:
        """``t, q...`` as CSV with a header naming every column (for other tools)."""
        names = ["t", "base_x", "base_y", "base_z", "base_qx", "base_qy", "base_qz", "base_qw", *self.joint_names]
        np.savetxt(path, np.column_stack([self.t, self.q]), delimiter=",", header=",".join(names), comments="", fmt="%.9g")

    @classmethod
    def load(cls, path: str | Path) -> "Motion":
        p = Path(path)
        try:
            z = np.load(p, allow_pickle=False)
        except FileNotFoundError:
            raise MotionFormatError(p, "", "no such file") from None
        except (OSError, ValueError, zipfile.BadZipFile) as e:
            raise MotionFormatError(p, "", f"expected a motion .npz file ({e})") from None
        missing = [k for k in KEYS if k not in z.files]
        if missing:
            raise MotionFormatError(p, ", ".join(missing), "missing key(s) of the Motion contract")
        t, q = np.asarray(z["t"], float), np.asarray(z["q"], float)
        n = len(t)
        if q.ndim != 2 or q.shape[0] != n:
            raise MotionFormatError(p, "q", f"expected shape ({n}, nq), got {q.shape}")
        contact, zmp = np.asarray(z["contact"], bool), np.asarray(z["zmp_ref"], float)
        if contact.shape != (n, 2):
            raise MotionFormatError(p, "contact", f"expected shape ({n}, 2), got {contact.shape}")
        if zmp.shape != (n, 2):
            raise MotionFormatError(p, "zmp_ref", f"expected shape ({n}, 2), got {zmp.shape}")
        if not np.all(np.isfinite(q)):
            raise MotionFormatError(p, "q", "expected finite values")
        try:
            stats = json.loads(str(z["stats_json"]))
        except json.JSONDecodeError:
            raise MotionFormatError(p, "stats_json", "expected a JSON string") from None
        return cls(
            t=t, q=q, joint_names=[str(x) for x in z["joint_names"]], robot=str(z["robot"]),
            contact=contact, zmp_ref=zmp, urdf=str(z["urdf"]),
            sole_frames=[str(x) for x in z["sole_frames"]], sole_offsets=np.asarray(z["sole_offsets"], float),
            sole_size=np.asarray(z["sole_size"], float), method=str(z["method"]), stats=stats,
        )


def json_default(o: Any) -> Any:
    """``json.dumps`` default for numpy values, dataclasses and plain objects."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    import dataclasses

    if dataclasses.is_dataclass(o):
        return dataclasses.asdict(o)
    if hasattr(o, "__dict__"):
        return vars(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
