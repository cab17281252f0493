"""Static figures: the task timeline (paper Fig. 11) and threshold sweeps (paper Fig. 9)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


COLORS = {"left": "#1f77b4", "right": "#d62728", "STAND": "#7f7f7f", "SQUAT": "#2ca02c"}


def timeline(rec, path: str | Path, title: str | None = None, truth=None, span: tuple[float, float] | None = None) -> Path:
    """Task timeline like the paper's Fig. 11, over the foot and waist signals.

    Top: one lane per task kind (L-STEP, R-STEP, STAND, SQUAT; mid-points as diamonds;
    ``truth`` drawn as thin outlines when given). Below: foot heights, foot speeds with the
    v_step threshold, and the waist height.

    Args:
        rec: a :class:`~ocp_dance.tasks.recognize.Recognition`.
        path: PNG to write.
        span: (t_start, t_end) [s] to show, default all.
    """
    plt = _plt()
    seq = rec.tasks
    t = rec.times
    t0, t1 = span if span else (float(t[0]), float(t[-1]))
    fig, axes = plt.subplots(4, 1, figsize=(14, 8.5), sharex=True, gridspec_kw={"height_ratios": [1.4, 1, 1, 0.8]})
    ax = axes[0]
    lanes = {"L-STEP": 3, "R-STEP": 2, "STAND": 1, "SQUAT": 0}

    def draw(ts, filled: bool):
        for task in ts.tasks:
            if task.type == "STEP":
                lane, c = (lanes["L-STEP"], COLORS["left"]) if task.foot == "left" else (lanes["R-STEP"], COLORS["right"])
            else:
                lane, c = lanes[task.type], COLORS[task.type]
            kw = dict(facecolor=c, alpha=0.8, edgecolor="k", lw=0.3) if filled else dict(facecolor="none", edgecolor="k", lw=1.0, ls="--")
            h = 0.6 if filled else 0.8
            ax.broken_barh([(task.t0, task.tf - task.t0)], (lane - h / 2, h), **kw)
            if filled and task.type == "STEP" and task.mid is not None:
                ax.plot(task.mid.t1, lane, "D", color="gold", mec="k", ms=6, zorder=5)
            if filled and task.type == "SQUAT":
                ax.plot(task.t1, lane, "v", color="k", ms=5, zorder=5)

    draw(seq, True)
    if truth is not None:
        draw(truth, False)
    ax.set_yticks(list(lanes.values()), list(lanes.keys()))
    ax.set_ylim(-0.6, 3.6)
    c = seq.counts()
    ax.set_title(
        title
        or f"{Path(seq.source).name}: {c['STEP']} STEPs (L {c['STEP_left']}, R {c['STEP_right']}, {c['STEP_mid']} with mid-point), "
        f"{c['STAND']} STANDs, {c['SQUAT']} SQUATs" + (" — dashed: truth" if truth is not None else "")
    )
    for s in ("left", "right"):
        axes[1].plot(t, rec.height[s], color=COLORS[s], lw=0.8, label=f"{s} foot (lowest marker)")
        axes[2].plot(t, rec.speed[s], color=COLORS[s], lw=0.8, label=f"{s} foot speed")
    axes[1].set_ylabel("foot height [m]")
    axes[1].legend(loc="upper right", fontsize=8)
    v = seq.extra.get("v_step_used", seq.thresholds.get("v_step"))
    if v:
        axes[2].axhline(v, color="k", ls=":", lw=0.8, label=f"v_step = {v:.3g} m/s")
    axes[2].set_ylabel("speed [m/s]")
    axes[2].set_yscale("symlog", linthresh=0.05)
    axes[2].set_ylim(0, None)
    axes[2].legend(loc="upper right", fontsize=8)
    axes[3].plot(t, rec.waist_height, color=COLORS["SQUAT"], lw=0.9)
    for sq in seq.squats:
        axes[3].axvspan(sq.t0, sq.tf, color=COLORS["SQUAT"], alpha=0.15)
    axes[3].set_ylabel("waist height [m]")
    axes[3].set_xlabel("time [s]")
    axes[3].set_xlim(t0, t1)
    for a in axes:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def sweep_figure(rows_l: list, rows_d: list, path: str | Path, chosen: dict, title: str = "") -> Path:
    """Threshold sweeps like the paper's Fig. 9: STEP count vs l_step, mid-points vs d_step.

    Args:
        rows_l: [(l_step, n_step, n_mid), ...]; rows_d: [(d_step, n_step, n_mid), ...].
        chosen: thresholds in use, marked on the axes.
    """
    plt = _plt()
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    if rows_l:
        x, n, _ = np.array(rows_l).T
        a.plot(x, n, "o-", ms=3)
        a.axvline(chosen.get("l_step", np.nan), color="k", ls=":", lw=0.8)
        a.set_xlabel("l_step [m]")
        a.set_ylabel("number of STEPs")
        a.set_title("(a) STEPs vs l_step" + (f" (v_step = {chosen.get('v_step')} m/s)" if "v_step" in chosen else ""))
    if rows_d:
        x, _, m = np.array(rows_d).T
        b.plot(x, m, "o-", ms=3, color="C1")
        b.axvline(chosen.get("d_step", np.nan), color="k", ls=":", lw=0.8)
        b.set_xlabel("d_step [m]")
        b.set_ylabel("number of STEPs with mid-point")
        b.set_title("(b) mid-points vs d_step")
    for ax in (a, b):
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
