"""Static figures: the task timeline (paper Fig. 11), threshold sweeps (paper Fig. 9), and the
comparison of the methods: ZMP against the support polygon, feet and waist against the dancer."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


COLORS = {"left": "#1f77b4", "right": "#d62728", "STAND": "#7f7f7f", "SQUAT": "#2ca02c"}


def _save(fig, path, title: str | None, dpi: int) -> Path:
    """Title, lay out, write ``path`` and close the figure."""
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    _plt().close(fig)
    return Path(path)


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
    return _save(fig, path, None, dpi=110)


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
    return _save(fig, path, title, dpi=110)


#: line colours of the methods and of the dancer in the comparison figures
METHOD_COLORS = {"baseline": "#1f77b4", "ocp": "#ff7f0e", "dancer": "#7f7f7f", "tasks": "k"}
METHOD_LABELS = {"baseline": "baseline (paper §5)", "ocp": "OCP"}
SIM_STYLES = {"open_loop": dict(color="#2ca02c", lw=0.7, alpha=0.8), "stabilizer": dict(color="#9467bd", lw=0.7, alpha=0.8)}


def _label(name: str) -> str:
    return METHOD_LABELS.get(name, name)


def zmp_figure(runs: dict, path: str | Path, title: str | None = None) -> Path:
    """ZMP x and y over time against the support polygon's extent, one column per method.

    Args:
        runs: method name -> dict with ``t`` (N,) [s], ``zmp`` (N, 2) [m] (the evaluator's
            multibody ZMP; NaN where undefined), ``lo`` / ``hi`` (N, 2) [m] the support hull's
            smallest and largest x and y at each sample (NaN without contact), optionally
            ``zmp_ref`` (N, 2) [m] and ``measured``: mode name -> dict with ``t`` (n,) [s],
            ``zmp`` (n, 2) [m] (from MuJoCo's contact forces) and ``fall_t_s`` (float or None).
            A method whose dict has ``error`` (str) and no ``t`` is drawn as that message.
        path: PNG to write.
    """
    plt = _plt()
    names = list(runs)
    fig, axes = plt.subplots(2, max(1, len(names)), figsize=(8 * max(1, len(names)), 7), sharex="col", squeeze=False)
    for c, name in enumerate(names):
        r = runs[name]
        if "t" not in r:
            for a in axes[:, c]:
                a.text(0.5, 0.5, f"{_label(name)}: {r.get('error', 'no motion')}", ha="center", va="center",
                       wrap=True, transform=a.transAxes, fontsize=9)
                a.set_axis_off()
            continue
        t = np.asarray(r["t"], float)
        for i, axis in enumerate("xy"):
            a = axes[i, c]
            lo, hi = np.asarray(r["lo"], float)[:, i], np.asarray(r["hi"], float)[:, i]
            a.fill_between(t, lo, hi, color="0.85", step="mid", label="support polygon extent", lw=0)
            a.plot(t, lo, color="0.55", lw=0.5, drawstyle="steps-mid")
            a.plot(t, hi, color="0.55", lw=0.5, drawstyle="steps-mid")
            if r.get("zmp_ref") is not None:
                a.plot(t, np.asarray(r["zmp_ref"], float)[:, i], color="k", lw=0.7, ls="--", label="desired ZMP (zmp_ref)")
            a.plot(t, np.asarray(r["zmp"], float)[:, i], color=METHOD_COLORS.get(name, "C0"), lw=1.0,
                   label="ZMP of the motion (evaluator)")
            for mode, m in (r.get("measured") or {}).items():
                if m is None or len(m.get("t", [])) == 0:
                    continue
                style = SIM_STYLES.get(mode, dict(lw=0.7))
                a.plot(m["t"], np.asarray(m["zmp"], float)[:, i], label=f"MuJoCo {mode.replace('_', ' ')} (measured)", **style)
                if m.get("fall_t_s") is not None:
                    a.axvline(m["fall_t_s"], color=style.get("color", "k"), ls=":", lw=1.2)
                    if i == 0:
                        a.annotate(f"{mode.replace('_', ' ')}: fell at {m['fall_t_s']:.2f} s", (m["fall_t_s"], 1.0),
                                   xycoords=("data", "axes fraction"), xytext=(3, -12), textcoords="offset points",
                                   fontsize=8, color=style.get("color", "k"))
            a.set_ylabel(f"ZMP {axis} [m] (world)")
            a.grid(alpha=0.3)
            if i == 0:
                a.set_title(_label(name))
                a.legend(loc="lower left", fontsize=7, ncol=2)
        axes[1, c].set_xlabel("time [s]")
        axes[1, c].set_xlim(t[0], t[-1])
    return _save(fig, path, title, dpi=90)


_BODIES = ("left", "right", "waist")
_BODY_STYLE = {"left": "-", "right": "--", "waist": ":"}


def trajectories(paths: dict, path: str | Path, dancer: dict | None = None, reference: dict | None = None,
                 targets: dict | None = None, title: str | None = None) -> Path:
    """Feet and waist of the robot's motions against the dancer's: top view and x, y, z over time.

    Args:
        paths: method name -> dict with ``t`` (N,) [s] and ``left``, ``right`` (N, 3) [m] the
            soles' centres and ``waist`` (N, 3) [m] the root, in the world frame.
        path: PNG to write.
        dancer: the same keys for the dancer, in the robot's space and time base (scaled), or None.
        reference: the same keys for the task model's reference (what both methods are given), or None.
        targets: ``left`` / ``right`` -> (K, 2) [m] the STEPs' landing positions of the task model.
    """
    plt = _plt()
    fig = plt.figure(figsize=(18, 9.5))
    gs = fig.add_gridspec(3, 4, width_ratios=[1.6, 1, 1, 1])
    top = fig.add_subplot(gs[:, 0])
    ax = np.array([[fig.add_subplot(gs[r, c + 1]) for c in range(3)] for r in range(3)])
    for r in range(3):
        for c in range(3):
            if r or c:
                ax[r, c].sharex(ax[0, 0])
    sources = []
    if dancer is not None:
        sources.append(("dancer (scaled capture)", dancer, dict(color=METHOD_COLORS["dancer"], lw=1.6, alpha=0.6)))
    if reference is not None:
        sources.append(("task model (the methods' reference)", reference, dict(color=METHOD_COLORS["tasks"], lw=0.6)))
    for name, p in paths.items():
        sources.append((_label(name), p, dict(color=METHOD_COLORS.get(name, None), lw=1.0)))
    for label, p, style in sources:
        t = np.asarray(p["t"], float)
        for b in _BODIES:
            x = np.asarray(p[b], float)
            top.plot(x[:, 0], x[:, 1], ls=_BODY_STYLE[b], **style)
            for r in range(3):
                ax[r, _BODIES.index(b)].plot(t, x[:, r], **style)
    if targets:
        for side, pts in targets.items():
            pts = np.asarray(pts, float).reshape(-1, 2)
            if len(pts):
                top.plot(pts[:, 0], pts[:, 1], "x" if side == "left" else "+", color="k", ms=7, mew=1.3)
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], **style) for _, _, style in sources]
    labels = [label for label, _, _ in sources]
    handles += [Line2D([], [], color="0.3", ls=_BODY_STYLE[b]) for b in _BODIES]
    labels += ["left sole", "right sole", "waist (root)"]
    if targets:
        handles += [Line2D([], [], ls="", marker="x", color="k"), Line2D([], [], ls="", marker="+", color="k")]
        labels += ["left landing (task model)", "right landing (task model)"]
    top.legend(handles, labels, fontsize=8, loc="best")
    top.set_aspect("equal", adjustable="datalim")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.set_title("top view (world)")
    top.grid(alpha=0.3)
    names = {"left": "left sole", "right": "right sole", "waist": "waist (root)"}
    for c, b in enumerate(_BODIES):
        ax[0, c].set_title(names[b])
        for r, axis in enumerate("xyz"):
            ax[r, c].set_ylabel(f"{axis} [m]")
            ax[r, c].grid(alpha=0.3)
        ax[2, c].set_xlabel("time [s]")
    return _save(fig, path, title, dpi=90)


def stress_figure(report: dict, path: str | Path, title: str | None = None) -> Path:
    """The robustness suite (:mod:`ocp_dance.sim.stress`): survival rate per condition (bars), and
    the fall time of every failed trial per condition (points; the Motion's duration dashed).

    Args:
        report: :meth:`~ocp_dance.sim.stress.StressReport.as_dict`.
        path: PNG to write.
    """
    plt = _plt()
    conds = report["conditions"]
    names = list(conds)
    fig, (a, b) = plt.subplots(1, 2, figsize=(13, 4.5), gridspec_kw={"width_ratios": [1, 1.4]})
    surv = [100 * conds[n]["survival"] for n in names]
    colors = ["C3" if n == "combined" else "C0" for n in names]
    bars = a.bar(names, surv, color=colors)
    for bar, n in zip(bars, names):
        c = conds[n]
        a.annotate(f"{c['survived']}/{c['trials']}", (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                   xytext=(0, 3), textcoords="offset points", ha="center", fontsize=8)
    a.set_ylim(0, 110)
    a.set_ylabel("survival [% of trials]")
    a.set_title(f"survival per condition ({report['trials']} trials, seed {report['seed']})")
    a.grid(alpha=0.3, axis="y")
    any_fall = False
    for k, n in enumerate(names):
        f = conds[n]["failures"]
        if f:
            any_fall = True
            b.scatter([x["trial"] for x in f], [x["time_s"] for x in f], label=n, color=f"C{k}", s=25,
                      marker="x" if n == "combined" else "o")
    if report.get("duration_s") is not None:
        b.axhline(report["duration_s"], color="k", ls="--", lw=0.8, label="end of the motion")
    if not any_fall:
        b.text(0.5, 0.5, "no falls", ha="center", va="center", transform=b.transAxes)
    b.set_xlim(-0.5, report["trials"] - 0.5)
    b.set_ylim(0, 1.05 * (report.get("duration_s") or 1.0))
    b.set_xlabel("trial")
    b.set_ylabel("fall time [s]")
    b.set_title("falls: time per trial")
    b.grid(alpha=0.3)
    from matplotlib.ticker import MaxNLocator

    b.xaxis.set_major_locator(MaxNLocator(integer=True))
    b.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    mode = "stabilizer" if report.get("stabilizer") else "open loop"
    return _save(fig, path, title or f"stress: {report.get('motion') or 'motion'} ({report.get('robot')}, {mode})", dpi=90)


def standing_pose(robot, path: str | Path) -> Path:
    """The standing pose from the front, the side and above, with the sole rectangles, the
    CoM and its projection; written to ``path`` (PNG)."""
    import pinocchio as pin

    plt = _plt()
    model, data = robot.model, robot.model.createData()
    q = robot.standing_q()
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    com = pin.centerOfMass(model, data, q)
    P = np.array([data.oMi[j].translation for j in range(model.njoints)])
    corners = []
    lx, ly = robot.sole_size / 2
    for i, side in enumerate(("left", "right")):
        M = robot.sole_placement(q, side)
        c = np.array([M.act(np.array([sx * lx, sy * ly, 0.0])) for sx, sy in ((1, 1), (1, -1), (-1, -1), (-1, 1), (1, 1))])
        corners.append(c)
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.6))
    for ax, (a, b, title) in zip(axes, ((1, 2, "front (y, z)"), (0, 2, "side (x, z)"), (0, 1, "above (x, y)"))):
        for j in range(2, model.njoints):
            p = model.parents[j]
            ax.plot([P[p, a], P[j, a]], [P[p, b], P[j, b]], "-", color="0.3", lw=1.5)
        ax.plot(P[1:, a], P[1:, b], "o", color="0.2", ms=2.5)
        for c in corners:
            ax.plot(c[:, a], c[:, b], "-", color="tab:blue", lw=2)
        ax.plot(com[a], com[b], "x", color="tab:red", ms=9, mew=2, label="CoM")
        if b == 2:
            ax.plot([com[a], com[a]], [com[b], 0.0], ":", color="tab:red")
            ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.set_xlabel("xyz"[a] + " [m]")
        ax.set_ylabel("xyz"[b] + " [m]")
    axes[0].legend(loc="upper right")
    return _save(fig, path, f"{robot.name} standing at h_w = {robot.execution.h_w:.3f} m: soles "
                            f"{robot.sole_size[0] * 1e3:.0f} x {robot.sole_size[1] * 1e3:.0f} mm (blue), CoM (red)", 90)

