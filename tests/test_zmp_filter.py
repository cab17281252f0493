"""ZMP compensation filter (baseline §5.4) on a pure cart-table model."""

import numpy as np
import pytest

from ocp_dance.baseline.zmp_filter import compensate, second_difference, waist_correction

G = 9.81
DT = 0.01
MARGIN = 20  # interior = all but 0.2 s at each end


def smoothstep(s):
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def time_grid(duration=4.0):
    return np.arange(int(round(duration / DT)) + 1) * DT


def step_zmp(t):
    """Smooth step of the desired ZMP from the left foot (y=+0.1) to the right (y=-0.1)."""
    zmp = np.zeros((t.size, 2))
    zmp[:, 0] = 0.02 * smoothstep((t - 1.5) / 1.0)
    zmp[:, 1] = 0.1 - 0.2 * smoothstep((t - 1.5) / 1.0)
    return zmp


def sine_zmp(t):
    """Sinusoidal sway between the feet, faded in/out so the ends are static."""
    env = smoothstep(t / 0.8) * smoothstep((t[-1] - t) / 0.8)
    zmp = np.zeros((t.size, 2))
    zmp[:, 0] = 0.01 * env * np.sin(2 * np.pi * 0.5 * t)
    zmp[:, 1] = 0.08 * env * np.sin(2 * np.pi * 1.0 * t)
    return zmp


def cart_table(z, zdd=None):
    """compute_zmp callback: p = x - z / (g + z̈) * ẍ (central differences), CoM = waist."""
    z = np.asarray(z, dtype=float)
    geff = G + (np.zeros_like(z) if zdd is None else zdd)

    def compute(waist_xy):
        xdd = np.zeros_like(waist_xy)
        xdd[1:-1] = (waist_xy[:-2] - 2 * waist_xy[1:-1] + waist_xy[2:]) / DT**2
        # ends: zero-velocity ghost frames (x_{-1} = x_0)
        xdd[0] = (waist_xy[1] - waist_xy[0]) / DT**2
        xdd[-1] = (waist_xy[-2] - waist_xy[-1]) / DT**2
        zmp = waist_xy - (z / geff)[:, None] * xdd
        com = np.column_stack([waist_xy, z])
        return zmp, com

    return compute


def interior_err(compute, waist, desired):
    zmp, _ = compute(waist)
    return np.abs(desired - zmp)[MARGIN:-MARGIN].max()


@pytest.mark.parametrize("make_desired", [step_zmp, sine_zmp])
def test_compensate_converges_constant_height(make_desired):
    t = time_grid()
    desired = make_desired(t)
    compute = cart_table(np.full(t.size, 0.8))
    waist, hist = compensate(desired, compute, desired.copy(), DT, max_iter=10, tol=1e-3,
                             margin=MARGIN)
    assert hist[0][1] > 5e-3  # the naive waist = desired ZMP is far off
    assert hist[-1][1] < 1e-3
    assert len(hist) <= 4  # a few iterations
    assert interior_err(compute, waist, desired) < 1e-3
    maxes = [h[1] for h in hist]
    assert all(b < a for a, b in zip(maxes, maxes[1:]))


def test_error_history_monotonic_to_tight_tolerance():
    t = time_grid()
    desired = step_zmp(t)
    compute = cart_table(np.full(t.size, 0.8))
    _, hist = compensate(desired, compute, desired.copy(), DT, max_iter=6, tol=1e-12)
    maxes = [h[1] for h in hist]
    rms = [h[2] for h in hist]
    assert [h[0] for h in hist] == list(range(len(hist)))
    assert all(b < a for a, b in zip(maxes, maxes[1:]))
    assert all(b < a for a, b in zip(rms, rms[1:]))


def test_one_iteration_on_linear_model_nearly_exact():
    t = time_grid()
    desired = step_zmp(t)
    compute = cart_table(np.full(t.size, 0.8))
    _, hist = compensate(desired, compute, desired.copy(), DT, max_iter=1, tol=0.0,
                         margin=MARGIN)
    assert hist[0][1] > 1e-2
    assert hist[1][1] < 1e-4
    # with the boundary matching the model's ghost frames the single solve is exact everywhere
    _, hist = compensate(desired, compute, desired.copy(), DT, max_iter=1, tol=0.0,
                         boundary="zero-velocity")
    assert hist[1][1] < 1e-10


def squat():
    t = time_grid()
    z = 0.75 + 0.08 * np.cos(2 * np.pi * 1.0 * t)
    zdd = -0.08 * (2 * np.pi) ** 2 * np.cos(2 * np.pi * 1.0 * t)
    return t, z, zdd


def test_per_frame_height_and_vertical_acceleration_used():
    t, z, zdd = squat()
    desired = step_zmp(t)
    compute = cart_table(z, zdd)
    _, hist_pf = compensate(desired, compute, desired.copy(), DT, max_iter=1, tol=0.0,
                            margin=MARGIN)
    # constant-height solver (mean z, plain g) applied the same way
    waist0 = desired.copy()
    zmp0, _ = compute(waist0)
    waist_c = waist0 + waist_correction(desired - zmp0, np.full(t.size, z.mean()), None, DT)
    err_c = interior_err(compute, waist_c, desired)
    assert hist_pf[1][1] < 2e-4  # per-frame: one solve nearly exact (z̈ from 2nd differences)
    assert err_c > 5e-3          # constant z: fails
    # ignoring z̈ only (per-frame z) also leaves a clear error
    _, hist_nz = compensate(desired, compute, desired.copy(), DT, max_iter=1, tol=0.0,
                            margin=MARGIN, vertical_compensation=False)
    assert hist_nz[1][1] > 1e-3
    # full iteration converges in a few steps
    _, hist = compensate(desired, compute, desired.copy(), DT, max_iter=10, tol=1e-3,
                         margin=MARGIN)
    assert hist[-1][1] < 1e-3 and len(hist) <= 3


def test_boundary_values_as_documented():
    t = time_grid(1.0)
    n = t.size
    rng = np.random.default_rng(0)
    err = rng.normal(scale=0.01, size=(n, 2))
    z = 0.7 + 0.05 * rng.random(n)
    zdd = rng.normal(scale=0.5, size=n)
    g = G + zdd
    k = z / (g * DT**2)
    a, b = -k, 1 + 2 * k

    def residual(dx, ghost_lo, ghost_hi):
        ext = np.vstack([ghost_lo, dx, ghost_hi])
        return a[:, None] * ext[:-2] + b[:, None] * ext[1:-1] + a[:, None] * ext[2:] - err

    dx = waist_correction(err, z, zdd, DT, boundary="zero")
    assert np.abs(residual(dx, np.zeros(2), np.zeros(2))).max() < 1e-12   # dx_{-1} = dx_N = 0
    dx = waist_correction(err, z, zdd, DT, boundary="zero-velocity")
    assert np.abs(residual(dx, dx[0], dx[-1])).max() < 1e-12              # dx_{-1}=dx_0 ...
    dx = waist_correction(err, z, zdd, DT, boundary="pinned")
    assert np.all(dx[0] == 0) and np.all(dx[-1] == 0)
    assert np.abs(residual(dx, np.zeros(2), np.zeros(2))[1:-1]).max() < 1e-12
    with pytest.raises(ValueError):
        waist_correction(err, z, zdd, DT, boundary="bogus")


def test_zero_error_static_ends_and_sign():
    n = 401  # 2 s at each side of the centre >> sqrt(z/g) = 0.29 s decay length
    z = np.full(n, 0.8)
    assert np.all(waist_correction(np.zeros((n, 2)), z, None, DT) == 0)
    # a constant error is corrected by (almost) the same constant shift in the interior,
    # with the sign of err = desired - computed; "zero" lets it fall towards the ghost zeros
    err = np.tile([0.01, -0.02], (n, 1))
    dx = waist_correction(err, z, None, DT, boundary="zero")
    np.testing.assert_allclose(dx[n // 2], err[0], rtol=5e-3)  # exp(-2 s / 0.29 s)
    assert 0 < dx[0, 0] < 0.01 and -0.02 < dx[0, 1] < 0
    dx = waist_correction(err, z, None, DT, boundary="zero-velocity")
    np.testing.assert_allclose(dx, err, atol=1e-12)


def test_floating_clamp_keeps_solution_finite():
    n = 50
    dx = waist_correction(np.full((n, 2), 0.01), np.full(n, 0.8), np.full(n, -20.0), DT)
    assert np.all(np.isfinite(dx))
    ref = waist_correction(np.full((n, 2), 0.01), np.full(n, 0.8), None, DT, g=1.0)
    np.testing.assert_allclose(dx, ref)


def test_second_difference():
    t = time_grid(1.0)
    x = t**2
    np.testing.assert_allclose(second_difference(x, DT), 2.0, atol=1e-9)
