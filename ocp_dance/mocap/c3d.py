"""C3D marker files through ezc3d."""

from __future__ import annotations

from pathlib import Path

import numpy as np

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
