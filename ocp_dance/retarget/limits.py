"""Joint-limit adaptation of retargeted joint trajectories (Nakaoka et al. 2007, §6.3).

Two one-dimensional filters on a sampled joint trajectory ``x`` (N,) [rad] at a uniform step
``dt`` [s]:

* :func:`limit_range` -- the paper's *partial scaling*: only the temporal blocks where the value
  is over a limit are changed; each block's excursion is scaled about a local reference so
  its extreme just reaches the limit.
* :func:`limit_velocity` -- velocity limiting that keeps the timing of the global oscillations
  (the paper uses Pollard et al. 2002, "Adapting human motion for the control of a humanoid
  robot", ICRA). The variant implemented here is documented in the function: over-speed
  half-oscillations about a low-pass mean are scaled down in amplitude, which keeps every
  crossing of the mean exactly where it was; a final velocity-saturating pass guarantees the
  bound.

Both return new arrays; the input is never modified.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d
from ..util import true_runs

#: Default reference band of :func:`limit_range`, as a fraction of the (margin-reduced) range.
BAND_FRACTION = 0.1


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[start, stop)`` index runs where the boolean ``mask`` (N,) is True."""
    return true_runs(mask)


def limit_range(x: np.ndarray, lo: float, hi: float, margin: float = 0.0,
                band: float | None = None) -> np.ndarray:
    """Bring a trajectory inside ``[lo + margin, hi - margin]`` by partial (block-wise) scaling.

    Let ``hi' = hi - margin`` and the reference level ``r = hi' - band``. A *block* is a maximal
    run of consecutive samples with ``x > r`` that contains at least one sample over ``hi'``.
    In each block the excursion above ``r`` is scaled by one factor
    ``s = (hi' - r) / (max(x_block) - r)`` < 1::

        y = r + s * (x - r)

    so the block's extreme lands exactly on ``hi'``, the block keeps its shape and timing, and
    it still meets ``r`` where the original did (continuous at the block edges: the samples
    just outside are <= r and untouched). Lower violations are mirrored (``r = lo' + band``).
    Every sample outside a block -- in particular every run above ``r`` that never crosses
    the limit -- is returned unchanged (bit for bit). The scaling never increases a step
    ``|y[k+1] - y[k]|``, so it cannot create velocity violations.

    Args:
        x: (N,) trajectory [rad].
        lo, hi: [rad] joint limits (lo < hi).
        margin: [rad] kept from each limit (>= 0, less than half the range).
        band: [rad] depth of the reference level below (above) the limit; default
            ``BAND_FRACTION`` of the reduced range; capped at 0.49 of it so upper and lower
            blocks never overlap.
    Returns:
        (N,) limited trajectory with ``lo + margin <= y <= hi - margin``.
    Raises:
        ValueError: ``lo + margin > hi - margin``.
    """
    x = np.asarray(x, dtype=float)
    lo_e, hi_e = float(lo) + margin, float(hi) - margin
    if lo_e > hi_e:
        raise ValueError(f"empty range: [{lo} + {margin}, {hi} - {margin}]")
    span = hi_e - lo_e
    band = BAND_FRACTION * span if band is None else float(band)
    band = min(max(band, 0.0), 0.49 * span)
    y = x.copy()
    if band <= 0.0:
        return np.clip(y, lo_e, hi_e)
    for sign, lim in ((1.0, hi_e), (-1.0, lo_e)):
        z = sign * x  # upper problem on z: z <= sign * lim
        zl = sign * lim
        if not np.any(z > zl):
            continue
        r = zl - band
        for a, b in _runs(z > r):
            seg = z[a:b]
            peak = seg.max()
            if peak <= zl:
                continue
            s = (zl - r) / (peak - r)
            y[a:b] = sign * (r + s * (seg - r))
    return np.clip(y, lo_e, hi_e)


def _saturate(y: np.ndarray, step: float) -> np.ndarray:
    """Forward pass ``y[k] = y[k-1] + clip(y[k] - y[k-1], -step, step)`` (exact speed bound)."""
    out = y.copy()
    for k in range(1, len(out)):
        d = out[k] - out[k - 1]
        if d > step:
            out[k] = out[k - 1] + step
        elif d < -step:
            out[k] = out[k - 1] - step
    return out


def limit_velocity(x: np.ndarray, dt: float, vmax: float, lo: float | None = None, hi: float | None = None,
                   margin: float = 0.0, mean_window_s: float = 0.25, max_iter: int = 30) -> np.ndarray:
    """Cap ``|dx/dt|`` at ``vmax`` while keeping the timing of the oscillations.

    Variant of Pollard et al. (2002) implemented here (local amplitude scaling about a mean):

    1. ``m`` = low-pass mean of ``x`` (Gaussian, sigma ``mean_window_s``): the slow, global
       part of the motion; ``d = x - m`` its oscillation.
    2. ``d`` is cut into *half-oscillations* at its sign changes. Each one is scaled about the
       mean, ``y = m + s_g * d``, by the largest ``s_g`` in [0, 1] for which every finite-
       difference step inside it satisfies ``|dy| <= vmax * dt`` (closed form per step).
       Steps that straddle two half-oscillations are fixed by shrinking both factors,
       iterated up to ``max_iter`` times. Since ``y - m = s_g * d``, every crossing of the
       mean stays at exactly the same sample: the oscillation timing is untouched, only the
       amplitude of the too-fast swings shrinks; slow half-oscillations keep ``s_g = 1``.
    3. With limits, :func:`limit_range` is applied before and after (it never increases a
       step), and a final velocity-saturating forward pass makes the bound exact where the
       mean itself is too fast (that pass keeps the range: it moves each sample towards an
       in-range target from an in-range predecessor).

    A trajectory already within ``vmax`` (and the range) is returned unchanged. Within about
    ``2 * mean_window_s`` of the ends the mean is biased (edge of the Gaussian), so crossings
    of zero there can move by a few samples; inside they stay within one sample.

    Args:
        x: (N,) trajectory [rad], uniform step ``dt``.
        dt: [s] sampling step.
        vmax: [rad/s] speed bound (> 0).
        lo, hi: [rad] optional position limits (both or neither); ``margin`` [rad] as in
            :func:`limit_range`.
        mean_window_s: [s] standard deviation of the Gaussian mean.
        max_iter: iterations of the straddling-step correction.
    Returns:
        (N,) trajectory with ``|diff(y)| / dt <= vmax`` (and within the range when given).
    """
    x = np.asarray(x, dtype=float)
    if vmax <= 0 or dt <= 0:
        raise ValueError(f"vmax and dt must be > 0, got vmax={vmax}, dt={dt}")
    ranged = lo is not None and hi is not None
    y0 = limit_range(x, lo, hi, margin) if ranged else x.copy()
    if len(y0) < 2:
        return y0
    step = vmax * dt
    tol = step * (1 + 1e-12)
    if np.all(np.abs(np.diff(y0)) <= tol):
        return y0
    m = gaussian_filter1d(y0, sigma=max(mean_window_s / dt, 1e-6), mode="nearest")
    d = y0 - m
    sg = np.sign(d)
    new = np.ones(len(d), dtype=bool)
    new[1:] = (sg[1:] != sg[:-1]) | (sg[1:] == 0)
    seg = np.cumsum(new) - 1
    nseg = int(seg[-1]) + 1
    dm, dd = np.diff(m), np.diff(d)
    inside = seg[1:] == seg[:-1]
    # closed form per step inside a half-oscillation: |dm + s dd| <= step
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(np.abs(dd) > 0, (step - np.sign(dd) * dm) / np.abs(dd), np.inf)
    up = np.clip(up, 0.0, 1.0)
    s = np.ones(nseg)
    np.minimum.at(s, seg[:-1][inside], up[inside])
    y = m + s[seg] * d
    for _ in range(max_iter):
        dy = np.diff(y)
        bad = np.flatnonzero(np.abs(dy) > tol)
        if len(bad) == 0:
            break
        f = step / np.abs(dy[bad])
        np.minimum.at(s, seg[bad], s[seg[bad]] * f)
        np.minimum.at(s, seg[bad + 1], s[seg[bad + 1]] * f)
        y = m + s[seg] * d
    if ranged:
        y = limit_range(y, lo, hi, margin)
    y = _saturate(y, step)
    if ranged:
        y = np.clip(y, lo + margin, hi - margin)
    return y


__all__ = ["BAND_FRACTION", "limit_range", "limit_velocity"]
