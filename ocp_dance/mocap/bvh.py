"""BVH (Biovision hierarchy) skeleton motion: HIERARCHY + MOTION parsing and forward kinematics.

Conventions handled:

* any channel order per joint; rotations in degrees, applied in the listed order
  (``Zrotation Xrotation Yrotation`` -> ``R = Rz · Rx · Ry``, intrinsic);
* position channels on any joint (Bandai's files give all 22 joints 6 channels) replace the
  matching OFFSET component; joints without them use their OFFSET;
* ``End Site`` blocks become points named ``<parent>_end`` (``_end2``... if several);
* world position of a joint = parent position + R_parent · local translation, world rotation =
  R_parent · R_local.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import CaptureError
from .capture import Capture

_AXIS_ROT = {"X": 0, "Y": 1, "Z": 2}


@dataclass
class BvhJoint:
    """One node of the hierarchy.

    Attributes:
        name: joint name (``<parent>_end`` for an End Site).
        parent: index of the parent joint, -1 for a root.
        offset: (3,) OFFSET in file units.
        channels: channel names in file order (empty for an End Site).
        first_channel: column of the first channel in a MOTION row.
        end_site: True for End Site nodes.
    """

    name: str
    parent: int
    offset: np.ndarray
    channels: list[str] = field(default_factory=list)
    first_channel: int = 0
    end_site: bool = False


def axis_rotation(axis: int, angle_rad: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices about x (0), y (1) or z (2) by ``angle_rad`` (N,) [rad]."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    n = np.shape(angle_rad)[0]
    R = np.zeros((n, 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[:, axis, axis] = 1.0
    R[:, i, i] = c
    R[:, j, j] = c
    R[:, i, j] = -s
    R[:, j, i] = s
    return R


class _Tokens:
    """Whitespace/brace tokenizer over the HIERARCHY text with line numbers for messages."""

    def __init__(self, text: str, src: str):
        self.src = src
        self.toks: list[tuple[str, int]] = []
        for ln, line in enumerate(text.splitlines(), 1):
            for t in re.findall(r"[{}]|[^\s{}]+", line):
                self.toks.append((t, ln))
        self.i = 0

    def peek(self) -> str | None:
        return self.toks[self.i][0] if self.i < len(self.toks) else None

    def next(self, what: str) -> str:
        if self.i >= len(self.toks):
            raise CaptureError(self.src, "HIERARCHY", f"unexpected end of the hierarchy; expected {what}")
        t = self.toks[self.i][0]
        self.i += 1
        return t

    def expect(self, word: str) -> None:
        line = self.toks[self.i][1] if self.i < len(self.toks) else "end"
        t = self.next(repr(word))
        if t.upper() != word.upper():
            raise CaptureError(self.src, "HIERARCHY", f"line {line}: expected {word!r}, found {t!r}")

    def number(self, what: str) -> float:
        line = self.toks[self.i][1] if self.i < len(self.toks) else "end"
        t = self.next(what)
        try:
            return float(t)
        except ValueError:
            raise CaptureError(self.src, "HIERARCHY", f"line {line}: expected a number ({what}), found {t!r}") from None


def parse_bvh(path: str | Path) -> tuple[list[BvhJoint], np.ndarray, float]:
    """Parse a BVH file.

    Returns:
        ``(joints, motion, frame_time)``: joints in file order (parents first), motion
        (N, channels) as in the file, frame time [s].
    Raises:
        CaptureError: not a BVH file, malformed hierarchy, frame count/number mismatch.
    """
    src = str(path)
    raw = Path(path).read_bytes()
    text = raw.decode("utf-8", errors="replace").lstrip("\ufeff")
    stripped = text.lstrip()
    if not stripped.upper().startswith("HIERARCHY"):
        first = stripped[:40].splitlines()[0] if stripped else ""
        raise CaptureError(src, "HIERARCHY", f"not a BVH file: expected it to start with 'HIERARCHY', found {first!r}")
    m = re.search(r"^\s*MOTION\s*$", text, flags=re.MULTILINE | re.IGNORECASE)
    if m is None:
        raise CaptureError(src, "MOTION", "no MOTION section; expected 'MOTION', 'Frames: N', 'Frame Time: dt' and the data")
    head, motion_text = text[: m.start()], text[m.end():]

    tk = _Tokens(head, src)
    tk.expect("HIERARCHY")
    joints: list[BvhJoint] = []
    n_channels = 0
    names: set[str] = set()

    def parse_joint(name: str, parent: int) -> None:
        nonlocal n_channels
        if name in names:
            raise CaptureError(src, "HIERARCHY", f"joint name {name!r} appears twice")
        names.add(name)
        tk.expect("{")
        tk.expect("OFFSET")
        off = np.array([tk.number("OFFSET x"), tk.number("OFFSET y"), tk.number("OFFSET z")])
        tk.expect("CHANNELS")
        k = int(tk.number("channel count"))
        chans = [tk.next("channel name") for _ in range(k)]
        for ch in chans:
            if not re.fullmatch(r"[XYZ](position|rotation)", ch, flags=re.IGNORECASE):
                raise CaptureError(src, "HIERARCHY", f"joint {name}: unknown channel {ch!r}; expected Xposition..Zrotation")
        me = len(joints)
        joints.append(BvhJoint(name, parent, off, [c[0].upper() + c[1:].lower() for c in chans], n_channels))
        n_channels += k
        n_end = 0
        while True:
            t = tk.next("JOINT, End Site or '}'")
            if t == "}":
                return
            if t.upper() == "JOINT":
                parse_joint(tk.next("joint name"), me)
            elif t.upper() == "END":
                tk.expect("Site")
                tk.expect("{")
                tk.expect("OFFSET")
                eo = np.array([tk.number("OFFSET x"), tk.number("OFFSET y"), tk.number("OFFSET z")])
                tk.expect("}")
                n_end += 1
                ename = f"{name}_end" + ("" if n_end == 1 else str(n_end))
                names.add(ename)
                joints.append(BvhJoint(ename, me, eo, [], n_channels, end_site=True))
            else:
                raise CaptureError(src, "HIERARCHY", f"joint {name}: expected JOINT, End Site or '}}', found {t!r}")

    while tk.peek() is not None:
        t = tk.next("ROOT")
        if t.upper() != "ROOT":
            raise CaptureError(src, "HIERARCHY", f"expected ROOT, found {t!r}")
        parse_joint(tk.next("root name"), -1)
    if not joints:
        raise CaptureError(src, "HIERARCHY", "no ROOT joint")

    fm = re.match(r"\s*Frames:\s*(\d+)\s*\n\s*Frame\s+Time:\s*(\S+)\s*\n?", motion_text, flags=re.IGNORECASE)
    if fm is None:
        raise CaptureError(src, "MOTION", "expected 'Frames: N' and 'Frame Time: dt' after MOTION")
    n_frames = int(fm.group(1))
    try:
        frame_time = float(fm.group(2))
    except ValueError:
        raise CaptureError(src, "Frame Time", f"expected a number of seconds, found {fm.group(2)!r}") from None
    body = motion_text[fm.end():]
    try:
        values = np.array(body.split(), dtype=float)
    except ValueError:
        bad = next(t for t in body.split() if not _is_float(t))
        raise CaptureError(src, "MOTION", f"expected numbers in the frame data, found {bad!r}") from None
    want = n_frames * n_channels
    if values.size != want:
        raise CaptureError(
            src, "MOTION",
            f"'Frames: {n_frames}' x {n_channels} channels needs {want} numbers, found {values.size}"
            + (" (truncated file?)" if values.size < want else ""),
        )
    return joints, values.reshape(n_frames, n_channels), frame_time


def _is_float(t: str) -> bool:
    try:
        float(t)
        return True
    except ValueError:
        return False


def bvh_forward_kinematics(joints: list[BvhJoint], motion: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """World joint positions and rotations for every frame (file units, file axes).

    Args:
        joints: from :func:`parse_bvh` (parents before children).
        motion: (N, channels) channel values; rotations in degrees.
    Returns:
        ``(positions, rotations)``: name -> (N, 3) for every joint and End Site; name ->
        (N, 3, 3) world rotation for every joint (End Sites excluded).
    """
    n = motion.shape[0]
    pos: list[np.ndarray] = []
    rot: list[np.ndarray] = []
    for jt in joints:
        t = np.broadcast_to(jt.offset, (n, 3)).copy()
        R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        for k, ch in enumerate(jt.channels):
            col = motion[:, jt.first_channel + k]
            a = _AXIS_ROT[ch[0]]
            if ch.endswith("position"):
                t[:, a] = col
            else:
                R = R @ axis_rotation(a, np.deg2rad(col))
        if jt.parent < 0:
            pos.append(t)
            rot.append(R)
        else:
            Rp, pp = rot[jt.parent], pos[jt.parent]
            pos.append(pp + np.einsum("nij,nj->ni", Rp, t))
            rot.append(Rp @ R)
    positions = {jt.name: pos[i] for i, jt in enumerate(joints)}
    rotations = {jt.name: rot[i] for i, jt in enumerate(joints) if not jt.end_site}
    return positions, rotations


def read_bvh(
    path: str | Path,
    *,
    rate_hz: float | None = None,
    units: str | None = None,
    min_duration_s: float = 1.0,
) -> Capture:
    """Read a BVH file into a skeleton :class:`Capture`.

    Points are the world positions of every joint (by joint name) and End Site
    (``<parent>_end``); ``rotations`` the joints' world rotations (re-expressed in the z-up
    frame). Units are not stored in BVH: unless ``units`` is given they are chosen (m, cm, mm
    or inch) so that the joints' vertical extent is human-sized. The rate is 1 / Frame Time.
    The up axis is detected from the data (BVH is conventionally y up).

    Args:
        path: the ``.bvh`` file.
        rate_hz: rate override [Hz].
        units: unit override.
        min_duration_s: shortest acceptable clip [s].
    Raises:
        CaptureError: one line naming the file and the field.
    """
    from . import (UNIT_SCALE, detect_up_axis, finalize_capture, guess_units, normalize_units,
                   resolve_rate, vertical_span, z_up_matrix)

    src = str(path)
    joints, motion, frame_time = parse_bvh(path)
    notes: list[str] = []
    carriers, differ = [], []
    for j in joints:
        if j.parent >= 0 and any(c.endswith("position") for c in j.channels):
            carriers.append(j.name)
            for k, ch in enumerate(j.channels):
                col = motion[:, j.first_channel + k]
                if ch.endswith("position") and col.size and np.max(np.abs(col - j.offset[_AXIS_ROT[ch[0]]])) > 1e-4 * (1 + abs(j.offset).max()):
                    differ.append(j.name)
                    break
    if carriers:
        diff = f"; they differ from the OFFSET on {', '.join(differ[:5])}{' ...' if len(differ) > 5 else ''}" if differ else ""
        notes.append(f"BVH: {len(carriers)} non-root joint(s) carry position channels, which replace their OFFSETs "
                     f"({len(carriers) - len(differ)} equal them{diff})")
    file_rate = 1.0 / frame_time if frame_time > 0 else float("nan")
    r = resolve_rate(src, file_rate, rate_hz, "Frame Time", notes)
    pos, rots = bvh_forward_kinematics(joints, motion)

    if units is not None:
        u = normalize_units(units, src, "units")
        field, claim = "units", f"--units {u!r} was given"
        notes.append(f"units: {u} as given (--units); BVH stores no units")
    else:
        axis, sign, _ = detect_up_axis(pos, "+Y")
        P = z_up_matrix(axis, sign)
        span_raw = vertical_span({k: v @ P.T for k, v in pos.items()})
        g = guess_units(span_raw)
        if g is None:
            raise CaptureError(
                src, "units",
                f"BVH stores no units and the joints span {span_raw:.4g} file units vertically, "
                f"which is not a 0.3-3 m human in m, cm, mm or inches; pass --units",
            )
        u = g
        field, claim = "units", f"guessed {u!r} from the body size"
        notes.append(f"units: {u} guessed (BVH stores no units): the joints span {span_raw:.4g} file units "
                     f"vertically (95th percentile), {span_raw * UNIT_SCALE[u]:.2f} m in {u}")
    return finalize_capture(
        src, pos, r, kind="skeleton", scale=UNIT_SCALE[u], units_label=u, units_field=field,
        units_claim=claim, notes=notes, up_default="+Y", rotations=rots, min_duration_s=min_duration_s,
    )
