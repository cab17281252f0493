"""A diverging ZMP filter stops early and says so; a baseline run whose filter diverged writes
no Motion that claims success (no motion.npz, best and last rounds apart, exit 3), and a
comparison shows it as a FAILED column."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from ocp_dance.baseline.generate import BaselineOptions, generate
from ocp_dance.baseline.zmp_filter import compensate
from ocp_dance.cli import main
from ocp_dance.motion import Motion
from ocp_dance.robots import load_robot
from ocp_dance.tasks.model import Stand, Step, TaskSequence

G = 9.81
DT = 0.01
Z = 0.8


def step_desired(n: int) -> np.ndarray:
    """The desired ZMP jumps 0.2 m sideways (to the other foot, in one frame) and back."""
    d = np.zeros((n, 2))
    d[n // 3: 2 * n // 3, 1] = -0.2
    return d


def cart_table(sign: float):
    """compute_zmp of a cart table p = x - sign * z / g * x'' (sign -1: the filter's model is
    wrong about the acceleration term, each correction amplifies the fast part of the error)."""

    def compute(waist):
        xdd = np.zeros_like(waist)
        xdd[1:-1] = (waist[:-2] - 2 * waist[1:-1] + waist[2:]) / DT**2
        return waist - sign * Z / G * xdd, np.column_stack([waist, np.full(len(waist), Z)])

    return compute


def test_filter_stops_when_the_error_grows():
    """Fed a plant its model gets wrong, the filter's error doubles per iteration (0.2 m to
    380 m in 10 iterations without the guard); with it the pass stops at the first
    evaluation above 1.5 times the best, and the status names the reason and the best iterate."""
    n = 301
    desired, w0 = step_desired(n), np.zeros((n, 2))
    _, free = compensate(desired, cart_table(-1.0), w0, DT, max_iter=10, tol=1e-3, diverge_factor=None)
    assert free[-1][1] > 100 * free[0][1]  # what the guard prevents
    st: dict = {}
    waist, hist = compensate(desired, cart_table(-1.0), w0, DT, max_iter=10, tol=1e-3, status=st)
    assert len(hist) == 3 and hist[2][1] > 1.5 * hist[0][1] and hist[1][1] < 1.5 * hist[0][1]
    assert st["diverged"] and not st["converged"] and st["iterations"] == 2
    assert st["best_iteration"] == 0 and st["best_max_m"] == pytest.approx(0.2)
    assert "grew" in st["reason"] and "iteration 2" in st["reason"]
    assert np.all(np.isfinite(waist))
    # the right model converges; the guard stays silent
    st = {}
    _, hist = compensate(desired, cart_table(1.0), w0, DT, max_iter=10, tol=1e-3, status=st)
    assert st["converged"] and not st["diverged"] and st["reason"] is None and hist[-1][1] < 1e-3


@pytest.mark.parametrize("bad, needle", [(np.inf, "non-finite ZMP error"), (np.nan, "undefined at every sample")])
def test_filter_stops_on_non_finite_error(bad, needle):
    """An infinite ZMP, or one undefined at every sample (which the error figures skip, so
    that the max would read 0), is a divergence, not a convergence."""
    n = 50

    def compute(waist):
        return np.full((n, 2), bad), np.column_stack([waist, np.full(n, Z)])

    st: dict = {}
    _, hist = compensate(np.zeros((n, 2)), compute, np.zeros((n, 2)), DT, max_iter=5, tol=1e-3, status=st)
    assert len(hist) == 1 and st["diverged"] and not st["converged"] and needle in st["reason"]


# --------------------------------------------------------------------------- generation level
@pytest.fixture(scope="module")
def talos():
    return load_robot("talos")


@pytest.fixture
def diverging_zmp(monkeypatch):
    """The multibody ZMP of the baseline's filter with a spike at one frame that grows tenfold
    per evaluation (as near a stretched knee, but without end): the filter cannot remove it."""
    from ocp_dance.baseline import generate as gen

    real = gen.multibody_zmp
    calls = {"n": 0}

    def zmp(model, Q, dt, **kw):
        p, com = real(model, Q, dt, **kw)
        p = p.copy()
        p[len(p) // 2, 0] += 0.3 * 10.0 ** calls["n"]
        calls["n"] += 1
        return p, com

    monkeypatch.setattr(gen, "multibody_zmp", zmp)
    return calls


def one_step(robot):
    fy = robot.foot_y
    return TaskSequence("test", 200, [Stand(0.0, 1.0), Step("left", 1.0, 1.6, [0.1, 2 * fy], 0.0, 0.0), Stand(1.6, 2.6)],
                        {"left_sole": [0, fy, 0], "right_sole": [0, -fy, 0], "waist_height": robot.execution.h_w})


def test_generate_reports_divergence(talos, diverging_zmp):
    """The pass stops at the first growth (2 evaluations of 8 allowed), skips the yaw filter,
    and the generation reports failure with the round, its error and the best round."""
    opts = BaselineOptions(zmp_max_iter=8, max_rounds=2, collision_stride=8)
    res = generate(talos, one_step(talos), opts=opts)
    rep = res.report
    assert not res.success and rep["success"] is False
    assert res.failure == rep["failure"] and res.failure.startswith("ZMP filter diverged in round")
    assert "> 0.05 m" in res.failure
    r0 = rep["rounds"][0]
    assert r0["zmp_diverged"] and len(r0["zmp_filter"]) == 2 and len(r0["zmp_filter_status"]) == 1
    assert r0["zmp_filter_status"][0]["reason"].startswith("ZMP error max grew")
    assert rep["yaw_filter"] is None
    assert diverging_zmp["n"] == 2 * len(rep["rounds"])
    assert res.best_motion is not None and rep["best_round"] == res.best_round == 0


def test_generate_healthy_step_succeeds(talos):
    """The same step with the real ZMP converges: success, no failure, the motion is the best."""
    res = generate(talos, one_step(talos), opts=BaselineOptions(zmp_max_iter=3, max_rounds=1, collision_stride=8))
    assert res.success and res.failure is None and res.report["success"] is True
    assert not res.report["rounds"][-1]["zmp_diverged"]
    assert res.report["rounds"][-1]["zmp_error_final_m"] < 0.05
    assert res.best_motion is res.motion


# --------------------------------------------------------------------------- solve / compare
SHORT = ('capture = "synthetic"\nseed = 1\nrobot = "talos"\nend_s = 2.0\n'
         '[baseline]\nmax_rounds = 1\nzmp_max_iter = 4\ncollision_stride = 8\n')


def run_cli(*argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def test_solve_baseline_failure_exits_3(tmp_path, diverging_zmp):
    """`solve --method baseline` with a diverging filter: exit 3 and one line naming the round
    and the best round's file; no motion.npz written (an earlier one left untouched, with a
    warning); the best and the last rounds' Motions and a report with success false."""
    prob = tmp_path / "p.toml"
    prob.write_text(SHORT)
    out = tmp_path / "out"
    out.mkdir()
    (out / "motion.npz").write_bytes(b"earlier run")
    code, stdout, err = run_cli("solve", prob, "--method", "baseline", "--out", out)
    assert code == 3
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ocp-dance: error: baseline failed: ZMP filter diverged in round")
    assert str(out / "best_motion.npz") in lines[0]
    assert (out / "motion.npz").read_bytes() == b"earlier run"
    assert "is from an earlier run" in stdout
    for name in ("best_motion.npz", "failed_motion.npz"):
        m = Motion.load(out / name)
        assert m.method == "baseline" and m.q.shape[1] == load_robot("talos").model.nq
    rep = json.loads((out / "report.json").read_text())
    assert rep["success"] is False and rep["failure"].startswith("ZMP filter diverged")
    assert all(r["zmp_diverged"] for r in rep["rounds"])
    assert rep["evaluation_of"] == "failed_motion.npz" and "zmp_margin_min_m" in rep["evaluation"]


def test_solve_baseline_fails_on_its_threshold(tmp_path):
    """A real (healthy) run judged against an impossible zmp_fail_m fails the same way:
    the threshold is the problem file's, in metres."""
    from ocp_dance.problem import load_problem
    from ocp_dance.runs import EXIT_SOLVER, run_baseline

    prob = tmp_path / "p.toml"
    prob.write_text(SHORT + "zmp_fail_m = 1e-9\nyaw_filter = false\n")
    res = run_baseline(load_problem(prob), tmp_path / "out", progress=None)
    assert res.code == EXIT_SOLVER and not res.ok and res.motion is None and res.evaluation is None
    assert "did not converge" in res.error and "> 1e-09 m" in res.error
    assert not (tmp_path / "out" / "motion.npz").exists()
    assert res.paths["best_motion"].is_file() and res.paths["failed_motion"].is_file()


def test_compare_shows_a_failed_baseline():
    """compare.json / compare.md of a failed baseline: a FAILED column with the error line, the
    baseline's summary says success false, no evaluation, no execution."""
    from ocp_dance.compare import SIM_MODES, _summary, markdown
    from ocp_dance.runs import RunResult

    rep = {"success": False, "failure": "ZMP filter diverged in round 0 (error 3.2 m > 0.05 m)",
           "faults_before": {}, "faults_after": {"reach": 2}, "refinement_log": [], "rounds": [{}]}
    run = RunResult("baseline", None, 3, rep, error="baseline failed: ZMP filter diverged in round 0")
    summary = _summary(run)
    assert summary["success"] is False
    data = {"problem": {"path": "p.toml", "name": "p", "capture": "x.c3d", "robot": "talos"},
            "recognition": {"counts": {"STEP": 1, "STEP_mid": 0, "SQUAT": 0}, "scale": 1.0, "lead_s": 1.5},
            "methods": {"baseline": {"ok": run.ok, "exit_code": run.code, "error": run.error, "summary": summary,
                                     "evaluation": None, "simulation": {m: {"status": "no motion"} for m in SIM_MODES}}},
            "timings_s": {"prepare_s": 1.0, "figures_s": 0.0, "total_s": 1.0}}
    md = markdown(data)
    row = next(line for line in md.splitlines() if line.startswith("| result"))
    assert "FAILED (exit 3): baseline failed: ZMP filter diverged in round 0" in row
    assert any("(`summary.success`)" in line and line.rstrip(" |").endswith("| no") for line in md.splitlines())
