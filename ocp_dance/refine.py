"""Execution in the loop: a solved OCP motion is executed in MuJoCo, and where it fails the
plan is tightened and the dance re-solved (:func:`refine_by_execution`).

A plan that keeps every constraint can still be brittle in physics: it may sit on its
boundaries where the servos, the contacts' compliance and the open-loop drift need room. The
check executes the motion open loop and with the stabilizer (:func:`ocp_dance.sim.run.simulate`,
the same floor as the plan's contact model) and judges it by :class:`ExecutionCriteria`
(completed, support slip and spin per contact). Each failure is located in time (a fall: the
last second before it; a slipping or spinning contact: from a second before its touch-down to
its end), and those spans become the problem's ``emphasis`` spans
(:data:`ocp_dance.ocp.problem.EMPHASIS`): there the CoP stays nearer the sole centres, the
waist nearer its reference height, the knees more bent and the swing soles higher. The dance is
re-solved with them (at most ``rounds`` times); every round is logged, and the motion that
executes best is kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

__all__ = ["ExecutionCheck", "ExecutionCriteria", "check_execution", "refine_by_execution"]

#: [s] a failure span starts this long before the fall or the failing contact's touch-down.
LEAD_S = 1.0


@dataclass(frozen=True)
class ExecutionCriteria:
    """What executing means: the motion completes in every mode with every support contact's
    slip below ``slip_m`` [m] and spin below ``spin_rad`` [rad]."""

    slip_m: float = 0.005
    spin_rad: float = math.radians(2.0)
    modes: tuple[str, ...] = ("open_loop", "stabilizer")


@dataclass
class ExecutionCheck:
    """Outcome of :func:`check_execution`.

    Attributes:
        ok: every mode met the criteria.
        modes: per mode a summary (completed, fall time and reason, slip and spin max [m, rad],
            saturation fraction, failures: list of {t0_s, t1_s, what}).
        spans: [s] the time spans where something failed, merged.
        score: lower is better (failed modes first, then the worst slip and spin over the limits).
    """

    ok: bool
    modes: dict[str, dict[str, Any]]
    spans: list[tuple[float, float]] = field(default_factory=list)
    score: tuple = ()


def _merge(spans: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[list[float]] = []
    for a, b in sorted(spans):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def check_execution(motion, robot, criteria: ExecutionCriteria = ExecutionCriteria()) -> ExecutionCheck:
    """Execute ``motion`` in MuJoCo in each of ``criteria.modes`` and locate its failures."""
    from .sim.run import simulate_once

    modes, spans, bad_modes, excess = {}, [], 0, 0.0
    for mode in criteria.modes:
        rep = simulate_once(motion, robot, stabilizer=(mode == "stabilizer"))
        fails = []
        if not rep.completed:
            fails.append({"t0_s": rep.fall_t_s - LEAD_S, "t1_s": rep.fall_t_s, "what": f"fell: {rep.fall_reason}"})
        for c in rep.contacts:
            if c["loaded_t_s"] is None:
                continue
            over = []
            if c["slip_m"] >= criteria.slip_m:
                over.append(f"slip {c['slip_m'] * 1e3:.1f} mm")
            if c["spin_rad"] >= criteria.spin_rad:
                over.append(f"spin {math.degrees(c['spin_rad']):.1f} deg")
            if over:
                fails.append({"t0_s": c["loaded_t_s"] - LEAD_S, "t1_s": c["t1_s"],
                              "what": f"{c['foot']} sole from {c['loaded_t_s']:.2f} s: {', '.join(over)}"})
        modes[mode] = {"completed": rep.completed, "fall_t_s": rep.fall_t_s, "fall_reason": rep.fall_reason,
                       "slip_max_m": rep.slip_max_m, "spin_max_rad": rep.spin_max_rad,
                       "saturation_fraction": rep.saturation_fraction, "failures": fails}
        bad_modes += 0 if not fails else (2 if not rep.completed else 1)
        excess += max(rep.slip_max_m / criteria.slip_m - 1, 0) + max(rep.spin_max_rad / criteria.spin_rad - 1, 0)
        spans += [(max(f["t0_s"], float(motion.t[0])), f["t1_s"]) for f in fails]
    return ExecutionCheck(not spans, modes, _merge(spans), (bad_modes, excess))


def refine_by_execution(result, motion, robot, resolve: Callable[[tuple[tuple[float, float], ...]], Any],
                        rounds: int = 2, criteria: ExecutionCriteria = ExecutionCriteria(),
                        progress: Callable[[str], None] | None = None) -> tuple[Any, Any, list[dict]]:
    """Check ``motion``; while it fails, re-solve with the failure spans emphasised.

    Args:
        result: the solve's result (kept with its Motion).
        motion: the solved Motion.
        robot: its robot (the plan's contact model).
        resolve: callable(emphasis spans) -> ``(solve result, Motion)`` of the same dance, or
            ``(result, None)`` if that solve failed.
        rounds: re-solves at most.
        criteria: see :class:`ExecutionCriteria`.
        progress: callable(str) for one line per round.

    Returns:
        ``(the kept round's result, its Motion, log)``: the log has per round the emphasis
        spans it was solved with, its :class:`ExecutionCheck` summary (``ok``, ``modes``,
        ``spans``), and the solve's iterations and status; the kept round is the first that
        executes, else the best by ``score``.
    """
    say = progress or (lambda s: None)
    log: list[dict] = []
    motions = [motion]
    emphasis: list[tuple[float, float]] = []
    results = [result]
    best = 0
    for r in range(rounds + 1):
        chk = check_execution(motions[r], robot, criteria)
        entry = {"round": r, "emphasis_s": [list(s) for s in emphasis], "ok": chk.ok, "modes": chk.modes,
                 "failure_spans_s": [list(s) for s in chk.spans], "score": list(chk.score)}
        if r > 0:
            entry.update(iterations=results[r].iterations, status=results[r].status)
        log.append(entry)
        worst = "; ".join(f"{m}: {', '.join(f['what'] for f in v['failures'][:2])}" for m, v in chk.modes.items()
                          if v["failures"])
        say(f"execution check, round {r}: " + ("executes (open loop and stabilized: completed, slip and spin within "
                                              f"{criteria.slip_m * 1e3:g} mm / {math.degrees(criteria.spin_rad):g} deg)"
                                              if chk.ok else f"fails ({worst})"))
        if chk.score < tuple(log[best]["score"]):
            best = r
        if chk.ok or r == rounds:
            break
        emphasis = _merge(emphasis + chk.spans)
        say(f"re-solving with the plan tightened on {', '.join(f'{a:.1f}-{b:.1f} s' for a, b in emphasis)}")
        res, m2 = resolve(tuple(emphasis))
        if m2 is None:
            log.append({"round": r + 1, "emphasis_s": [list(s) for s in emphasis], "ok": False,
                        "solve_failed": getattr(res, "status", "failed")})
            say(f"round {r + 1}: the re-solve failed ({getattr(res, 'status', '')}); keeping round {best}")
            break
        motions.append(m2)
        results.append(res)
    for e in log:
        e["kept"] = e["round"] == best and "solve_failed" not in e
    return results[best], motions[best], log
