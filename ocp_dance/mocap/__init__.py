"""Motion-capture input: every supported file format into one :class:`Capture` contract.

Public API:

* :func:`load_capture` — read a ``.c3d``, ``.bvh``, ``.amc`` (+ ``.asf``) or MoCap Toolbox
  ``.mat`` file, dispatching on content (magic bytes / first keywords) and extension.
* :mod:`.markers` — marker-set presets (:func:`resolve_markers`, :class:`MarkerMap`) and gap
  filling (:func:`fill_gaps`).

The contract every reader delivers (see :mod:`.capture`): metres, world z up (right-handed),
``times`` from 0 at ``rate_hz``, NaN for missing samples, and one human-readable line per
assumption or conversion in ``capture.notes`` (units and why, up axis and the evidence, where
the rate came from).

The helpers in this module (units table, up-axis detection, scale sanity check, the common
``finalize_capture`` step) are shared by the reader modules; they are defined before the
readers are imported at the bottom of this file, so ``from . import finalize_capture`` inside a
reader works whichever module is imported first.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from ..errors import CaptureError
from .capture import Capture

# --------------------------------------------------------------------------------------------
# units

#: metres per file unit for the unit names the readers and ``--units`` accept.
UNIT_SCALE: dict[str, float] = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001, "in": 0.0254}
_UNIT_ALIASES = {
    "m": "m", "meter": "m", "meters": "m", "metre": "m", "metres": "m",
    "dm": "dm", "cm": "cm", "centimeter": "cm", "centimeters": "cm", "centimetre": "cm", "centimetres": "cm",
    "mm": "mm", "millimeter": "mm", "millimeters": "mm", "millimetre": "mm", "millimetres": "mm",
    "in": "in", "inch": "in", "inches": "in", '"': "in",
}
#: plausible vertical extent [m] of a human body's markers/joints (lowest to highest).
HUMAN_SPAN_M = (0.3, 3.0)
#: typical vertical extent [m] of an adult's markers/joints, used to guess undeclared units.
TYPICAL_SPAN_M = 1.6


def normalize_units(units: str, source: object, field: str) -> str:
    """Canonical unit name (``m``, ``dm``, ``cm``, ``mm``, ``in``) for ``units``.

    Raises:
        CaptureError: an unknown unit name (the message lists the accepted ones).
    """
    key = str(units).strip().strip("\x00").lower()
    if key in _UNIT_ALIASES:
        return _UNIT_ALIASES[key]
    raise CaptureError(source, field, f"unknown length unit {units!r}; expected one of m, cm, mm, in")


def guess_units(span_raw: float, candidates: tuple[str, ...] = ("m", "cm", "mm", "in")) -> str | None:
    """The unit that makes a raw vertical extent ``span_raw`` (file units) most human-sized.

    Among ``candidates`` whose converted span lies in :data:`HUMAN_SPAN_M`, the one closest (in
    log ratio) to :data:`TYPICAL_SPAN_M`; ``None`` when none is plausible.
    """
    if not np.isfinite(span_raw) or span_raw <= 0:
        return None
    ok = [(abs(np.log(span_raw * UNIT_SCALE[u] / TYPICAL_SPAN_M)), u) for u in candidates
          if HUMAN_SPAN_M[0] <= span_raw * UNIT_SCALE[u] <= HUMAN_SPAN_M[1]]
    return min(ok)[1] if ok else None


def _fmt_len(x: float) -> str:
    """A length [m] printed with sensible precision (``1712``, ``1.71``, ``0.017``)."""
    if not np.isfinite(x):
        return "nan"
    if abs(x) >= 100:
        return f"{x:.0f}"
    if abs(x) >= 1:
        return f"{x:.2f}"
    return f"{x:.3g}"


# --------------------------------------------------------------------------------------------
# array helpers


def nanmean_stack(arrays: list[np.ndarray]) -> np.ndarray:
    """Element-wise mean of equally shaped arrays ignoring NaN (NaN where all are NaN), no warnings."""
    stack = np.stack(arrays, axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(stack, axis=0)


def _valid_rows(p: np.ndarray) -> np.ndarray:
    """(N,) bool: samples of an (N, 3) track with all three coordinates finite."""
    return np.isfinite(p).all(axis=1)


def moving_tracks(points: dict[str, np.ndarray]) -> list[str]:
    """Names of tracks that have samples and move (static nodes such as a BVH ``joint_Root`` at the
    origin are left out of body-geometry estimates). Falls back to all non-empty tracks."""
    nonempty = [k for k, p in points.items() if _valid_rows(p).any()]
    moving = []
    for k in nonempty:
        p = points[k][_valid_rows(points[k])]
        if p.shape[0] > 1 and np.ptp(p, axis=0).max() > 0:
            moving.append(k)
    return moving or nonempty


def vertical_span(points: dict[str, np.ndarray], axis: int = 2) -> float:
    """95th percentile over frames of the extent (highest minus lowest track) along ``axis``.

    Args:
        points: name -> (N, 3) tracks (any units; the result is in the same units).
        axis: index of the vertical axis in the tracks.
    Returns:
        The span, NaN when no frame has two valid tracks.
    """
    names = moving_tracks(points)
    if not names:
        return float("nan")
    h = np.stack([points[k][:, axis] for k in names], axis=1)  # (N, M)
    good = np.isfinite(h).sum(axis=1) >= 2
    if not good.any():
        return float("nan")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ext = np.nanmax(h[good], axis=1) - np.nanmin(h[good], axis=1)
    return float(np.percentile(ext, 95))


# --------------------------------------------------------------------------------------------
# up axis

#: track names that sit at the feet / at the head, used to detect the up axis.
FOOT_NAME_RE = re.compile(r"(toe|hee|ankle|ank$|^[lr]ank|foot|mt5|tibia)", re.IGNORECASE)
HEAD_NAME_RE = re.compile(r"(head|fhd$|bhd$|^c7$|neck|clav|strn|sternum|shoulder|sho$)", re.IGNORECASE)
_AXES = "XYZ"


def detect_up_axis(points: dict[str, np.ndarray], default: str | None = None) -> tuple[int, int, str]:
    """Which file axis points up, from the data.

    With foot-like and head-like track names (see :data:`FOOT_NAME_RE`, :data:`HEAD_NAME_RE`)
    the up direction is the dominant component of the median (over frames) vector from the
    mean foot track to the mean head track. Without them, the axis along which the tracks
    spread most (median per-frame extent) is vertical and its sign is ``default``'s (else +).

    Args:
        points: name -> (N, 3) tracks in file axes (any units).
        default: the format's conventional up axis (``"Y"``, ``"+Z"``, ...), used for the sign or
            when the data are inconclusive.
    Returns:
        ``(axis index 0..2, sign +1/-1, evidence)`` where evidence is a human-readable phrase.
    """
    dflt_axis, dflt_sign = 2, 1
    if default:
        d = default.strip().upper()
        dflt_sign = -1 if d.startswith("-") else 1
        dflt_axis = _AXES.index(d.lstrip("+-"))
    names = moving_tracks(points)
    feet = [k for k in names if FOOT_NAME_RE.search(k)]
    heads = [k for k in names if HEAD_NAME_RE.search(k) and k not in feet]
    if feet and heads:
        v = nanmean_stack([points[k] for k in heads]) - nanmean_stack([points[k] for k in feet])
        v = v[_valid_rows(v)]
        if v.shape[0]:
            med = np.median(v, axis=0)
            a = int(np.argmax(np.abs(med)))
            if abs(med[a]) > 0.5 * np.linalg.norm(med):
                s = 1 if med[a] > 0 else -1
                vec = ", ".join(f"{x:.3g}" for x in med)
                return a, s, (f"median head-minus-feet vector ({vec}) in file units "
                              f"({len(heads)} head-like, {len(feet)} foot-like tracks)")
    if len(names) >= 2:
        stack = np.stack([points[k] for k in names], axis=1)  # (N, M, 3)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ext = np.nanmax(stack, axis=1) - np.nanmin(stack, axis=1)  # (N, 3)
        ext = ext[np.isfinite(ext).all(axis=1)]
        if ext.shape[0]:
            med = np.median(ext, axis=0)
            order = np.sort(med)
            if order[-1] > 1.2 * order[-2]:
                a = int(np.argmax(med))
                s = dflt_sign if a == dflt_axis else 1
                return a, s, (f"largest body extent along {_AXES[a]} (no head/foot names to fix the "
                              f"sign: assumed {'+' if s > 0 else '-'})")
    return dflt_axis, dflt_sign, "data inconclusive: kept the format's convention"


def z_up_matrix(axis: int, sign: int) -> np.ndarray:
    """Proper rotation P (3x3) taking file coordinates with ``sign``·e_axis up to z-up ones.

    New z = sign·e_axis, new x = the next axis cyclically, new y = z × x. For +Y up this is
    (x, y, z) -> (z, x, y); for +Z up the identity.
    """
    ez = np.zeros(3)
    ez[axis] = sign
    ex = np.zeros(3)
    ex[(axis + 1) % 3] = 1.0
    ey = np.cross(ez, ex)
    return np.stack([ex, ey, ez], axis=0)


def _describe_map(P: np.ndarray) -> str:
    """``(x, y, z) -> (z, x, y)`` style description of a signed permutation."""
    out = []
    for row in P:
        j = int(np.argmax(np.abs(row)))
        out.append(("-" if row[j] < 0 else "") + "xyz"[j])
    return "(x, y, z) -> (" + ", ".join(out) + ")"


# --------------------------------------------------------------------------------------------
# rate


def snap_rate(rate: float) -> float:
    """A rate [Hz] rounded to an integer when within 0.01 % of one (``1/0.0333333`` -> 30)."""
    r = float(rate)
    if np.isfinite(r) and r > 0 and abs(r - round(r)) <= 1e-4 * r:
        return float(round(r))
    return r


# --------------------------------------------------------------------------------------------
# the common last step of every reader


def finalize_capture(
    source: str | Path,
    raw_points: dict[str, np.ndarray],
    rate_hz: float,
    *,
    kind: str,
    scale: float,
    units_label: str,
    units_field: str,
    units_claim: str,
    notes: list[str],
    up_default: str | None,
    rotations: dict[str, np.ndarray] | None = None,
    min_duration_s: float = 1.0,
) -> Capture:
    """Turn tracks in file units and file axes into a :class:`Capture` (m, z up, t from 0).

    Steps: reject empty / all-NaN input; detect the up axis and rotate to z up (rotations are
    re-expressed as ``P R P^T`` so the rest pose stays the identity); scale to metres; check the
    body is human-sized (:data:`HUMAN_SPAN_M`); check the clip lasts ``min_duration_s``.

    Args:
        source: file name used in messages and ``capture.source``.
        raw_points: name -> (N, 3) tracks in file units and axes, NaN = missing.
        rate_hz: sampling rate [Hz].
        kind: ``"markers"`` or ``"skeleton"``.
        scale: metres per file unit.
        units_label: the unit name used (``"mm"``...), for messages.
        units_field: the file field the unit came from (``"POINT:UNITS"``, ``"units"``...).
        units_claim: how the unit was obtained, e.g. ``"says 'm'"`` — the scale error reads
            ``"<units_field>: <units_claim> but the markers span ..."``.
        notes: notes gathered by the reader (this function appends to them).
        up_default: the format's conventional up axis (``"+Y"``, ``"+Z"``) or None.
        rotations: joint name -> (N, 3, 3) world rotations in file axes (skeletons).
        min_duration_s: shortest acceptable clip [s] (frames / rate).
    Raises:
        CaptureError: one line naming the file and the field.
    """
    src = str(source)
    notes = list(notes)
    if not raw_points:
        raise CaptureError(src, "points", "the file holds no marker or joint tracks")
    n = next(iter(raw_points.values())).shape[0]
    if n == 0:
        raise CaptureError(src, "frames", "the file holds 0 frames; expected a motion")
    empty = [k for k, p in raw_points.items() if not _valid_rows(p).any()]
    if len(empty) == len(raw_points):
        shown = ", ".join(empty[:40]) + (" ..." if len(empty) > 40 else "")
        raise CaptureError(src, "points", f"every track is all NaN (no valid sample): {shown}")
    if empty:
        shown = ", ".join(empty[:20]) + (" ..." if len(empty) > 20 else "")
        notes.append(f"{len(empty)} track(s) have no valid sample (all NaN): {shown}")

    axis, sign, evidence = detect_up_axis(raw_points, up_default)
    P = z_up_matrix(axis, sign)
    up = ("+" if sign > 0 else "-") + _AXES[axis]
    conv = "" if np.allclose(P, np.eye(3)) else f"; converted to z up with {_describe_map(P)}"
    expect = f" (the format's convention is {up_default})" if up_default else ""
    notes.append(f"up axis: {up} in the file, from the {evidence}{expect}{conv}")

    pts = {k: (np.asarray(p, dtype=float) @ P.T) * scale for k, p in raw_points.items()}
    rots = {}
    for k, R in (rotations or {}).items():
        rots[k] = np.einsum("ij,njk,lk->nil", P, R, P)

    span = vertical_span(pts, axis=2)
    lo, hi = HUMAN_SPAN_M
    if not (lo <= span <= hi):
        what = "joints" if kind == "skeleton" else "markers"
        hint = guess_units(span / scale)
        fix = f" (pass --units {hint})" if hint and hint != units_label else ""
        raise CaptureError(
            src, units_field,
            f"{units_claim} but the {what} span {_fmt_len(span)} m vertically; "
            f"expected a human {lo:g}-{hi:g} m tall{fix}",
        )
    notes.append(f"body scale check: the {'joints' if kind == 'skeleton' else 'markers'} span "
                 f"{span:.2f} m vertically (95th percentile), a plausible human size")

    length_s = n / rate_hz
    if length_s < min_duration_s:
        raise CaptureError(
            src, "duration",
            f"{length_s:.2f} s long ({n} frames at {rate_hz:g} Hz); expected at least "
            f"{(f'{min_duration_s:.1f}' if round(min_duration_s, 1) == min_duration_s else f'{min_duration_s:g}')} s",
        )
    return Capture(
        times=np.arange(n) / rate_hz,
        points=pts,
        rate_hz=float(rate_hz),
        source=src,
        kind=kind,
        rotations=rots,
        notes=notes,
    )


def resolve_rate(source: object, file_rate: float | None, rate_hz: float | None, origin: str,
                 notes: list[str], default: float | None = None) -> float:
    """The rate to use [Hz] and a note saying where it came from.

    Args:
        file_rate: the rate stored in the file (None when the format stores none).
        rate_hz: the caller's override (``--rate``).
        origin: the file field the rate came from, e.g. ``"POINT:RATE"``.
        default: the assumed rate when neither is given.
    """
    if rate_hz is not None:
        r = float(rate_hz)
        if not np.isfinite(r) or r <= 0:
            raise CaptureError(source, "rate_hz", f"expected a positive frame rate, got {rate_hz}")
        was = f" (the file says {file_rate:g} Hz in {origin})" if file_rate else ""
        notes.append(f"rate: {r:g} Hz as given (--rate){was}")
        return r
    if file_rate is not None:
        if not np.isfinite(file_rate) or file_rate <= 0:
            raise CaptureError(source, origin, f"expected a positive frame rate, got {file_rate}; pass --rate")
        r = snap_rate(file_rate)
        rounded = f" (rounded from {file_rate:.8g})" if r != file_rate else ""
        notes.append(f"rate: {r:g} Hz from {origin}{rounded}")
        return r
    if default is None:
        raise CaptureError(source, "rate", "the file stores no frame rate; pass --rate")
    return float(default)


# --------------------------------------------------------------------------------------------
# dispatch

_EXT_FORMAT = {".c3d": "c3d", ".bvh": "bvh", ".amc": "amc", ".asf": "asf", ".mat": "mat"}
_SUPPORTED = ".c3d (Vicon/C3D markers), .bvh (skeleton), .amc + .asf (Acclaim/CMU skeleton), .mat (MoCap Toolbox)"


def sniff_format(path: str | Path) -> str | None:
    """The capture format from the file's first bytes: ``c3d``, ``mat``, ``mat73``, ``bvh``,
    ``asf``, ``amc`` or None (not recognised)."""
    with open(path, "rb") as f:
        head = f.read(4096)
        if len(head) >= 2 and head[1] == 0x50 and head[0] >= 1:
            f.seek((head[0] - 1) * 512)
            par = f.read(4)
            if len(par) == 4 and par[3] in (84, 85, 86):
                return "c3d"
    if head.startswith(b"MATLAB 5.0 MAT-file"):
        return "mat"
    if head.startswith(b"MATLAB 7.3 MAT-file"):
        return "mat73"
    if b"\x00" in head:
        return None
    text = head.decode("latin-1")
    if text.lstrip("\ufeff\xef\xbb\xbf \t\r\n").upper().startswith("HIERARCHY"):
        return "bvh"
    lines = [ln.strip() for ln in text.splitlines()]
    keys = {ln.split()[0].lower() for ln in lines if ln.startswith(":") and ln.split()}
    if keys & {":bonedata", ":hierarchy"} or {":version", ":root"} <= keys:
        return "asf"
    if keys & {":fully-specified", ":degrees", ":radians"}:
        return "amc"
    body = [ln for ln in lines if ln and not ln.startswith("#") and not ln.startswith(":")]
    if len(body) >= 2 and body[0].isdigit() and body[1].lower().startswith("root "):
        return "amc"
    return None


def load_capture(
    path: str | Path,
    *,
    rate_hz: float | None = None,
    units: str | None = None,
    skeleton: str | Path | None = None,
    min_duration_s: float = 1.0,
) -> Capture:
    """Read a motion capture into the :class:`Capture` contract (metres, z up, t from 0).

    The format is recognised from the content (C3D header, MAT-file banner, ``HIERARCHY``,
    ASF/AMC keywords) and, when the content is not recognised, from the extension (so a
    broken ``.bvh`` gets a BVH-specific error).

    Args:
        path: a ``.c3d``, ``.bvh``, ``.amc`` or ``.mat`` file.
        rate_hz: override the file's frame rate [Hz] (required for a correct AMC timing when
            the clip is not 120 Hz: AMC stores no rate).
        units: override / declare the file's length unit (``m``, ``cm``, ``mm``, ``in``).
        skeleton: the ``.asf`` of an ``.amc`` (default: the ``.asf`` beside it whose stem is a
            prefix of the AMC's stem).
        min_duration_s: shortest acceptable clip [s].
    Returns:
        The capture; ``capture.notes`` says what was assumed or converted.
    Raises:
        CaptureError: one line naming the file, the field and what was expected.
    """
    p = Path(path)
    if not p.exists():
        raise CaptureError(p, "", "no such file")
    if p.is_dir():
        raise CaptureError(p, "", f"is a folder; expected a capture file: {_SUPPORTED}")
    if p.stat().st_size == 0:
        raise CaptureError(p, "", f"file is empty (0 bytes); expected a motion capture: {_SUPPORTED}")
    ext = p.suffix.lower()
    ext_fmt = _EXT_FORMAT.get(ext)
    fmt = sniff_format(p)
    pre: list[str] = []
    if fmt is None:
        fmt = ext_fmt
    elif fmt != ext_fmt and not (fmt == "mat73" and ext_fmt == "mat"):
        pre.append(f"format: the content is {fmt.upper()} although the extension is {ext or 'missing'}; read it as {fmt.upper()}")
    if fmt is None:
        raise CaptureError(p, "format", f"unknown capture format (extension {ext or 'none'!r}, content not recognised); expected {_SUPPORTED}")
    if fmt == "mat73":
        raise CaptureError(p, "format", "MATLAB v7.3 (HDF5) .mat files are not supported; re-save the struct with save(..., '-v7')")
    if fmt == "asf":
        raise CaptureError(p, "format", "this is an ASF skeleton, which holds no motion; load the .amc clip (and pass this file as skeleton)")
    if units is not None:
        units = normalize_units(units, p, "units")

    if fmt == "c3d":
        cap = read_c3d(p, rate_hz=rate_hz, units=units, min_duration_s=min_duration_s)
    elif fmt == "bvh":
        cap = read_bvh(p, rate_hz=rate_hz, units=units, min_duration_s=min_duration_s)
    elif fmt == "amc":
        cap = read_amc(p, skeleton=skeleton, rate_hz=rate_hz, units=units, min_duration_s=min_duration_s)
    else:
        cap = read_mat(p, rate_hz=rate_hz, units=units, min_duration_s=min_duration_s)
    if pre:
        cap.notes[:0] = pre
    return cap


# Readers last: they import the helpers above from this (partially initialised) package.
from .asf_amc import read_amc, read_asf  # noqa: E402
from .bvh import read_bvh  # noqa: E402
from .c3d import read_c3d, write_c3d  # noqa: E402
from .mat import read_mat  # noqa: E402
from .markers import MarkerMap, fill_gaps, list_presets, resolve_markers  # noqa: E402

__all__ = [
    "Capture",
    "CaptureError",
    "load_capture",
    "read_c3d",
    "write_c3d",
    "read_bvh",
    "read_amc",
    "read_asf",
    "read_mat",
    "MarkerMap",
    "resolve_markers",
    "fill_gaps",
    "list_presets",
    "sniff_format",
]
