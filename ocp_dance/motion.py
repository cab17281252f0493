"""The Motion contract (``motion.npz``), written by both generation methods.

Keys (ARCHITECTURE.md): ``t`` (N,) [s] at the output step; ``q`` (N, nq) Pinocchio
configurations (free-flyer ``[x y z qx qy qz qw]`` then joints in model order);
``joint_names`` (nq - 7,); ``robot`` (registry name); ``contact`` (N, 2) bool [left, right];
``zmp_ref`` (N, 2) [m] desired ZMP; ``urdf`` (path inside example-robot-data's ``robots/``
or absolute); ``sole_frames`` (2,); ``sole_offsets`` (2, 3) [m]; ``sole_size`` (2,) [m];
``method`` ("ocp" | "baseline"); ``stats_json`` (solver statistics and timings, JSON);
optional ``robot_json``: what finds the robot again wherever the Motion was solved (the robot
TOML's text and path, the problem's execution parameters and the contact model the Motion was
planned with; :func:`ocp_dance.robots.registry.robot_spec`); optional ``foot_force`` (N, 2)
[N]: the plan's normal force on each sole [left, right], where the method plans forces (the
OCP's solved corner forces, linearly interpolated between its knots; the execution's
feed-forward distributes a double support's weight as the plan did); optional
``contact_wrench`` (N, 2, 6) [N, N m]: where the method plans forces, the floor's wrench on
each sole [left, right]: force (world axes), then its moment about the sole centre (world
axes). Anyone can check a Motion with Pinocchio alone.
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
    #: the robot as planned (:func:`ocp_dance.robots.registry.robot_spec`), or None (older files)
    robot_spec: dict[str, Any] | None = None
    #: (N, 2) [N] the plan's normal force per sole, or None (methods that plan no forces)
    foot_force: np.ndarray | None = None
    #: (N, 2, 6) [N, N m] the plan's wrench on each sole (force, moment about its centre; world
    #: axes), or None (methods that plan no forces)
    contact_wrench: np.ndarray | None = None

    @property
    def plan_contact(self):
        """The :class:`~ocp_dance.contact.ContactModel` the Motion was planned with, or None."""
        if not self.robot_spec or "contact" not in self.robot_spec:
            return None
        from .contact import ContactModel

        return ContactModel.from_dict(self.robot_spec["contact"], "motion robot_json")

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
            **({"robot_json": np.asarray(json.dumps(self.robot_spec, default=json_default))} if self.robot_spec else {}),
            **({"foot_force": np.asarray(self.foot_force, float)} if self.foot_force is not None else {}),
            **({"contact_wrench": np.asarray(self.contact_wrench, float)} if self.contact_wrench is not None else {}),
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
        spec = None
        if "robot_json" in z.files:
            try:
                spec = json.loads(str(z["robot_json"]))
            except json.JSONDecodeError:
                raise MotionFormatError(p, "robot_json", "expected a JSON string") from None
            if not isinstance(spec, dict):
                raise MotionFormatError(p, "robot_json", "expected a JSON object")
        foot_force = None
        if "foot_force" in z.files:
            foot_force = np.asarray(z["foot_force"], float)
            if foot_force.shape != (n, 2) or not np.all(np.isfinite(foot_force)) or np.any(foot_force < 0):
                raise MotionFormatError(p, "foot_force", f"expected ({n}, 2) finite normal forces >= 0 [N], got shape {foot_force.shape}")
        wrench = None
        if "contact_wrench" in z.files:
            wrench = np.asarray(z["contact_wrench"], float)
            if wrench.shape != (n, 2, 6) or not np.all(np.isfinite(wrench)):
                raise MotionFormatError(p, "contact_wrench", f"expected ({n}, 2, 6) finite wrenches [N, N m], got shape "
                                                             f"{wrench.shape}")
        return cls(
            t=t, q=q, joint_names=[str(x) for x in z["joint_names"]], robot=str(z["robot"]),
            contact=contact, zmp_ref=zmp, urdf=str(z["urdf"]),
            sole_frames=[str(x) for x in z["sole_frames"]], sole_offsets=np.asarray(z["sole_offsets"], float),
            sole_size=np.asarray(z["sole_size"], float), method=str(z["method"]), stats=stats, robot_spec=spec,
            foot_force=foot_force, contact_wrench=wrench,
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
