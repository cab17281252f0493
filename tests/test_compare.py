"""`ocp-dance compare` on a short window of the synthetic dancer: both methods, both MuJoCo modes,
the robustness suite (few trials), the table made from compare.json's values, the figures; a
failed OCP is recorded, not fatal."""

from __future__ import annotations

import contextlib
import io
import json
import math
import re

import numpy as np
import pytest

from ocp_dance.cli import main
from ocp_dance.compare import SIM_MODES, simulate_mode, window_truth
from test_figures import assert_picture

# 2 s of capture: one left STEP between two STANDs (5 s of motion with the lead-in and -out);
# the baseline's refinement rounds and the OCP's knots kept few for the CI budget
# the solve's own execution check is off: the simulator calls counted here are compare's (the
# check is tested in test_refine.py and by `solve --method ocp` in test_cli.py)
SHORT = ('capture = "synthetic"\nseed = 1\nrobot = "talos"\nend_s = 2.0\n'
         '[baseline]\nmax_rounds = 3\n[ocp]\ndt_ocp = 0.05\nexecution_check = false\n')
METHODS = ("baseline", "ocp")
FACTOR = {"mm": 1e3, "deg": 180 / math.pi, "s": 1.0, "": 1.0, "count": 1.0}
#: trials per condition of the robustness suite (few: the section is exercised, not measured)
STRESS_TRIALS = 1


def recording_simulate(calls: list):
    """The real ``simulate``, recording (method, stabilizer) of each unperturbed call (the stress
    suite's trials pass their own model and run in worker processes)."""
    from ocp_dance.sim import run

    real = run.simulate

    def simulate(motion, robot, stabilizer=False, **kw):
        if "sim" not in kw:
            calls.append((motion.method, stabilizer))
        return real(motion, robot, stabilizer=stabilizer, **kw)

    return simulate


def run_cli(*argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    d = tmp_path_factory.mktemp("compare")
    prob = d / "short.toml"
    prob.write_text(SHORT)
    calls: list = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("ocp_dance.sim.run.simulate", recording_simulate(calls))
        mp.setattr("ocp_dance.sim.run._ONCE", {})  # no report of another test's identical motion
        code, out, err = run_cli("compare", prob, "--out", d / "out", "--stress-trials", STRESS_TRIALS)
    return {"dir": d / "out", "code": code, "stdout": out, "stderr": err, "calls": calls, "problem": prob}


def table_rows(md: str) -> dict[str, list[str]]:
    """`key path` -> [unit, baseline cell, OCP cell] of the metric table of compare.md."""
    rows = {}
    for line in md.splitlines():
        m = re.match(r"\| .*?\(`([^`]+)`\) \|(.*)\|$", line)
        if m:
            rows[m.group(1)] = [c.strip() for c in re.split(r"(?<!\\)\|", m.group(2))]
    return rows


MISSING = object()


def lookup(method_data: dict, path: str):
    """The value at a dotted path of one method's compare.json entry (MISSING if absent)."""
    v = method_data
    for part in path.split("."):
        if not isinstance(v, dict) or part not in v:
            return MISSING
        v = v[part]
    return v


def check_cell(cell: str, unit: str, v, where: str):
    """The cell shows value v (SI, from compare.json) in the row's unit, to its printed precision."""
    if v is MISSING:
        assert cell == "—", where
    elif v is None:
        assert cell == "n/a", where
    elif isinstance(v, bool):
        assert cell == ("yes" if v else "no"), where
    elif isinstance(v, (int, float)):
        x = float(cell)
        digits = len(cell.split(".")[1]) if "." in cell and "e" not in cell else None
        tol = 0.51 * 10 ** -digits if digits is not None else 1e-3 * abs(x)
        assert abs(x - v * FACTOR[unit]) <= tol + 1e-12, (where, cell, v, unit)
    elif isinstance(v, list):
        if v and all(isinstance(s, str) for s in v):
            assert cell == " / ".join(v), where
        else:
            assert cell == str(len(v)) and unit == "count", where
    elif isinstance(v, str):
        assert cell == (v.replace("|", "\\|") or "—"), where


def test_compare_writes_both_methods_and_modes(short):
    """Exit 0; the solve outputs of both methods in their folders; compare.json has both methods,
    each executed in both modes (the simulator called once per method and mode); progress is
    numbered and the summary names the files."""
    d = short["dir"]
    assert short["code"] == 0, short["stderr"]
    for m in METHODS:
        for f in ("motion.npz", "tasks.json", "tasks_refined.json", "report.json"):
            assert (d / m / f).is_file(), (m, f)
    data = json.loads((d / "compare.json").read_text())
    assert data["format"] == "ocp-dance/compare@1" and data["sim_modes"] == list(SIM_MODES)
    assert set(data["methods"]) == set(METHODS)
    for m in METHODS:
        md = data["methods"][m]
        assert md["ok"] and md["exit_code"] == 0 and md["error"] is None
        # the evaluator's metrics are those of the method's own report
        assert md["evaluation"] == json.loads((d / m / "report.json").read_text())["evaluation"]
        for mode in SIM_MODES:
            s = md["simulation"][mode]
            assert s["status"] == "ok", (m, mode, s)
            assert isinstance(s["report"]["completed"], bool) and s["report"]["duration_s"] > 4.0
    assert sorted(short["calls"]) == sorted((m, mode == "stabilizer") for m in METHODS for mode in SIM_MODES)
    t = data["timings_s"]
    assert t["prepare_s"] > 0 and t["figures_s"] > 0 and t["total_s"] >= t["prepare_s"]
    for m in METHODS:
        assert t[m]["generation_s"] > 0 and t[m]["evaluation_s"] > 0
        assert set(t["simulation_s"][m]) == set(SIM_MODES)
    out = short["stdout"]
    for i in range(1, 6):
        assert f"[{i}/5]" in out
    assert t["stress_s"]["baseline"] > 0 and t["stress_s"]["ocp"] > 0
    files_line = next(line for line in out.splitlines() if line.startswith("files:"))
    for f in ("compare.md", "compare.json", "zmp.png", "trajectories.png", "timeline.png"):
        assert f in files_line


def _without_clocks(x):
    """compare.json content without what a clock measures (wall times, real-time factors, build
    and solve times) or where the run wrote (paths)."""
    if isinstance(x, dict):
        return {k: _without_clocks(v) for k, v in x.items()
                if not (k.endswith("wall_s") or k in ("real_time_factor", "timings_s", "build_s", "solve_s", "files")
                        or (k in ("motion", "motion_path") and isinstance(v, str)))}
    if isinstance(x, list):
        return [_without_clocks(v) for v in x]
    return x


def test_methods_side_by_side_give_the_same_comparison(short, tmp_path):
    """`compare --jobs 2`: the baseline's lane (generation, MuJoCo, stress) in a process of its
    own beside the OCP's gives the sequential comparison's every figure; its progress lines are
    relayed, marked with the method."""
    code, out, err = run_cli("compare", short["problem"], "--out", tmp_path / "out", "--stress-trials", STRESS_TRIALS,
                             "--jobs", 2)
    assert code == 0, err
    seq = json.loads((short["dir"] / "compare.json").read_text())
    par = json.loads((tmp_path / "out" / "compare.json").read_text())
    assert par["timings_s"]["methods_apart"] and not seq["timings_s"]["methods_apart"]
    for key in ("methods", "robustness", "recognition"):
        assert _without_clocks(par[key]) == _without_clocks(seq[key]), key
    assert "[baseline] " in out and "[OCP] " in out and "in a process of its own" in out
    assert "at the same time as the OCP's" in (tmp_path / "out" / "compare.md").read_text()
    for m in METHODS:
        assert (tmp_path / "out" / m / "motion.npz").is_file()


def test_table_shows_the_json_values(short):
    """compare.md's metric table has one row per evaluator metric and per simulation metric and
    mode, and each cell is compare.json's value converted to the row's unit; the time table
    shows compare.json's stage times."""
    d = short["dir"]
    data = json.loads((d / "compare.json").read_text())
    md = (d / "compare.md").read_text()
    assert md.count("| metric (") == 1  # ONE metric table
    rows = table_rows(md)
    head = next(line for line in md.splitlines() if line.startswith("| metric"))
    assert head.rstrip(" |").endswith("baseline | OCP")
    for m in METHODS:
        ev = data["methods"][m]["evaluation"]
        for k, v in ev.items():
            if k in ("robot", "method"):
                continue
            assert f"evaluation.{k}" in rows, k
        for mode in SIM_MODES:
            for k in data["methods"][m]["simulation"][mode]["report"]:
                assert f"simulation.{mode}.report.{k}" in rows, (mode, k)
    checked = 0
    for path, (unit, *cells) in rows.items():
        if path == "exit_code":
            assert cells == ["ok", "ok"]
            continue
        for m, cell in zip(METHODS, cells):
            v = lookup(data["methods"][m], path)
            if isinstance(v, dict):
                continue  # shown as its largest entries
            check_cell(cell, unit, v, f"{m} {path}")
            checked += 1
    assert checked > 100
    # spot checks against the evaluator's and the simulator's keys, in the units shown
    zm = rows["evaluation.zmp_margin_min_m"]
    assert zm[0] == "mm" and abs(float(zm[1]) - 1e3 * data["methods"]["baseline"]["evaluation"]["zmp_margin_min_m"]) < 0.006
    assert rows["simulation.open_loop.report.completed"][1] in ("yes", "no")
    T = data["timings_s"]
    assert f"| OCP: generation | {T['ocp']['generation_s']:.1f} |" in md
    assert f"| baseline: MuJoCo stabilizer | {T['simulation_s']['baseline']['stabilizer']:.1f} |" in md
    assert f"| total | {T['total_s']:.1f} |" in md


def test_robustness_section(short):
    """Both motions through the stress suite with the stabilizer, the same seed and draws: in
    compare.json under `robustness`, and in compare.md one row per condition, both methods side
    by side, showing compare.json's survival."""
    from ocp_dance.sim.stress import CONDITIONS

    d = short["dir"]
    data = json.loads((d / "compare.json").read_text())
    rob = data["robustness"]
    assert rob["trials"] == STRESS_TRIALS and rob["stabilizer"] is True and rob["conditions"] == list(CONDITIONS)
    R = rob["methods"]
    assert set(R) == set(METHODS)
    for m in METHODS:
        r = R[m]
        assert r["status"] == "ok" and r["stabilizer"] is True and r["trials"] == STRESS_TRIALS
        assert r["seed"] == rob["seed"] and r["motion"].endswith(f"{m}/motion.npz")
        assert list(r["conditions"]) == list(CONDITIONS)
        assert r["survival"] == r["conditions"]["combined"]["survival"]
        for c in r["conditions"].values():
            assert 0.0 <= c["survival"] <= 1.0 and len(c["runs"]) == STRESS_TRIALS
    # the same draws for both methods (the push times too: both motions span the same time)
    assert R["baseline"]["duration_s"] == R["ocp"]["duration_s"]
    for c in CONDITIONS:
        assert [x["params"] for x in R["baseline"]["conditions"][c]["runs"]] == \
            [x["params"] for x in R["ocp"]["conditions"][c]["runs"]], c
    md = (d / "compare.md").read_text()
    assert "Robustness (`robustness`" in md
    for c in CONDITIONS:
        row = next(line for line in md.splitlines() if line.startswith(f"| {c} |"))
        cells = [x.strip() for x in row.strip("|").split("|")]
        for m, cell in zip(METHODS, cells[2:]):
            cc = R[m]["conditions"][c]
            assert cell.startswith(f"{100 * cc['survival']:.0f} % ({cc['survived']}/{cc['trials']})"), (c, m, cell)
    assert f"| OCP: stress suite | {data['timings_s']['stress_s']['ocp']:.1f} |" in md
    assert any("stress survival (combined)" in line for line in short["stdout"].splitlines())


def test_robustness_table_without_a_motion():
    """A method without a motion is a "no motion" cell in every row of the robustness table."""
    from ocp_dance.compare import robustness_lines
    from ocp_dance.sim.stress import CONDITIONS

    conds = {c: {"survival": 0.5, "survived": 1, "trials": 2, "failures": [{"trial": 1, "time_s": 3.25, "cause": "x"}]}
             for c in CONDITIONS}
    data = {"robustness": {"trials": 2, "seed": 0, "conditions": list(CONDITIONS),
                           "methods": {"baseline": {"status": "ok", "conditions": conds}, "ocp": {"status": "no motion"}}}}
    lines = robustness_lines(data, list(METHODS))
    for c in CONDITIONS:
        row = next(line for line in lines if line.startswith(f"| {c} |"))
        assert row.endswith("| 50 % (1/2); first fall trial 1 at 3.25 s | no motion |"), row


def test_figures_are_pictures(short):
    """zmp.png, trajectories.png and timeline.png are drawn pictures."""
    for f in ("zmp.png", "trajectories.png", "timeline.png"):
        assert_picture(short["dir"] / f)


def test_ocp_failure_is_recorded_and_compare_goes_on(tmp_path):
    """With one IPOPT iteration the OCP fails: `solve` exits 3 with one line naming the violated
    groups and writes no motion; `compare` exits 0, records the failure in compare.json and in the
    table, and still executes, tables and plots the baseline."""
    prob = tmp_path / "fail.toml"
    prob.write_text(SHORT + "max_iter = 1\n")
    code, out, err = run_cli("solve", prob, "--method", "ocp", "--out", tmp_path / "solve")
    assert code == 3
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ocp-dance: error: OCP failed") and "failed_iterate.npz" in lines[0]
    assert (tmp_path / "solve" / "failed_iterate.npz").is_file() and not (tmp_path / "solve" / "motion.npz").exists()
    assert json.loads((tmp_path / "solve" / "report.json").read_text())["success"] is False

    calls: list = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("ocp_dance.sim.run.simulate", recording_simulate(calls))
        mp.setattr("ocp_dance.sim.run._ONCE", {})  # no report of another test's identical motion
        code, out, err = run_cli("compare", prob, "--out", tmp_path / "cmp", "--stress-trials", 0)
    assert code == 0, err
    data = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    o = data["methods"]["ocp"]
    assert not o["ok"] and o["exit_code"] == 3 and o["error"].startswith("OCP failed") and o["evaluation"] is None
    assert all(o["simulation"][mode]["status"] == "no motion" for mode in SIM_MODES)
    assert data["methods"]["baseline"]["ok"] and {c[0] for c in calls} == {"baseline"}
    md = (tmp_path / "cmp" / "compare.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| result"))
    assert "| ok | FAILED (exit 3): OCP failed" in row
    assert table_rows(md)["evaluation.zmp_margin_min_m"][2] == "—"
    assert "OCP: FAILED (exit 3)" in out
    assert data["robustness"]["trials"] == 0 and data["robustness"]["methods"] == {}
    assert "Robustness: not run (--stress-trials 0)." in md
    for f in ("zmp.png", "trajectories.png", "timeline.png"):
        assert_picture(tmp_path / "cmp" / f)


def test_simulation_modes(monkeypatch):
    """Each mode calls the simulator with its stabilizer flag; an unknown mode is an error."""
    from ocp_dance.sim import run

    monkeypatch.setattr(run, "simulate_once", lambda motion, robot, stabilizer=False: (motion, robot, stabilizer))
    assert simulate_mode("m", "r", "open_loop") == ("m", "r", False)
    assert simulate_mode("m", "r", "stabilizer") == ("m", "r", True)
    with pytest.raises(ValueError):
        simulate_mode("m", "r", "closed_loop")


def test_window_truth():
    """The truth inside a capture window, re-based to its start like Capture.window."""
    from ocp_dance.tasks.model import MidPoint, Squat, Stand, Step, TaskSequence

    seq = TaskSequence("x", 120.0, [Stand(0.0, 1.0), Step("left", 1.0, 1.5, [0.2, 0.1], 0.0, 0.0, MidPoint(1.2, [0.1, 0.1, 0.1], [0, 0, 0])),
                                    Stand(1.5, 3.0), Squat(1.6, 2.0, 2.4, 0.1), Step("right", 3.0, 3.5, [0.2, -0.1], 0.0, 0.0, None)],
                       {"left_sole": [0, 0.1, 0], "right_sole": [0, -0.1, 0], "waist_height": 0.9}, {}, {})
    assert window_truth(seq, None, None) is seq
    w = window_truth(seq, 0.5, 3.2)
    assert [type(t).__name__ for t in w.tasks] == ["Step", "Stand", "Squat"]
    st = w.tasks[0]
    assert (st.t0, st.tf, st.mid.t1) == pytest.approx((0.5, 1.0, 0.7))
    assert (w.tasks[2].t0, w.tasks[2].t1, w.tasks[2].tf) == pytest.approx((1.1, 1.5, 1.9))
    assert seq.tasks[1].t0 == 1.0  # the original is left alone


def test_dancer_in_robot_space(short):
    """The dancer's feet in robot space start at the robot's initial feet midpoint (give or take
    the foot spacing) and the swing foot ends its STEP near the task model's landing target."""
    from ocp_dance.compare import dancer_paths, reference_paths
    from ocp_dance.pipeline import prepare
    from ocp_dance.problem import load_problem

    prep = prepare(load_problem(short["problem"]))
    dp = dancer_paths(prep)
    ini = prep.tasks.initial
    mid = 0.5 * (np.add(ini["left_sole"][:2], ini["right_sole"][:2]))
    k0 = 0
    np.testing.assert_allclose(0.5 * (dp["left"][k0, :2] + dp["right"][k0, :2]), mid, atol=0.02)
    assert np.nanmax(np.abs(dp["right"][:, 2])) < 0.02 and np.nanmax(dp["left"][:, 2]) > 0.02  # the left foot steps
    step = prep.tasks.steps[0]
    ref, targets = reference_paths(prep, np.arange(0.0, 5.0, 0.01))
    k = int(np.argmin(np.abs(dp["t"] - (step.tf + 0.1))))
    assert np.linalg.norm(dp["left"][k, :2] - targets["left"][0]) < 0.03
    assert dp["waist"][0, 2] == pytest.approx(prep.robot.execution.h_w, abs=0.01)
    np.testing.assert_allclose(ref["left"][-1, :2], targets["left"][0], atol=1e-9)


def test_bad_input_is_one_line(tmp_path):
    """A missing or bad problem file is one line and exit 2 for compare and demo; the demo refuses
    a capture file."""
    bad = tmp_path / "bad.toml"
    bad.write_text('capture = "synthetic"\nbogus = 1\n')
    cap = tmp_path / "x.c3d"
    cap.write_bytes(b"")
    real = tmp_path / "real.toml"
    real.write_text('capture = "x.c3d"\n')
    for argv, needle in ((["compare", tmp_path / "nope.toml"], "nope.toml"), (["compare", bad], "bogus"),
                         (["demo", "--problem", tmp_path / "nope.toml", "--out", tmp_path / "d"], "nope.toml"),
                         (["demo", "--problem", real, "--out", tmp_path / "d"], "synthetic")):
        code, out, err = run_cli(*argv)
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and needle in lines[0] and "Traceback" not in err, (argv, err)


def test_one_thread_each_sets_what_the_user_did_not_and_restores(monkeypatch):
    """The lanes' thread settings: set only where the user left them unset, restored after."""
    import os

    from ocp_dance.compare import one_thread_each

    monkeypatch.delenv("OCP_DANCE_THREADS", raising=False)
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    with one_thread_each():
        assert os.environ["OMP_NUM_THREADS"] == "3" and os.environ["OPENBLAS_NUM_THREADS"] == "1"
        assert int(os.environ["OCP_DANCE_THREADS"]) == max(1, len(os.sched_getaffinity(0)) - 1)
    assert "OCP_DANCE_THREADS" not in os.environ and "OPENBLAS_NUM_THREADS" not in os.environ
    assert os.environ["OMP_NUM_THREADS"] == "3"


def test_a_lane_process_that_raises_or_dies_is_a_failed_method(monkeypatch, tmp_path):
    """LaneProcess: an exception in the forked lane, or the process ending without a result,
    gives a failed Lane naming the cause (the comparison then goes on without that motion)."""
    import os

    from ocp_dance import compare

    def raises(*a, **k):
        raise RuntimeError("no baseline today")

    def dies(*a, **k):
        os._exit(3)

    for fake, why in ((raises, "RuntimeError: no baseline today"), (dies, "ended without a result")):
        monkeypatch.setattr(compare, "run_lane", fake)
        lines: list = []
        lane = compare.LaneProcess("baseline", None, tmp_path, None, lines.append, 0).join()
        assert not lane.run.ok and lane.run.motion is None and why in lane.run.error
        assert lane.sim_rows == {m: {"status": "no motion"} for m in SIM_MODES}
        assert any("baseline FAILED" in line and why in line for line in lines)



def test_landing_deviation_is_each_steps_own_nominal_clearance(tmp_path):
    """One nominal for all STEPs (the task processors run once) gives every STEP the clearance
    of its own nominal, sampled from its t0 to tf, to the leg IK's tolerance."""
    from ocp_dance.ocp.options import ocp_options
    from ocp_dance.ocp.problem import nominal_body
    from ocp_dance.ocp.transcription import default_proxies
    from ocp_dance.pipeline import prepare
    from ocp_dance.problem import load_problem
    from ocp_dance.robots.proxies import sphere_distances
    from ocp_dance.runs import landing_deviation
    from ocp_dance.scale import step_check_times

    (tmp_path / "p.toml").write_text(SHORT.replace("end_s = 2.0", "end_s = 6.0"))
    prob = load_problem(tmp_path / "p.toml")
    prep = prepare(prob)
    steps = [{"step": i, "foot": st.foot, "tf_s": st.tf, "err_m": 0.01 * i, "yaw_err_rad": 0.0}
             for i, st in enumerate(prep.tasks.steps)]
    assert len(steps) >= 3
    rows = landing_deviation(prep, steps, ocp_options(prob.tables.get("ocp"), prob.path).margins)
    assert [r["step"] for r in rows] == [s_["step"] for s_ in steps]
    proxies, data = default_proxies(prep.robot), prep.robot.model.createData()
    clearances = []
    for row, st in zip(rows, prep.tasks.steps):
        t = step_check_times(st)
        own = min(float(np.min(sphere_distances(prep.robot, proxies, q, data)))
                  for q in nominal_body(prep.robot, prep.tasks, t))
        assert row["nominal_leg_clearance_m"] == pytest.approx(own, abs=1e-9)
        assert row["err_m"] == 0.01 * row["step"]
        clearances.append(own)
    assert len(set(clearances)) > 1  # the STEPs' own nominals, not one figure for all
