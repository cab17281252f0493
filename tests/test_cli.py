"""The command line: recognition end to end, and one clear line for every kind of bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from builders import two_step_capture
from ocp_dance.cli import main
from ocp_dance.mocap.c3d import write_c3d
from ocp_dance.mocap.capture import Capture
from ocp_dance.util import cpu_count


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def good_c3d(path, **kw):
    cap, _ = two_step_capture(**kw)
    write_c3d(cap, path)
    return cap


def test_recognize_writes_json_and_figures(tmp_path, capsys):
    """recognize prints a summary and writes the task JSON, the timeline and the sweep."""
    c3d = tmp_path / "two.c3d"
    good_c3d(c3d, noise=0.001)
    out = tmp_path / "tasks.json"
    code, stdout, err = run(capsys, "recognize", c3d, "--out", out, "--plot", tmp_path / "tl.png", "--sweep", "l_step")
    assert code == 0, err
    assert "STEP 2 (left 1, right 1), with mid-point 1" in stdout
    d = json.loads(out.read_text())
    assert d["format"] == "ocp-dance/tasks@1" and len([t for t in d["tasks"] if t["type"] == "SQUAT"]) == 1
    assert (tmp_path / "tl.png").stat().st_size > 10_000
    assert (tmp_path / "tasks_sweep.png").stat().st_size > 10_000
    code, stdout, _ = run(capsys, "recognize", c3d, "--out", out, "--l-step", "0.35")
    assert code == 0 and "STEP 1 " in stdout


def _bad(tmp_path, kind):
    p = tmp_path / f"bad_{kind}.c3d"
    cap, _ = two_step_capture()
    if kind == "empty":
        p.write_bytes(b"")
    elif kind == "truncated":
        write_c3d(cap, p)
        data = p.read_bytes()
        p.write_bytes(data[: len(data) // 2])
    elif kind == "not_bvh":
        p = tmp_path / "bad.bvh"
        p.write_text("this is not a BVH file\njust some text\n")
    elif kind == "no_feet":
        pts = {k: v for k, v in cap.points.items() if k in ("C7", "LFHD", "RFHD", "LASI", "RASI", "LPSI", "RPSI")}
        write_c3d(Capture(cap.times, pts, cap.rate_hz, "x"), p)
    elif kind == "all_nan":
        cap.points["LTOE"][:] = np.nan
        cap.points["LHEE"][:] = np.nan
        cap.points["LANK"][:] = np.nan
        write_c3d(cap, p)
    elif kind == "mm_as_m":
        pts = {k: v * 1000 for k, v in cap.points.items()}
        write_c3d(Capture(cap.times, pts, cap.rate_hz, "x"), p, units="m")
    elif kind == "short":
        write_c3d(cap.window(0.0, 0.5), p)
    return p


EXPECT = {
    "empty": "empty",
    "truncated": "trunc",
    "not_bvh": "bvh",
    "no_feet": "C7",
    "all_nan": "LTOE",
    "mm_as_m": "units",
    "short": "1.0 s",
}


@pytest.mark.parametrize("kind", list(EXPECT))
def test_bad_input_gives_one_clear_line(tmp_path, capsys, kind):
    """Bad capture: exit status 2, one line naming the file and what was expected, no traceback,
    and an existing output file is left untouched."""
    p = _bad(tmp_path, kind)
    out = tmp_path / "tasks.json"
    out.write_text("precious")
    code, stdout, err = run(capsys, "recognize", p, "--out", out)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert p.name in lines[0]
    assert EXPECT[kind].lower() in lines[0].lower(), lines[0]
    assert out.read_text() == "precious"


def test_bad_threshold_flag(tmp_path, capsys):
    c3d = tmp_path / "two.c3d"
    good_c3d(c3d)
    code, _, err = run(capsys, "recognize", c3d, "--out", tmp_path / "t.json", "--v-step", "-1")
    assert code == 2 and "--v-step" in err and len(err.strip().splitlines()) == 1


def test_missing_file(tmp_path, capsys):
    code, _, err = run(capsys, "recognize", tmp_path / "nope.c3d", "--out", tmp_path / "t.json")
    assert code == 2 and "nope.c3d" in err and len(err.strip().splitlines()) == 1


def test_robots_lists_both(capsys):
    code, stdout, _ = run(capsys, "robots")
    assert code == 0 and "talos" in stdout and "g1" in stdout


def test_demo_outside_the_repo(tmp_path, capsys, monkeypatch):
    """`ocp-dance demo` works from any folder (built-in default problem): it writes the synthetic
    dancer, hands the C3D it wrote to the comparison (stubbed here: the real one is
    tests/test_compare.py's, and the whole dance takes minutes), scores the recognition against
    the truth, numbers its stages and names its files."""
    from types import SimpleNamespace

    import ocp_dance.compare as compare
    from ocp_dance.mocap import load_capture
    from ocp_dance.tasks.recognize import recognize

    seen = {}

    def fake_compare(prob, out, progress=None, stages=None, truth=None, stress_trials=20, stress_jobs=1, jobs=1):
        seen.update(prob=prob, out=out, truth=truth, stress_trials=stress_trials, jobs=jobs)
        for _ in range(compare.N_STAGES):
            stages("compare stage")
        rec = recognize(load_capture(prob.capture), prob.thresholds, prob.markers)
        f = {"md": out / "compare.md"}
        f["md"].write_text("table")
        return compare.Comparison(out, {"timings_s": {"total_s": 1.0}, "methods": {}}, {}, {}, f,
                                  SimpleNamespace(recognition=rec))

    monkeypatch.setattr(compare, "run_compare", fake_compare)
    monkeypatch.chdir(tmp_path)
    code, stdout, err = run(capsys, "demo", "--out", "demo")
    assert code == 0, err
    assert seen["prob"].capture.endswith("synth_seed1.c3d") and seen["prob"].seed == 1 and seen["out"].name == "demo"
    assert seen["truth"] is not None and len(seen["truth"].steps) == 40
    assert seen["stress_trials"] == 2  # a short look at the robustness section (compare: 20)
    assert seen["jobs"] == min(2, cpu_count())  # the methods side by side where there are 2 cores
    for i in range(1, compare.N_STAGES + 4):
        assert f"[{i}/{compare.N_STAGES + 3}]" in stdout
    for f in ("synth_seed1.c3d", "synth_seed1_truth.json", "tasks.json", "recognition_vs_truth.json", "compare.md"):
        assert (tmp_path / "demo" / f).is_file()
        assert f in stdout.split("files:")[-1]
    assert "viewer" in stdout
    cmp = json.loads((tmp_path / "demo" / "recognition_vs_truth.json").read_text())
    assert cmp["n_steps"] == cmp["n_steps_truth"]


def test_problem_file_errors(tmp_path):
    """Problem TOML: unknown key, bad type and missing capture are one-line errors naming them."""
    from ocp_dance.errors import ProblemDefinitionError
    from ocp_dance.problem import load_problem

    cases = {
        'capture = "synthetic"\nbogus = 1\n': "bogus",
        'capture = "synthetic"\nseed = "one"\n': "seed",
        'capture = "nope.c3d"\n': "capture",
        'capture = "synthetic"\n[recognition]\nl_step = "4 cm"\n': "recognition.l_step",
        'capture = "synthetic"\nunits = "furlong"\n': "units",
    }
    for text, field in cases.items():
        p = tmp_path / "p.toml"
        p.write_text(text)
        with pytest.raises(ProblemDefinitionError) as e:
            load_problem(p)
        msg = str(e.value)
        assert field in msg and "p.toml" in msg and "\n" not in msg


def test_solve_ocp_short_window(tmp_path, capsys):
    """`solve --method ocp` on 1.2 s of the synthetic dancer (with the 1.5 s lead-in/out):
    succeeds and writes a Motion that the evaluator finds balanced and within limits."""
    from ocp_dance.motion import Motion

    prob = tmp_path / "p.toml"
    prob.write_text('capture = "synthetic"\nseed = 1\nrobot = "talos"\nend_s = 2.0\n[ocp]\ndt_ocp = 0.05\n')
    code = main(["solve", str(prob), "--method", "ocp", "--out", str(tmp_path / "o")])
    assert code == 0, capsys.readouterr().err
    m = Motion.load(tmp_path / "o" / "motion.npz")
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert m.method == "ocp" and rep["success"] and rep["evaluation"]["zmp_margin_min_m"] > 0
    assert rep["evaluation"]["joint_pos_violations"] == 0
    # the plan's normal force per sole, carried for the execution's feed-forward: it holds the
    # weight (m (g + z'') with the waist nearly still) and only soles in contact carry it
    from ocp_dance.robots import load_robot

    mg = float(sum(I.mass for I in load_robot("talos").model.inertias)) * 9.81
    assert m.foot_force is not None and m.foot_force.shape == (len(m.t), 2)
    assert abs(np.median(m.foot_force.sum(axis=1)) / mg - 1.0) < 0.05
    assert np.all(m.foot_force[~m.contact] < 0.05 * mg)


def test_simulate_a_standing_motion_and_bad_files(tmp_path, capsys):
    """`simulate` runs a Motion open loop (a standing G1 completes) and prints JSON on
    --json; a missing or foreign file is one clear line and exit 2."""
    from ocp_dance.motion import Motion
    from ocp_dance.robots import load_robot

    robot = load_robot("g1")
    t = np.arange(0.0, 1.0 + 1e-9, 0.005)
    m = Motion(t=t, q=np.tile(robot.standing_q(), (len(t), 1)), joint_names=list(robot.actuated_joints),
               robot=robot.name, contact=np.ones((len(t), 2), bool), zmp_ref=np.zeros((len(t), 2)), urdf=robot.urdf,
               sole_frames=list(robot.sole_frames), sole_offsets=np.asarray(robot.sole_offsets),
               sole_size=np.asarray(robot.sole_size), method="test", stats={})
    path = tmp_path / "motion.npz"
    m.save(path)
    code, out, err = run(capsys, "simulate", path, "--json")
    assert code == 0, err
    rep = json.loads(out)
    assert rep["completed"] and rep["fall_t_s"] is None and rep["slip_max_m"] < 1e-3
    code, out, err = run(capsys, "simulate", path)
    assert code == 0 and "completed" in out and "open loop" in out
    code, out, err = run(capsys, "simulate", path, "--stabilizer")
    assert code == 0 and "completed" in out and "with the stabilizer" in out
    bad = tmp_path / "bad.npz"
    bad.write_text("not a motion")
    m.foot_force = np.zeros((3, 2))
    m.save(tmp_path / "bad_force.npz")
    code, out, err = run(capsys, "simulate", tmp_path / "bad_force.npz")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "foot_force" in err
    for p in (tmp_path / "missing.npz", bad):
        code, out, err = run(capsys, "simulate", p)
        assert code == 2 and len(err.strip().splitlines()) == 1 and str(p) in err


def test_view_is_a_subcommand_and_refuses_a_missing_motion(tmp_path, capsys):
    page = tmp_path / "page.html"
    code, out, err = run(capsys, "view", tmp_path / "missing.npz", "--html", page)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "missing.npz" in err
    assert not page.exists()


def test_bench_check_exits_nonzero_on_a_missed_target(tmp_path, capsys, monkeypatch):
    import ocp_dance.bench as bench

    def fake(ratios):
        def run_bench(path, excerpt_s=9.0, skip_baseline=False, progress=None):
            return {"targets": bench.target_verdicts(ratios)}
        return run_bench

    monkeypatch.setattr(bench, "format_bench", lambda rep: [f"{n} {t['met']}" for n, t in rep["targets"].items()])
    (tmp_path / "p.toml").write_text("")
    monkeypatch.setattr(bench, "run_bench", fake({"full_ocp_over_baseline": 1.03, "double_over_full": 2.0}))
    code, stdout, err = run(capsys, "bench", tmp_path / "p.toml", "--check")
    assert code == 1 and "full_ocp_over_baseline" in err and "double_over_full" not in err
    code, _, _ = run(capsys, "bench", tmp_path / "p.toml")  # without --check: the figures only
    assert code == 0
    monkeypatch.setattr(bench, "run_bench", fake({"full_ocp_over_baseline": 0.1, "double_over_full": 2.0}))
    code, _, _ = run(capsys, "bench", tmp_path / "p.toml", "--check")
    assert code == 0
