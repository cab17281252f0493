"""C3D marker files through ezc3d: :func:`read_c3d` and :func:`write_c3d`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import CaptureError
from .capture import Capture


def write_c3d(capture: Capture, path: str | Path, units: str = "mm") -> None:
    """Write ``capture``'s points to a C3D file (z up, ``POINT:UNITS`` = ``units``).

    Missing samples (NaN) are written as NaN with a residual of -1, as C3D marks them.
    """
    import ezc3d

    scale = {"mm": 1000.0, "m": 1.0, "cm": 100.0}[units]
    names = capture.names
    n = capture.n_frames
    pts = np.ones((4, len(names), n))
    res = np.zeros((1, len(names), n))
    for j, name in enumerate(names):
        p = capture.points[name]
        pts[:3, j, :] = (p * scale).T
        missing = ~np.isfinite(p).all(axis=1)
        pts[:3, j, missing] = np.nan
        res[0, j, missing] = -1.0
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [float(capture.rate_hz)]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(names)
    c["data"]["points"] = pts
    c["data"]["meta_points"] = {"residuals": res}
    c.add_parameter("POINT", "UNITS", units)
    c.write(str(path))


def _param(c, group: str, name: str):
    """``c['parameters'][group][name]['value']`` or None."""
    try:
        return c["parameters"][group][name]["value"]
    except (KeyError, TypeError):
        return None


def _labels(c, n_points: int) -> list[str]:
    """POINT:LABELS (+ LABELS2, LABELS3... for files with more than 255 points)."""
    labels: list[str] = list(_param(c, "POINT", "LABELS") or [])
    k = 2
    while len(labels) < n_points and _param(c, "POINT", f"LABELS{k}") is not None:
        labels += list(_param(c, "POINT", f"LABELS{k}"))
        k += 1
    labels = [str(x).strip().strip("\x00") for x in labels[:n_points]]
    labels += [f"P{j + 1}" for j in range(len(labels), n_points)]
    return labels


def _strip_prefixes(labels: list[str], notes: list[str]) -> list[str]:
    """Drop subject prefixes such as ``male:`` (kept when stripping would merge two labels)."""
    stripped = [lab.rsplit(":", 1)[-1].strip() or lab for lab in labels]
    prefixes = sorted({lab.rsplit(":", 1)[0] + ":" for lab in labels if ":" in lab})
    if prefixes and len(set(stripped)) == len(stripped):
        notes.append(f"labels: stripped the subject prefix {', '.join(repr(p) for p in prefixes)}")
        labels = stripped
    elif prefixes:
        notes.append("labels: kept the subject prefixes (stripping them would merge labels)")
    out, seen = [], {}
    for lab in labels or []:
        if lab in seen:
            seen[lab] += 1
            lab = f"{lab}_{seen[lab]}"
        else:
            seen[lab] = 1
        out.append(lab)
    return out


def _header_frame_count(path: str) -> int | None:
    """Frames announced by the raw C3D header (last - first + 1), read before ezc3d.

    ezc3d silently rewrites the header and ``POINT:FRAMES`` to the frames it could read, so a
    truncated file is only detectable from the bytes on disk.
    """
    import struct

    with open(path, "rb") as f:
        head = f.read(512)
        if len(head) < 12 or head[1] != 0x50:
            return None
        f.seek(max(head[0] - 1, 0) * 512)
        par = f.read(4)
    endian = ">" if len(par) == 4 and par[3] == 86 else "<"
    first, last = struct.unpack(endian + "HH", head[6:10])
    return last - first + 1 if last >= first else None


def read_c3d(
    path: str | Path,
    *,
    rate_hz: float | None = None,
    units: str | None = None,
    min_duration_s: float = 1.0,
) -> Capture:
    """Read a C3D file's 3-D points into a :class:`Capture` (kind ``"markers"``).

    Units come from ``POINT:UNITS`` (mm, cm or m; ``units`` overrides; mm when absent), the
    rate from ``POINT:RATE`` (``rate_hz`` overrides). A sample is missing (NaN) when its
    residual is negative or a coordinate is not finite. Label prefixes such as ``male:`` are
    stripped. The up axis is detected from the data (Vicon records z up) and converted to z up.

    Args:
        path: the ``.c3d`` file.
        rate_hz: rate override [Hz].
        units: unit override (``m``, ``cm``, ``mm``, ``in``).
        min_duration_s: shortest acceptable clip [s].
    Returns:
        Points name -> (N, 3) [m], z up, times from 0.
    Raises:
        CaptureError: unreadable/truncated file, implausible scale, too short, no points.
    """
    from . import finalize_capture, normalize_units, resolve_rate, UNIT_SCALE

    src = str(path)
    try:
        import ezc3d

        expected = _header_frame_count(src)
        c = ezc3d.c3d(src)
        pts = np.asarray(c["data"]["points"], dtype=float)
        meta = c["data"].get("meta_points") or {}
        res = np.asarray(meta["residuals"], dtype=float) if "residuals" in meta else None
        header = c["header"]["points"]
        if expected is None:
            expected = int(header["last_frame"]) - int(header["first_frame"]) + 1
    except CaptureError:
        raise
    except BaseException as e:  # ezc3d raises RuntimeError, OSError, ValueError... on bad files
        if isinstance(e, (KeyboardInterrupt, SystemExit)):
            raise
        msg = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise CaptureError(src, "", f"cannot read it as C3D ({type(e).__name__}: {msg}); "
                                    f"expected a complete C3D file (truncated or corrupt?)") from None
    notes: list[str] = []
    if pts.ndim != 3 or pts.shape[0] < 3:
        raise CaptureError(src, "POINT", f"expected a (4, points, frames) array, got shape {pts.shape}")
    n_points, n = pts.shape[1], pts.shape[2]
    if n_points == 0:
        raise CaptureError(src, "POINT:USED", "the file holds no 3-D points (0 markers)")
    if n < expected:
        raise CaptureError(src, "data", f"truncated: the header announces {expected} frames but the file holds {n}")
    if n == 0:
        raise CaptureError(src, "data", "the file holds 0 frames; expected a motion")

    labels = _strip_prefixes(_labels(c, n_points), notes)

    file_units = _param(c, "POINT", "UNITS")
    file_units = str(file_units[0]).strip() if file_units else ""
    if units is not None:
        u = normalize_units(units, src, "units")
        field, claim = "units", f"--units {u!r} was given"
        notes.append(f"units: {u} as given (--units)" + (f"; the file says {file_units!r} in POINT:UNITS" if file_units else ""))
    elif file_units:
        u = normalize_units(file_units, src, "POINT:UNITS")
        field, claim = "POINT:UNITS", f"says {file_units!r}"
        notes.append(f"units: {u} from POINT:UNITS")
    else:
        u = "mm"
        field, claim = "POINT:UNITS", "is absent and mm was assumed"
        notes.append("units: POINT:UNITS absent; assumed mm (the C3D convention)")

    rate = _param(c, "POINT", "RATE")
    file_rate = float(rate[0]) if rate is not None and len(rate) else float(header.get("frame_rate", 0) or 0) or None
    r = resolve_rate(src, file_rate, rate_hz, "POINT:RATE", notes)

    missing = ~np.isfinite(pts[:3]).all(axis=0)  # (M, N)
    if res is not None and res.shape[-2:] == (n_points, n):
        missing |= res[0] < 0
    n_missing = int(missing.sum())
    raw = {}
    for j, name in enumerate(labels):
        p = pts[:3, j, :].T.copy()
        p[missing[j]] = np.nan
        raw[name] = p
    notes.append(f"missing samples: {n_missing} of {n_points * n} (residual < 0 or NaN) set to NaN"
                 if n_missing else "missing samples: none")
    return finalize_capture(
        src, raw, r, kind="markers", scale=UNIT_SCALE[u], units_label=u, units_field=field,
        units_claim=claim, notes=notes, up_default="+Z", min_duration_s=min_duration_s,
    )
