"""MoCap Toolbox (University of Jyväskylä) MATLAB structs: ``data`` / ``markerName`` / ``freq``.

A Toolbox mocap struct holds ``data`` (N, 3M) with columns x1 y1 z1 x2 ... in ``markerName``
order, ``freq`` [Hz] and usually ``nFrames``. The Toolbox works in millimetres and stores no
unit, so mm is assumed and checked against the body's size.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import CaptureError
from .capture import Capture


def _is_mocap_struct(v) -> bool:
    names = getattr(v, "_fieldnames", None)
    return bool(names) and {"data", "markerName", "freq"} <= set(names)


def read_mat(
    path: str | Path,
    *,
    rate_hz: float | None = None,
    units: str | None = None,
    min_duration_s: float = 1.0,
) -> Capture:
    """Read the one MoCap Toolbox struct of a MATLAB v5 ``.mat`` file into a :class:`Capture`.

    Args:
        path: the ``.mat`` file.
        rate_hz: override of ``freq`` [Hz].
        units: the data's unit (default mm, the Toolbox's convention; when mm gives an
            implausible body size and another unit a plausible one, that unit is used and said).
        min_duration_s: shortest acceptable clip [s].
    Returns:
        Markers name -> (N, 3) [m], z up (detected from the data).
    Raises:
        CaptureError: unreadable file, no or several Toolbox structs, bad shapes.
    """
    from . import (UNIT_SCALE, detect_up_axis, finalize_capture, guess_units, normalize_units,
                   resolve_rate, vertical_span, z_up_matrix)

    src = str(path)
    try:
        import scipy.io

        m = scipy.io.loadmat(src, squeeze_me=True, struct_as_record=False)
    except Exception as e:  # scipy raises ValueError, TypeError, MatReadError... on bad files
        msg = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise CaptureError(src, "", f"cannot read it as a MATLAB .mat file ({type(e).__name__}: {msg})") from None
    variables = {k: v for k, v in m.items() if not k.startswith("__")}
    structs = {k: v for k, v in variables.items() if _is_mocap_struct(v)}
    if not structs:
        raise CaptureError(src, "variables", f"no MoCap Toolbox struct (fields data, markerName, freq); "
                                             f"the file holds: {', '.join(variables) or 'nothing'}")
    if len(structs) > 1:
        raise CaptureError(src, "variables", f"several MoCap Toolbox structs ({', '.join(structs)}); expected exactly one")
    var, s = next(iter(structs.items()))
    notes = [f"MoCap Toolbox struct {var!r}"]
    names = s.markerName
    names = [str(names)] if isinstance(names, str) else [str(x) for x in np.atleast_1d(names)]
    data = np.asarray(s.data, dtype=float)
    if data.ndim == 1:
        data = data[None, :]
    n_m = len(names)
    if data.ndim != 2 or data.shape[1] != 3 * n_m:
        raise CaptureError(src, f"{var}.data", f"expected (frames, 3 x {n_m} markers) = (N, {3 * n_m}), got shape {data.shape}")
    n_frames = getattr(s, "nFrames", None)
    if n_frames is not None and np.size(n_frames) == 1 and int(n_frames) != data.shape[0]:
        notes.append(f"{var}.nFrames says {int(n_frames)} but data has {data.shape[0]} rows; used the data")
    raw = {name: data[:, 3 * j: 3 * j + 3].copy() for j, name in enumerate(names)}
    n_nan = int((~np.isfinite(data)).sum())
    notes.append(f"missing samples: {n_nan // 3 if n_nan else 0} NaN marker samples" if n_nan else "missing samples: none (no NaN)")
    freq = float(np.atleast_1d(s.freq)[0]) if np.size(s.freq) else None
    r = resolve_rate(src, freq, rate_hz, f"{var}.freq", notes)

    if units is not None:
        u = normalize_units(units, src, "units")
        field, claim = "units", f"--units {u!r} was given"
        notes.append(f"units: {u} as given (--units)")
    else:
        axis, sign, _ = detect_up_axis(raw, "+Z")
        span_raw = vertical_span({k: v @ z_up_matrix(axis, sign).T for k, v in raw.items()})
        span_mm = span_raw * UNIT_SCALE["mm"]
        u, field = "mm", "units"
        claim = "the MoCap Toolbox convention mm was assumed"
        if 0.3 <= span_mm <= 3.0:
            notes.append(f"units: mm (the MoCap Toolbox convention; the .mat stores none), confirmed by the "
                         f"body size: the markers span {span_mm:.2f} m vertically")
        else:
            g = guess_units(span_raw)
            if g is not None:
                u = g
                notes.append(f"units: {g}: the .mat stores no unit and mm (the Toolbox convention) would make the "
                             f"markers span {span_mm:.3g} m vertically; in {g} they span {span_raw * UNIT_SCALE[g]:.2f} m")
    return finalize_capture(
        src, raw, r, kind="markers", scale=UNIT_SCALE[u], units_label=u, units_field=field,
        units_claim=claim, notes=notes, up_default="+Z", min_duration_s=min_duration_s,
    )
