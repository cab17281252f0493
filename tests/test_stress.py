"""The robustness suite (``ocp-dance stress``, :mod:`ocp_dance.sim.stress`) on Talos standing for
3 s: it survives every default perturbation (50 N pushes included), a 1000 N push topples it and
the report says when and why; the draws are reproducible and shared with ``combined``; the
perturbations are really applied to the MuJoCo model and data, and ``simulate``'s hooks at their
neutral values change nothing."""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from ocp_dance.cli import main  # noqa: E402
from ocp_dance.motion import json_default  # noqa: E402
from ocp_dance.robots import load_robot  # noqa: E402
from ocp_dance.sim.model import build_model  # noqa: E402
from ocp_dance.sim.run import simulate  # noqa: E402
from ocp_dance.sim.stress import (CONDITIONS, PERTURBATIONS, StressSettings, _nominal, draw_trial,  # noqa: E402
                                  perturbed_sim, run_stress, summary_lines)
from test_figures import assert_picture  # noqa: E402
from test_sim_run import motion_of  # noqa: E402

TRIALS = 2


def standing(robot, duration=3.0):
    t = np.arange(0.0, duration + 1e-9, 0.005)
    return motion_of(robot, t, np.tile(robot.standing_q(), (len(t), 1)))


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos")


@pytest.fixture(scope="module")
def suite(talos):
    """The default suite (every condition, open loop) on 3 s of standing, TRIALS trials."""
    motion = standing(talos)
    return motion, run_stress(motion, trials=TRIALS, seed=0)


def test_standing_survives_the_default_conditions(suite):
    """Every condition, the 50 N pushes and all perturbations combined included, is survived."""
    _, rep = suite
    assert list(rep.conditions) == list(CONDITIONS)
    for name, c in rep.conditions.items():
        assert len(c.runs) == TRIALS
        assert c.survival == 1.0 and c.failures == [], (name, c.failures)
    assert rep.survival == 1.0
    # the pushes are the suite's: 5 of 50 N for 0.1 s, horizontal, none in the first or last second
    for r in rep.conditions["push"].runs:
        P = r["params"]["pushes"]
        assert len(P) == 5
        for p in P:
            assert 1.0 <= p["t_s"] and p["t_s"] + p["duration_s"] <= 2.0 + 1e-9 and p["duration_s"] == 0.1
            assert math.hypot(*p["force_n"][:2]) == pytest.approx(50.0) and p["force_n"][2] == 0.0
        t = [p["t_s"] for p in P]
        assert all(b >= a + 0.1 for a, b in zip(t, t[1:]))  # one per fifth of the window: no overlap
    lines = summary_lines(rep)
    assert lines[-1] == "survival (combined): 100 %" and any(line.lstrip().startswith("push") for line in lines)


def test_a_1000_N_push_topples_it_and_the_report_says_when_and_why(talos):
    motion = standing(talos)
    rep = run_stress(motion, trials=1, seed=3, conditions=["push"], settings=StressSettings(push_n=1000.0, n_pushes=1))
    c = rep.conditions["push"]
    assert c.survival == 0.0 and rep.survival is None  # no combined condition run
    (f,) = c.failures
    (p,) = c.runs[0]["params"]["pushes"]
    assert math.hypot(*p["force_n"][:2]) == pytest.approx(1000.0)
    assert p["t_s"] < f["time_s"] < p["t_s"] + p["duration_s"] + 1.0, (p, f)
    assert f["last_push_s"] == p["t_s"]
    assert "below 0.6 of the planned" in f["cause"] or "touched the floor" in f["cause"], f["cause"]
    line = next(s for s in summary_lines(rep) if "trial 0" in s)
    assert f"fell at {f['time_s']:.3f} s" in line and f["cause"] in line


def test_reproducible_and_shared_with_combined(suite, talos):
    """The same seed gives the same draws and outcomes, whatever the conditions run with it and
    the number of worker processes; each condition's trial i has combined's draws for it; another
    seed draws otherwise."""
    motion, rep = suite
    again = run_stress(motion, trials=1, seed=0, conditions=["gains", "push"], jobs=2)
    for name in ("gains", "push"):
        a, b = again.conditions[name].runs[0], rep.conditions[name].runs[0]
        assert a["params"] == b["params"] and a["completed"] == b["completed"] and a["time_s"] == b["time_s"]
    for i in range(TRIALS):
        comb = rep.conditions["combined"].runs[i]["params"]
        for name in PERTURBATIONS:
            for k, v in rep.conditions[name].runs[i]["params"].items():
                assert comb[k] == v, (name, i, k)
    # trials differ from each other, and another seed differs
    assert rep.conditions["mass"].runs[0]["params"] != rep.conditions["mass"].runs[1]["params"]
    nominal = _nominal(talos)
    for name in ("mass", "push", "gains"):
        p0 = draw_trial(name, 0, 0, StressSettings(), nominal, 0.0, 3.0)
        assert p0 == rep.conditions[name].runs[0]["params"]
        assert draw_trial(name, 0, 1, StressSettings(), nominal, 0.0, 3.0) != p0


def test_json_keys(suite, tmp_path):
    _, rep = suite
    d = json.loads(json.dumps(rep.as_dict(), default=json_default))
    for k in ("survival", "conditions", "trials", "seed", "stabilizer", "motion", "robot", "contact"):
        assert k in d, k
    assert d["survival"] == rep.conditions["combined"].survival == 1.0
    assert d["trials"] == TRIALS and d["seed"] == 0 and d["stabilizer"] is False and d["robot"] == "talos"
    assert d["contact"]["mu"] == load_robot("talos").contact.mu
    assert set(d["conditions"]) == set(CONDITIONS)
    for c in d["conditions"].values():
        assert c["survival"] == 1.0 and c["failures"] == [] and len(c["runs"]) == TRIALS
        assert all("params" in r for r in c["runs"])
        # a standing robot under these perturbations keeps its soles within a few millimetres
        assert all(0.0 <= r["slip_m"] < 0.005 and 0.0 <= r["spin_rad"] < 0.035 for r in c["runs"])
        assert c["slip_median_m"] == pytest.approx(np.median([r["slip_m"] for r in c["runs"]]))
    from ocp_dance.viz.figures import stress_figure

    stress_figure(d, tmp_path / "s.png")
    assert_picture(tmp_path / "s.png")


def test_perturbations_change_the_mujoco_model(talos):
    nominal = build_model(talos)
    m0 = nominal.model
    params = draw_trial("combined", 0, 7, StressSettings(), _nominal(talos), 0.0, 10.0)
    sim = perturbed_sim(talos, params)
    m = sim.model
    ratio = m.body_mass[1:] / m0.body_mass[1:]
    assert np.all((0.9 <= ratio) & (ratio <= 1.1)) and np.ptp(ratio) > 0.05
    np.testing.assert_allclose(m.body_inertia[1:], m0.body_inertia[1:] * ratio[:, None], rtol=1e-12)
    assert m.body_subtreemass[1] == pytest.approx(m.body_mass[1:].sum())  # the derived constants follow
    shift = m.body_ipos[1] - m0.body_ipos[1]
    assert shift[2] == 0.0 and 0.0 < np.hypot(*shift[:2]) <= 0.02
    kp = m.actuator_gainprm[:, 0] / m0.actuator_gainprm[:, 0]
    kd = m.actuator_biasprm[:, 2] / m0.actuator_biasprm[:, 2]
    for r in (kp, kd):
        assert np.all((0.8 <= r) & (r <= 1.2)) and np.ptp(r) > 0.1
    np.testing.assert_allclose(m.actuator_biasprm[:, 1], -m.actuator_gainprm[:, 0])
    assert not np.allclose(kp, kd)  # drawn independently
    np.testing.assert_array_equal(sim.kp, nominal.kp)  # the controller's own gains stay nominal
    # the floor and every point contact of the soles at 0.8 mu (the soles' yaw friction is their
    # points' sliding friction about the turning axis: it scales with mu)
    mu = talos.contact.mu
    points = sorted(sim.sole_side)
    assert len(points) == 2 * np.prod(talos.contact.mujoco_grid)
    for g in (sim.floor_geom, *points):
        assert m.geom_friction[g][0] == pytest.approx(0.8 * mu) and m0.geom_friction[g][0] == pytest.approx(mu)
        np.testing.assert_array_equal(m.geom_friction[g][1:], m0.geom_friction[g][1:])
    assert sim.contact.mu == pytest.approx(0.8 * mu) and nominal.contact.mu == mu


def test_hooks_neutral_by_default_and_effective(talos):
    """``simulate`` with no perturbation and with its hooks at neutral values (a pre-built model,
    no delay, no push) gives the same report to the bit; a delay lags the joints behind a moving
    reference by about its length; a push moves the base its way."""
    t = np.arange(0.0, 1.5 + 1e-9, 0.005)
    Q = np.tile(talos.standing_q(), (len(t), 1))
    j = talos.model.joints[talos.model.getJointId("arm_left_1_joint")].idx_q
    Q[:, j] += 0.3 * np.sin(2 * np.pi * t)  # 1.9 rad/s at most
    motion = motion_of(talos, t, Q)
    a = simulate(motion, talos).as_dict(series=True)
    b = simulate(motion, talos, sim=build_model(talos), delay_s=0.0, pushes=()).as_dict(series=True)
    for k in a:
        if k == "series":
            for s in a[k]:
                np.testing.assert_array_equal(a[k][s], b[k][s])
        elif k != "real_time_factor":
            assert a[k] == b[k], k
    delayed = simulate(motion, talos, delay_s=0.03)
    assert delayed.completed
    lag = 0.3 * 2 * np.pi * 0.03  # the arm's largest speed times the delay: 0.057 rad
    assert a["tracking_err_max_rad"] < 0.6 * lag < 0.8 * lag < delayed.tracking_err_max_rad < 1.3 * lag, \
        (delayed.tracking_err_max_rad, a["tracking_err_max_rad"])
    pushed = simulate(motion, talos, pushes=[(0.3, (0.0, 300.0, 0.0), 0.1)])
    dy = pushed.series["base"][:, 1] - np.asarray(a["series"]["base"])[:, 1]
    k = int(np.searchsorted(pushed.series["t"], 0.3))
    assert np.abs(dy[:k]).max() < 1e-9 and dy.max() > 0.005


def test_cli(tmp_path, talos):
    """A missing file, bad trials or conditions: one line, exit 2; a run writes its JSON and figure."""
    def run(*argv):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main([str(a) for a in argv])
        return code, out.getvalue(), err.getvalue()

    path = tmp_path / "stand.npz"
    standing(talos).save(path)
    for argv, needle in ((["stress", tmp_path / "nope.npz"], "nope.npz"),
                         (["stress", path, "--trials", "0"], "--trials"),
                         (["stress", path, "--conditions", "mass,wind"], "--conditions"),
                         (["stress", path, "--jobs", "0"], "--jobs")):
        code, out, err = run(*argv)
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and needle in lines[0] and "Traceback" not in err, (argv, err)
    code, out, err = run("stress", path, "--trials", "1", "--conditions", "delay", "--json", tmp_path / "s.json",
                         "--plot", tmp_path / "s.png")
    assert code == 0, err
    assert "delay" in out and "1/1 survived" in out
    d = json.loads((tmp_path / "s.json").read_text())
    assert list(d["conditions"]) == ["delay"] and d["survival"] is None and d["motion"] == str(path)
    assert_picture(tmp_path / "s.png")
