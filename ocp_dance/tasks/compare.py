"""Score a recognized task sequence against a ground truth (synthetic dancer)."""

from __future__ import annotations


import numpy as np

from .model import TaskSequence
from ..util import wrap_angle


_wrap = wrap_angle


def compare_to_truth(rec: TaskSequence, truth: TaskSequence, match_tol_s: float = 0.2) -> dict:
    """Match STEPs (same foot, nearest t0 within ``match_tol_s``) and SQUATs (overlap).

    Returns a dict of figures: counts, the worst t0/tf error [s], landing position [m] and
    yaw [rad] errors, mid-point agreement (kicks found / spurious), squat d1 errors [m].
    """
    used: set[int] = set()
    pairs = []
    for k, ts in enumerate(truth.steps):
        best, bd = None, match_tol_s
        for i, rs in enumerate(rec.steps):
            if i in used or rs.foot != ts.foot:
                continue
            d = abs(rs.t0 - ts.t0)
            if d <= bd:
                best, bd = i, d
        if best is not None:
            used.add(best)
            pairs.append((ts, rec.steps[best]))
    t_err = [max(abs(r.t0 - t.t0), abs(r.tf - t.tf)) for t, r in pairs]
    p_err = [float(np.hypot(*(np.subtract(r.r_f, t.r_f)))) for t, r in pairs]
    y_err = [abs(_wrap(r.yaw_f - t.yaw_f)) for t, r in pairs]
    psi_err = [abs(_wrap(r.psi_f - t.psi_f)) for t, r in pairs]
    mid_found = sum(1 for t, r in pairs if t.mid is not None and r.mid is not None)
    mid_missed = sum(1 for t, r in pairs if t.mid is not None and r.mid is None)
    mid_spurious = sum(1 for t, r in pairs if t.mid is None and r.mid is not None) + sum(
        1 for i, r in enumerate(rec.steps) if i not in used and r.mid is not None
    )
    sq_pairs, sq_used = [], set()
    for tq in truth.squats:
        for i, rq in enumerate(rec.squats):
            if i not in sq_used and rq.t0 < tq.tf and tq.t0 < rq.tf:
                sq_used.add(i)
                sq_pairs.append((tq, rq))
                break
    d1_err = [abs(r.d1 - t.d1) for t, r in sq_pairs]
    mx = lambda v: float(max(v)) if v else 0.0  # noqa: E731
    return {
        "n_steps": len(rec.steps),
        "n_steps_truth": len(truth.steps),
        "n_steps_matched": len(pairs),
        "timing_err_max_s": mx(t_err),
        "timing_err_mean_s": float(np.mean(t_err)) if t_err else 0.0,
        "landing_err_max_m": mx(p_err),
        "landing_yaw_err_max_rad": mx(y_err),
        "psi_err_max_rad": mx(psi_err),
        "n_mid_truth": sum(1 for t in truth.steps if t.mid is not None),
        "n_mid_found": mid_found,
        "n_mid_missed": mid_missed,
        "n_mid_spurious": mid_spurious,
        "n_squats": len(rec.squats),
        "n_squats_truth": len(truth.squats),
        "n_squats_matched": len(sq_pairs),
        "squat_d1_err_max_m": mx(d1_err),
    }
