"""Acclaim ASF skeletons and AMC motions (the CMU database format) with forward kinematics.

ASF: ``:units`` (``length L``: 1 file unit = (1/L) inch, so CMU's ``length 0.45`` gives
0.056444 m; ``angle deg|rad``), ``:root`` (``order`` of the AMC root values, ``axis`` rotation
order, ``position``, ``orientation``), ``:bonedata`` (``direction`` unit vector in the world rest
frame, ``length``, ``axis a b c ORDER``, ``dof``), ``:hierarchy``.

AMC: frame number lines followed by ``<bone> <values in dof order>`` lines; CRLF or LF.

Forward kinematics (CMU's, as in the MANIFEST): with C = the bone's ``axis`` rotation and M the
frame's dof rotation, both composed in the ASF axis order (``XYZ`` -> ``Rz · Ry · Rx``),

    R_bone = R_parent · C · M · C^-1,      end_bone = end_parent + length · R_bone · direction.

The root has R_root = C_root · M_root · C_root^-1 (C_root from ``orientation``) and its end at
the AMC translation. Points: ``root`` and every bone's END (``ltibia`` = ankle, ``lfoot`` =
ball of the foot, ``ltoes`` = toe tip, ``lhipjoint`` = hip joint centre).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import CaptureError
from .bvh import axis_rotation
from .capture import Capture

#: AMC stores no frame rate; CMU's standard rate.
AMC_DEFAULT_RATE_HZ = 120.0


@dataclass
class AsfBone:
    """One ASF bone (lengths in file units, angles in radians).

    Attributes:
        name: bone name.
        direction: (3,) unit vector of the bone in the world rest frame.
        length: bone length [file units].
        axis: (3,) axis angles [rad], paired with the letters of ``order``.
        order: rotation order, e.g. ``"XYZ"`` (first letter applied first).
        dof: dof names in AMC value order (``rx``, ``ry``, ``rz``).
        parent: parent bone name (``root`` for the pelvis children).
    """

    name: str
    direction: np.ndarray
    length: float
    axis: np.ndarray
    order: str = "XYZ"
    dof: list[str] = field(default_factory=list)
    parent: str = ""


@dataclass
class AsfSkeleton:
    """A parsed ASF file.

    Attributes:
        source: the file.
        length_scale: metres per file length unit.
        length_value: the ``:units length`` value (0.45 for CMU).
        degrees: True when angles are in degrees.
        root_order: AMC root value order, e.g. ``["tx", "ty", "tz", "rx", "ry", "rz"]``.
        root_axis: root rotation order, e.g. ``"XYZ"``.
        root_position: (3,) [file units].
        root_orientation: (3,) [rad].
        bones: name -> bone, in file order.
        children: name -> child names (from ``:hierarchy``), ``root`` included.
    """

    source: str
    length_scale: float
    length_value: float
    degrees: bool
    root_order: list[str]
    root_axis: str
    root_position: np.ndarray
    root_orientation: np.ndarray
    bones: dict[str, AsfBone]
    children: dict[str, list[str]]
    notes: list[str] = field(default_factory=list)

    def order(self) -> list[str]:
        """Bones in parent-before-child order (breadth-first from ``root``)."""
        out, queue = [], list(self.children.get("root", []))
        while queue:
            b = queue.pop(0)
            out.append(b)
            queue.extend(self.children.get(b, []))
        return out


def euler(order: str, angles: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation applying ``angles[:, i]`` [rad] about axis ``order[i]`` in turn
    (fixed axes): ``order="XYZ"`` gives ``Rz · Ry · Rx``."""
    angles = np.atleast_2d(angles)
    R = np.broadcast_to(np.eye(3), (angles.shape[0], 3, 3)).copy()
    for i, letter in enumerate(order.upper()):
        R = axis_rotation("XYZ".index(letter), angles[:, i]) @ R
    return R


def _floats(src: str, lineno: int, toks: list[str], what: str) -> np.ndarray:
    try:
        return np.array([float(t) for t in toks])
    except ValueError:
        raise CaptureError(src, what, f"line {lineno}: expected numbers, found {' '.join(toks)!r}") from None


def read_asf(path: str | Path) -> AsfSkeleton:
    """Parse an ASF skeleton file (CRLF or LF).

    Raises:
        CaptureError: missing sections, malformed bones, unknown bones in the hierarchy.
    """
    src = str(path)
    p = Path(path)
    if not p.is_file():
        raise CaptureError(src, "", "no such ASF skeleton file")
    lines = p.read_bytes().decode("latin-1").splitlines()
    if not any(ln.strip() for ln in lines):
        raise CaptureError(src, "", "file is empty; expected an ASF skeleton")
    section = ""
    length_value, degrees = None, True
    root_order = ["tx", "ty", "tz", "rx", "ry", "rz"]
    root_axis = "XYZ"
    root_pos, root_ori = np.zeros(3), np.zeros(3)
    raw_bones: list[dict] = []
    cur: dict | None = None
    children: dict[str, list[str]] = {}
    in_limits = False
    seen_sections = set()
    for lineno, line in enumerate(lines, 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        toks = s.split()
        if s.startswith(":"):
            section = toks[0].lower()
            seen_sections.add(section)
            in_limits = False
            continue
        key = toks[0].lower()
        if section == ":units":
            if key == "length":
                length_value = float(toks[1])
            elif key == "angle":
                degrees = toks[1].lower().startswith("deg")
        elif section == ":root":
            if key == "order":
                root_order = [t.lower() for t in toks[1:]]
            elif key == "axis":
                root_axis = toks[1].upper()
            elif key == "position":
                root_pos = _floats(src, lineno, toks[1:4], ":root position")
            elif key == "orientation":
                root_ori = _floats(src, lineno, toks[1:4], ":root orientation")
        elif section == ":bonedata":
            if key == "begin":
                cur = {"line": lineno, "dof": []}
                in_limits = False
            elif key == "end":
                if cur is not None:
                    raw_bones.append(cur)
                cur = None
            elif cur is not None:
                if key == "limits":
                    in_limits = True
                elif in_limits and s.startswith("("):
                    pass
                else:
                    in_limits = False
                    if key == "name":
                        cur["name"] = toks[1]
                    elif key == "direction":
                        cur["direction"] = _floats(src, lineno, toks[1:4], "direction")
                    elif key == "length":
                        cur["length"] = float(_floats(src, lineno, toks[1:2], "length")[0])
                    elif key == "axis":
                        cur["axis"] = _floats(src, lineno, toks[1:4], "axis")
                        cur["order"] = toks[4].upper() if len(toks) > 4 else "XYZ"
                    elif key == "dof":
                        cur["dof"] = [t.lower() for t in toks[1:]]
        elif section == ":hierarchy":
            if key in ("begin", "end"):
                continue
            children.setdefault(toks[0], []).extend(toks[1:])
    for sec in (":bonedata", ":hierarchy"):
        if sec not in seen_sections:
            raise CaptureError(src, sec, f"not an ASF skeleton: no {sec} section")
    scale_deg = np.pi / 180.0 if degrees else 1.0
    bones: dict[str, AsfBone] = {}
    for b in raw_bones:
        for k in ("name", "direction", "length"):
            if k not in b:
                raise CaptureError(src, ":bonedata", f"bone starting at line {b['line']} has no {k!r}")
        d = b["direction"]
        nrm = np.linalg.norm(d)
        for dof in b["dof"]:
            if dof not in ("rx", "ry", "rz"):
                raise CaptureError(src, b["name"], f"dof {dof!r} is not supported; expected rx, ry, rz")
        bones[b["name"]] = AsfBone(
            name=b["name"], direction=d / nrm if nrm > 0 else d, length=b["length"],
            axis=b.get("axis", np.zeros(3)) * scale_deg, order=b.get("order", "XYZ"), dof=b["dof"],
        )
    for parent, kids in children.items():
        for k in kids:
            if k not in bones:
                raise CaptureError(src, ":hierarchy", f"bone {k!r} (child of {parent}) is not in :bonedata")
            bones[k].parent = parent
        if parent != "root" and parent not in bones:
            raise CaptureError(src, ":hierarchy", f"parent {parent!r} is not a bone")
    notes = []
    if length_value is None:
        length_value = 1.0
        notes.append(f"ASF {p.name}: no ':units length'; assumed 1 unit = 1 inch")
    scale = 0.0254 / length_value
    notes.append(f"units: ASF {p.name} ':units length {length_value:g}': 1 unit = 1/{length_value:g} inch = {scale:.6f} m; "
                 f"angles in {'degrees' if degrees else 'radians'}")
    return AsfSkeleton(
        source=src, length_scale=scale, length_value=length_value, degrees=degrees,
        root_order=root_order, root_axis=root_axis, root_position=root_pos,
        root_orientation=root_ori * scale_deg, bones=bones, children=children, notes=notes,
    )


def parse_amc(path: str | Path, skel: AsfSkeleton, notes: list[str]) -> dict[str, np.ndarray]:
    """Parse an AMC motion against its skeleton.

    Returns:
        name -> (N, k) values in the order the ASF declares (``root``: the root order), as in
        the file (angles in the file's unit).
    Raises:
        CaptureError: unknown bone, wrong value count, frames out of sequence, no frames.
    """
    src = str(path)
    lines = Path(path).read_bytes().decode("latin-1").splitlines()
    frames: list[dict[str, list[float]]] = []
    numbers: list[int] = []
    ndof = {name: len(b.dof) for name, b in skel.bones.items()}
    ndof["root"] = len(skel.root_order)
    for lineno, line in enumerate(lines, 1):
        s = line.strip()
        if not s or s.startswith("#") or s.startswith(":"):
            continue
        toks = s.split()
        if len(toks) == 1 and toks[0].isdigit():
            numbers.append(int(toks[0]))
            frames.append({})
            continue
        if not frames:
            raise CaptureError(src, f"line {lineno}", f"expected a frame number before {toks[0]!r}")
        name = toks[0]
        if name not in ndof:
            raise CaptureError(src, f"line {lineno}", f"bone {name!r} is not in the skeleton {Path(skel.source).name}")
        if len(toks) - 1 != ndof[name]:
            raise CaptureError(src, f"line {lineno}", f"bone {name} has {len(toks) - 1} values; the ASF declares {ndof[name]} dofs")
        try:
            frames[-1][name] = [float(t) for t in toks[1:]]
        except ValueError:
            raise CaptureError(src, f"line {lineno}", f"expected numbers for bone {name}, found {' '.join(toks[1:])!r}") from None
    if not frames:
        raise CaptureError(src, "frames", "no frames; expected an AMC motion (frame numbers followed by bone lines)")
    if numbers != list(range(numbers[0], numbers[0] + len(numbers))):
        bad = next(i for i in range(1, len(numbers)) if numbers[i] != numbers[i - 1] + 1)
        raise CaptureError(src, "frames", f"frame numbers are not consecutive: {numbers[bad - 1]} is followed by {numbers[bad]}")
    present = set().union(*frames)
    if len(frames) > 1 and set(frames[-1]) < present:
        notes.append(f"AMC: the last frame ({numbers[-1]}) is incomplete and was dropped")
        frames = frames[:-1]
        numbers = numbers[:-1]
    for i, fr in enumerate(frames):
        if set(fr) != present:
            miss = sorted(present - set(fr))
            raise CaptureError(src, f"frame {numbers[i]}", f"bone line(s) missing: {', '.join(miss)}")
    if "root" not in present:
        raise CaptureError(src, "root", "no root line in the frames")
    return {name: np.array([fr[name] for fr in frames], dtype=float) for name in present}


def amc_forward_kinematics(skel: AsfSkeleton, values: dict[str, np.ndarray], degrees: bool) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """World bone-end positions [file units] and rotations for every frame (file axes, y up).

    Args:
        skel: the ASF skeleton.
        values: from :func:`parse_amc`.
        degrees: AMC angles are degrees (else radians).
    Returns:
        ``(positions, rotations)``: ``root`` and bone name -> (N, 3) end positions; same keys ->
        (N, 3, 3) world rotations.
    """
    k = np.pi / 180.0 if degrees else 1.0
    root = values["root"]
    n = root.shape[0]
    order = skel.root_order
    t = np.tile(skel.root_position, (n, 1))
    ang = np.zeros((n, 3))
    for i, ch in enumerate(order):
        if ch in ("tx", "ty", "tz"):
            t[:, "xyz".index(ch[1])] = root[:, i]
        elif ch in ("rx", "ry", "rz"):
            ang[:, "xyz".index(ch[1])] = root[:, i] * k
    ax = skel.root_axis
    ang_ordered = np.stack([ang[:, "XYZ".index(c)] for c in ax], axis=1)
    C = euler(ax, np.array([[skel.root_orientation["XYZ".index(c)] for c in ax]]))[0]
    R_root = C @ euler(ax, ang_ordered) @ C.T
    pos = {"root": t}
    rot = {"root": R_root}
    for name in skel.order():
        b = skel.bones[name]
        C = euler(b.order, b.axis[None, :])[0]
        a = np.zeros((n, 3))
        if name in values:
            for i, dof in enumerate(b.dof):
                a[:, "xyz".index(dof[1])] = values[name][:, i] * k
        M = euler(b.order, np.stack([a[:, "XYZ".index(c)] for c in b.order], axis=1))
        R = rot[b.parent] @ C @ M @ C.T
        rot[name] = R
        pos[name] = pos[b.parent] + b.length * np.einsum("nij,j->ni", R, b.direction)
    return pos, rot


def find_skeleton(amc: Path) -> Path:
    """The ``.asf`` beside ``amc`` whose stem is the longest prefix of the AMC's stem.

    Raises:
        CaptureError: no such file (the message lists what was looked for and found).
    """
    cands = sorted(p for p in amc.parent.iterdir() if p.suffix.lower() == ".asf" and p.is_file())
    match = [p for p in cands if amc.stem.lower().startswith(p.stem.lower())]
    if not match:
        found = ", ".join(p.name for p in cands) or "none"
        raise CaptureError(
            amc, "skeleton",
            f"no ASF skeleton found: looked in {amc.parent} for an .asf whose name is a prefix of "
            f"{amc.stem!r} (e.g. {amc.stem.rsplit('_', 1)[0]}.asf); .asf files there: {found}; pass --skeleton",
        )
    return max(match, key=lambda p: len(p.stem))


def read_amc(
    path: str | Path,
    *,
    skeleton: str | Path | None = None,
    rate_hz: float | None = None,
    units: str | None = None,
    min_duration_s: float = 1.0,
) -> Capture:
    """Read an AMC motion (+ its ASF skeleton) into a skeleton :class:`Capture`.

    Args:
        path: the ``.amc`` file.
        skeleton: its ``.asf`` (default: found by :func:`find_skeleton`).
        rate_hz: the clip's rate [Hz]; AMC stores none, so 120 Hz is assumed without it.
        units: override of the ASF length unit (``m``, ``cm``, ``mm``, ``in``) — normally
            leave None: the ASF's ``:units length`` defines it.
        min_duration_s: shortest acceptable clip [s].
    Returns:
        Points ``root`` and every bone's end [m], z up (ASF y up mapped (x,y,z)->(z,x,y)),
        world rotations per bone.
    """
    from . import UNIT_SCALE, finalize_capture, normalize_units, resolve_rate

    src = str(path)
    amc = Path(path)
    asf = Path(skeleton) if skeleton is not None else find_skeleton(amc)
    skel = read_asf(asf)
    notes: list[str] = [f"skeleton: {asf.name}" + (" (found beside the AMC)" if skeleton is None else " (given)")]
    notes += skel.notes
    text_head = amc.read_bytes()[:4096].decode("latin-1").upper()
    degrees = skel.degrees
    if ":RADIANS" in text_head:
        degrees = False
    elif ":DEGREES" in text_head:
        degrees = True
    values = parse_amc(amc, skel, notes)
    if rate_hz is None:
        notes.append(f"rate: AMC stores no frame rate: assumed {AMC_DEFAULT_RATE_HZ:g} Hz; pass --rate")
        r = AMC_DEFAULT_RATE_HZ
    else:
        r = resolve_rate(src, None, rate_hz, "rate", notes)
    pos, rot = amc_forward_kinematics(skel, values, degrees)
    if units is not None:
        u = normalize_units(units, src, "units")
        scale, label, field, claim = UNIT_SCALE[u], u, "units", f"--units {u!r} was given"
        notes.append(f"units: {u} as given (--units), overriding the ASF length unit")
    else:
        scale, label, field = skel.length_scale, f"ASF length {skel.length_value:g}", ":units length"
        claim = f"says {skel.length_value:g} (1 unit = {skel.length_scale:.6f} m)"
    return finalize_capture(
        src, pos, r, kind="skeleton", scale=scale, units_label=label, units_field=field,
        units_claim=claim, notes=notes, up_default="+Y", rotations=rot, min_duration_s=min_duration_s,
    )
