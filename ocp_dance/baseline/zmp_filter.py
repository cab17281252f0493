"""ZMP compensation filter of the baseline (paper §5.4; Nishiwaki et al. 2002 style).

Reproduces the scheme of the paper author's implementation (Choreonoid ``WaistBalancer``,
see ``shared/design/baseline_notes.md`` §1.1): only the horizontal (x, y) waist translation is
adjusted; per iteration the ZMP error of the current motion is turned into a waist
displacement by one tridiagonal solve over the whole motion, the displacement is added to the
accumulated waist translation, the motion is re-evaluated (leg IK + multibody ZMP) and the
solve is repeated.

Model and sign convention
-------------------------
Cart-table model per horizontal axis, linearised around the current motion. A waist
displacement ``dx`` (rigid shift of the upper body, so the CoM moves by ``dx``) changes the ZMP
by ::

    dp_i = dx_i - z_i / g_i * ddx_i,        g_i = g + z̈_i  (vertical-acceleration compensation)

with ``z_i`` the CoM height above the ZMP plane. The ZMP error is **err = desired - computed**;
the correction solves ``dp = err`` so that ``computed + dp = desired``. Central differences
``ddx_i = (dx_{i-1} - 2 dx_i + dx_{i+1}) / dt^2`` give the tridiagonal system ::

    a_i dx_{i-1} + b_i dx_i + a_i dx_{i+1} = err_i,
    a_i = -z_i / (g_i dt^2),   b_i = 1 + 2 z_i / (g_i dt^2)

(x and y independently, same coefficients), solved exactly with
:func:`scipy.linalg.solve_banded` (Choreonoid uses a Thomas loop whose second-to-last row is
never eliminated; this exact solve differs from it only near the final frame). As in
Choreonoid, ``g_i`` is clamped to at least ``g_min`` = 1.0 m/s^2 ("body is floating").

Boundary handling (``boundary``)
--------------------------------
* ``"zero"`` (default; Choreonoid ``KEEP_POSITIONS``): Dirichlet, the correction is zero
  *outside* the motion, ``dx_{-1} = dx_N = 0``. The end frames themselves are free; their rows
  are ``b_0 dx_0 + a_0 dx_1 = err_0`` and ``a_{N-1} dx_{N-2} + b_{N-1} dx_{N-1} = err_{N-1}``.
  With a zero end error the end correction is small but not exactly zero.
* ``"zero-velocity"`` (Choreonoid's alternative): Neumann, ``dx_{-1} = dx_0`` and
  ``dx_N = dx_{N-1}``, i.e. ``b += a`` in the first and last rows.
* ``"pinned"`` (not in Choreonoid): the end frames are held, ``dx_0 = dx_{N-1} = 0`` exactly
  (identity rows); the end errors are not corrected.

Choreonoid's boundary smoother (quintic blend-in over 0.5 s), boundary CoM adjustment and the
1 s static pre/post holds are not part of this module; callers add the holds to the motion.

Divergence guard (our addition; Choreonoid only clamps the shift, silently)
--------------------------------------------------------------------------
The correction assumes the waist displacement moves the whole upper body rigidly, i.e. the
legs follow it. When a correction asks for a waist position the legs cannot reach at the
task's waist height (a long stride with the desired ZMP held under the support sole during a
long single support makes the CoM travel far beyond the foot), the knee runs into its
straight stop: near the stretch the knee angle goes like the square root of the hip-ankle
distance, so millimetres of waist motion move it by tenths of a radian within a few frames,
and the finite-difference multibody ZMP of those frames takes values of metres (or is
undefined, f_z <= 0). The linear model says nothing about such frames, the next corrections
(millimetres) only shift where the spikes fall, and the error max fluctuates at metres for
every further iteration (measured on the CMU 05_01 walk: 1.27 m for the input, then 2.5, 4.8,
5.8, 1.4, 1.7, 1.2, 29 m, while the waist moved by 13 mm and 7 mm). Before, the loop ran
all ``max_iter`` corrections anyway and handed the last iterate on without saying anything.
Now an evaluation *diverges* when its error max is non-finite (or every sample's ZMP is
undefined), or when it exceeds both ``diverge_factor`` times the smallest error max seen so
far in this call and ``diverge_min`` [m] (converging runs shrink the max by ten times or more
per iteration; the guard never fires on residuals below ``diverge_min``); a non-finite
correction also counts. The loop then stops at once. The waist returned is still that of
the last evaluation (not the best): its motion shows what made the filter diverge (in
practice a leg stretched past its reach), which is what the fault checks and the skill
refinement (§5.7, rule (b)) must see; ``status`` names the best iterate.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from scipy.linalg import solve_banded

__all__ = ["DIVERGE_FACTOR", "DIVERGE_MIN", "waist_correction", "compensate", "second_difference"]

G_MIN = 1.0  # m/s^2, Choreonoid's floating-body clamp of g + z̈
DIVERGE_FACTOR = 1.5  # an error max above this times the best so far (and DIVERGE_MIN) diverged
DIVERGE_MIN = 0.05  # [m] the guard ignores error maxima below this


def second_difference(x: np.ndarray, dt: float) -> np.ndarray:
    """Central second difference along axis 0; end values copied from their neighbours."""
    x = np.asarray(x, dtype=float)
    out = np.zeros_like(x)
    if x.shape[0] >= 3:
        out[1:-1] = (x[:-2] - 2.0 * x[1:-1] + x[2:]) / dt**2
        out[0] = out[1]
        out[-1] = out[-2]
    return out


def waist_correction(zmp_err: np.ndarray, com_z: np.ndarray, com_zdd: np.ndarray | None,
                     dt: float, g: float = 9.81, boundary: str = "zero",
                     g_min: float = G_MIN) -> np.ndarray:
    """Horizontal waist displacement ``dx`` (N, 2) cancelling ``zmp_err`` (N, 2).

    ``zmp_err`` = desired - computed ZMP; ``com_z`` (N,) CoM height above the ZMP plane;
    ``com_zdd`` (N,) CoM vertical acceleration, or ``None`` for plain ``g`` (no
    vertical-acceleration compensation). See the module docstring for the system and the
    ``boundary`` options ("zero", "zero-velocity", "pinned").
    """
    err = np.asarray(zmp_err, dtype=float)
    if err.ndim == 1:
        err = err[:, None]
    n = err.shape[0]
    z = np.broadcast_to(np.asarray(com_z, dtype=float), (n,))
    geff = np.full(n, float(g)) if com_zdd is None else g + np.broadcast_to(
        np.asarray(com_zdd, dtype=float), (n,))
    geff = np.maximum(geff, g_min)
    if n == 0:
        return np.zeros_like(err)
    k = z / (geff * dt**2)
    a = -k
    b = 1.0 + 2.0 * k
    rhs = err.copy()
    ab = np.zeros((3, n))  # rows: super-diagonal, diagonal, sub-diagonal
    ab[1] = b
    ab[0, 1:] = a[:-1]   # row i, column i+1 -> a_i
    ab[2, :-1] = a[1:]   # row i, column i-1 -> a_i
    if boundary == "zero":
        pass
    elif boundary == "zero-velocity":
        ab[1, 0] += a[0]
        ab[1, -1] += a[-1]
    elif boundary == "pinned":
        for i in (0, n - 1):
            ab[1, i] = 1.0
            if i + 1 < n:
                ab[0, i + 1] = 0.0   # row i super-diagonal
            if i - 1 >= 0:
                ab[2, i - 1] = 0.0   # row i sub-diagonal
            rhs[i] = 0.0
    else:
        raise ValueError(f"unknown boundary {boundary!r}")
    if n == 1:
        dx = rhs / ab[1, 0]
    else:
        dx = solve_banded((1, 1), ab, rhs)
    if boundary == "pinned":
        dx[0] = 0.0
        dx[-1] = 0.0  # exact zeros (the banded solve leaves ~1e-17 round-off)
    return dx


def compensate(zmp_desired: np.ndarray,
               compute_zmp: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
               waist_xy0: np.ndarray, dt: float, max_iter: int = 10, tol: float = 1e-3,
               *, g: float = 9.81, boundary: str = "zero", vertical_compensation: bool = True,
               margin: int = 0, max_shift: float | None = 1.0,
               diverge_factor: float | None = DIVERGE_FACTOR, diverge_min: float = DIVERGE_MIN,
               status: dict | None = None,
               ) -> tuple[np.ndarray, list[tuple[int, float, float]]]:
    """Iterate ZMP evaluation and :func:`waist_correction` on the horizontal waist trajectory.

    ``compute_zmp(waist_xy)`` returns ``(zmp (N, 2), com (N, 3))`` of the motion with that
    horizontal waist trajectory (in the real system: re-solve leg IK, then
    :func:`ocp_dance.zmp.multibody_zmp`). Each iteration: evaluate, record, stop if the max
    error is below ``tol`` or the evaluation diverged (see the module docstring); otherwise
    solve with the per-frame CoM height ``com[:, 2]`` and (if ``vertical_compensation``) z̈
    from its central second difference, and add the correction to the waist. At most
    ``max_iter`` corrections are applied; the final trajectory is always evaluated, so
    ``history`` has one entry per evaluation: ``(iteration, max |err| [m], rms [m])`` with
    iteration 0 the input motion and |err| the Euclidean norm of the (x, y) error; samples
    whose ZMP is undefined (NaN: no positive vertical contact force) are left out of both
    figures and get no correction. ``margin`` frames at each end are excluded from the error
    figures and the stop tests (not from the solve). ``max_shift`` (m, Choreonoid: 1.0) clamps
    the norm of the accumulated translation relative to ``waist_xy0`` per frame; ``None``
    disables it. ``diverge_factor`` (dimensionless; ``None`` or <= 0 disables the guard) and
    ``diverge_min`` [m] define divergence.

    ``status``, if given, is filled with ``converged`` (last error max below ``tol``),
    ``diverged``, ``reason`` (one line, or None), ``iterations`` (corrections applied),
    ``best_iteration`` / ``best_max_m`` (smallest error max of the evaluations) and
    ``undefined_samples`` (samples of the last evaluation with an undefined ZMP).
    """
    desired = np.asarray(zmp_desired, dtype=float)
    waist0 = np.asarray(waist_xy0, dtype=float)
    waist = waist0.copy()
    n = waist.shape[0]
    sl = slice(margin, n - margin if margin > 0 else n)
    guard = diverge_factor is not None and diverge_factor > 0
    history: list[tuple[int, float, float]] = []
    best_it, best = 0, math.inf
    diverged, reason, undefined = False, None, 0
    for it in range(max_iter + 1):
        zmp, com = compute_zmp(waist)
        err = desired - np.asarray(zmp, dtype=float)
        en = np.linalg.norm(err[sl], axis=1)
        undef = np.isnan(en)
        undefined = int(undef.sum())
        en = en[~undef]  # samples whose ZMP is undefined (no contact force) are skipped
        err = np.nan_to_num(err, nan=0.0, posinf=0.0, neginf=0.0)
        if en.size:
            emax, erms = float(en.max()), float(np.sqrt(np.mean(en**2)))
        elif undefined:
            emax = erms = math.nan  # no sample with a defined ZMP: nothing was balanced
        else:
            emax = erms = 0.0
        history.append((it, emax, erms))
        if not math.isfinite(emax):
            diverged = True
            reason = (f"ZMP undefined at every sample of iteration {it}" if math.isnan(emax)
                      else f"non-finite ZMP error at iteration {it}")
            break
        if guard and it > 0 and emax > diverge_min and emax > diverge_factor * best:
            diverged = True
            reason = (f"ZMP error max grew to {emax:.3g} m at iteration {it} "
                      f"(> {diverge_factor:g} x the best {best:.3g} m, iteration {best_it})")
            break
        if emax < best:
            best_it, best = it, emax
        if emax < tol or it == max_iter:
            break
        cz = np.asarray(com, dtype=float)[:, 2]
        czdd = second_difference(cz, dt) if vertical_compensation else None
        dx = waist_correction(err, cz, czdd, dt, g=g, boundary=boundary)
        if not np.all(np.isfinite(dx)):
            diverged = True
            reason = f"non-finite waist correction after iteration {it}"
            break
        waist = waist + dx
        if max_shift is not None:
            shift = waist - waist0
            norm = np.linalg.norm(shift, axis=1)
            over = norm > max_shift
            if np.any(over):
                waist[over] = waist0[over] + shift[over] * (max_shift / norm[over])[:, None]
    if status is not None:
        status.update({"converged": bool(history[-1][1] < tol), "diverged": diverged, "reason": reason,
                       "iterations": len(history) - 1, "best_iteration": best_it,
                       "best_max_m": best if math.isfinite(best) else None, "undefined_samples": undefined})
    return waist, history
