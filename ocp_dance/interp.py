"""The paper's interpolation function f_n (Nakaoka et al. 2007, eq. 2).

``f_n<(t_1, y_1, v_1), ..., (t_n, y_n, v_n)>(t)`` passes n >= 2 points with the given times,
values and velocities; each segment between adjacent points is a cubic polynomial
(piecewise cubic Hermite). An omitted velocity is zero. Outside [t_1, t_n] the function
holds the end values. Shared by recognition (mid-point test, eq. 3) and generation
(eqs. 5-14).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np


class Fn:
    """Piecewise cubic Hermite through knots with prescribed velocities.

    Args:
        knots: sequence of ``(t, y)`` or ``(t, y, ydot)``; t strictly increasing [s]; y a
            scalar or vector; ydot of y's shape (zero when omitted).
    """

    def __init__(self, knots: Sequence[tuple]):
        if len(knots) < 2:
            raise ValueError("f_n needs at least two points")
        ts = np.array([float(k[0]) for k in knots])
        if np.any(np.diff(ts) <= 0):
            raise ValueError(f"f_n knot times must increase strictly, got {ts.tolist()}")
        ys = np.array([np.atleast_1d(np.asarray(k[1], dtype=float)) for k in knots])
        vs = np.array(
            [np.atleast_1d(np.asarray(k[2], dtype=float)) if len(k) > 2 and k[2] is not None else np.zeros(ys.shape[1]) for k in knots]
        )
        self.t, self.y, self.v = ts, ys, vs
        self._scalar = np.ndim(knots[0][1]) == 0

    def _segment(self, t: np.ndarray):
        tc = np.clip(t, self.t[0], self.t[-1])
        i = np.clip(np.searchsorted(self.t, tc, side="right") - 1, 0, len(self.t) - 2)
        h = self.t[i + 1] - self.t[i]
        s = (tc - self.t[i]) / h
        return i, h, s, (t >= self.t[0]) & (t <= self.t[-1])

    def __call__(self, t, derivative: int = 0) -> np.ndarray:
        """Value (derivative=0), velocity (1) or acceleration (2) at times ``t`` [s]."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        i, h, s, inside = self._segment(tt)
        y0, y1, v0, v1 = self.y[i], self.y[i + 1], self.v[i] * h[:, None], self.v[i + 1] * h[:, None]
        s = s[:, None]
        if derivative == 0:
            h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
            out = h00 * y0 + h10 * v0 + h01 * y1 + h11 * v1
        elif derivative == 1:
            d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
            out = (d00 * y0 + d10 * v0 + d01 * y1 + d11 * v1) / h[:, None]
            out = out * inside[:, None]
        elif derivative == 2:
            e00, e10, e01, e11 = 12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2
            out = (e00 * y0 + e10 * v0 + e01 * y1 + e11 * v1) / (h[:, None] ** 2)
            out = out * inside[:, None]
        else:
            raise ValueError("derivative must be 0, 1 or 2")
        if self._scalar:
            out = out[:, 0]
        return out if np.ndim(t) else out[0]


def fn(*knots: tuple) -> Fn:
    """``fn((t0, y0), (t1, y1, v1), ...)``: the paper's f_n as a callable."""
    return Fn(knots)
