"""The comparison figures on synthetic inputs: ZMP against the support polygon, feet and waist
against the dancer; and the support-polygon extent they plot."""

from __future__ import annotations

import numpy as np

from ocp_dance.compare import zmp_bounds
from ocp_dance.viz import figures


def assert_picture(path, min_w=800, min_h=400):
    """A PNG of at least min_w x min_h pixels with drawn content (not one flat colour)."""
    import matplotlib.image as mpimg

    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[0] >= min_h and img.shape[1] >= min_w, img.shape
    rgb = img[..., :3].reshape(-1, 3)
    assert rgb.std() > 0.05
    assert len(np.unique((rgb * 255).astype(np.uint8), axis=0)) > 50  # lines, fills, text
    assert (rgb.min(axis=1) < 0.9).mean() > 0.02  # a few percent of the pixels are not white


def _walk(n=400, dt=0.01):
    t = np.arange(n) * dt
    x = 0.1 * t
    left = np.column_stack([x, np.full(n, 0.1), 0.05 * np.clip(np.sin(4 * t), 0, None)])
    right = np.column_stack([x, np.full(n, -0.1), 0.05 * np.clip(-np.sin(4 * t), 0, None)])
    waist = np.column_stack([x, 0.02 * np.sin(4 * t), np.full(n, 0.9)])
    return {"t": t, "left": left, "right": right, "waist": waist}


def test_zmp_bounds_are_the_hull_extent():
    """Each sample's bounds are the smallest and largest x and y of its hull; NaN without contact."""
    sq = np.array([[0.0, 0.0], [0.2, 0.0], [0.2, 0.1], [0.0, 0.1]])
    lo, hi = zmp_bounds([sq, np.zeros((0, 2)), sq + [1.0, -0.5]])
    np.testing.assert_allclose(lo[0], [0.0, 0.0])
    np.testing.assert_allclose(hi[0], [0.2, 0.1])
    assert np.all(np.isnan(lo[1])) and np.all(np.isnan(hi[1]))
    np.testing.assert_allclose(lo[2], [1.0, -0.5])
    np.testing.assert_allclose(hi[2], [1.2, -0.4])


def test_zmp_figure(tmp_path):
    """Two methods (one with MuJoCo series, one of which fell) and a failed one give one picture."""
    n = 500
    t = np.arange(n) * 0.01
    zmp = np.column_stack([0.02 * np.sin(t), 0.05 * np.sin(2 * t)])
    lo = np.column_stack([np.full(n, -0.1), np.full(n, -0.15)])
    hi = -lo
    lo[200:260] = np.nan  # flight: no support
    hi[200:260] = np.nan
    measured = {"open_loop": {"t": t[:300], "zmp": zmp[:300] + 0.01, "fall_t_s": 3.0},
                "stabilizer": {"t": t, "zmp": zmp - 0.005, "fall_t_s": None}}
    runs = {"baseline": {"t": t, "zmp": zmp, "lo": lo, "hi": hi, "zmp_ref": zmp * 0.9, "measured": measured},
            "ocp": {"t": t, "zmp": zmp * 1.1, "lo": lo, "hi": hi}}
    p = figures.zmp_figure(runs, tmp_path / "zmp.png", title="synthetic")
    assert_picture(p, min_w=1200)
    p = figures.zmp_figure({**runs, "ocp": {"error": "no motion (OCP failed)"}}, tmp_path / "zmp_failed.png")
    assert_picture(p, min_w=1200)


def test_trajectories_figure(tmp_path):
    """Robot paths against the dancer's, the task reference and landing targets give one picture;
    without the dancer and reference it still draws."""
    a, b = _walk(), _walk()
    b = {k: (v + 0.01 if k != "t" else v) for k, v in b.items()}
    targets = {"left": np.array([[0.1, 0.1], [0.3, 0.1]]), "right": np.zeros((0, 2))}
    p = figures.trajectories({"baseline": a, "ocp": b}, tmp_path / "traj.png", dancer=_walk(300, 0.013),
                             reference=a, targets=targets, title="synthetic")
    assert_picture(p, min_w=1400, min_h=700)
    p = figures.trajectories({"ocp": b}, tmp_path / "traj_one.png")
    assert_picture(p, min_w=1400, min_h=700)

