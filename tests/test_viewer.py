"""view: the Meshcat page of a Motion holds the motion as an animation (frames, the pelvis
placement of every frame is Pinocchio's forward kinematics of q, the ZMP and support phases),
a real headless Chromium draws the robot and the drawing follows the animation time; bad
inputs give one InputError naming the file; the sub-command is wired to argparse."""

from __future__ import annotations

import argparse
import base64
import math
import re
import shutil
import struct
import subprocess
import zlib
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

from ocp_dance.errors import InputError
from ocp_dance.motion import Motion
from ocp_dance.robots import load_robot
from ocp_dance.robots.leg_ik import solve_legs_trajectory
from ocp_dance.robots.registry import package_dirs
from ocp_dance.viz import view

DT = 0.01  # [s] sample period of the test motion
FPS = 30  # the page's animation frame rate
SWAY = 0.05  # [m] lateral amplitude of the waist
LIFT = (0.8, 1.2)  # [s] the right sole is out of contact in this interval (flag only)


def motion_of(robot, t, Q, contact=None, zmp_ref=None) -> Motion:
    """A Motion of the configurations Q (N, nq) sampled at t (N,)."""
    n = len(t)
    return Motion(t=t, q=Q, joint_names=list(robot.actuated_joints), robot=robot.name,
                  contact=np.ones((n, 2), bool) if contact is None else contact,
                  zmp_ref=np.zeros((n, 2)) if zmp_ref is None else zmp_ref, urdf=robot.urdf,
                  sole_frames=list(robot.sole_frames), sole_offsets=np.asarray(robot.sole_offsets),
                  sole_size=np.asarray(robot.sole_size), method="test", stats={})


def sway_motion(robot) -> Motion:
    """2 s of the standing posture with the waist swaying sideways (soles held by leg IK), the
    desired ZMP following it, the right sole flagged out of contact during LIFT."""
    t = np.arange(0.0, 2.0 + 1e-9, DT)
    q0 = robot.standing_q()
    feet = {side: robot.sole_placement(q0, side) for side in ("left", "right")}
    y = SWAY * np.sin(math.pi * t)
    R0 = pin.Quaternion(q0[3:7]).toRotationMatrix()
    Q, infos = solve_legs_trajectory(robot, q0, [pin.SE3(R0, q0[:3] + [0.0, dy, 0.0]) for dy in y],
                                     [feet] * len(t))
    assert all(i["converged"] for i in infos)
    contact = np.ones((len(t), 2), bool)
    contact[(t > LIFT[0]) & (t < LIFT[1]), 1] = False
    return motion_of(robot, t, Q, contact, np.column_stack([0 * t, y]))


@pytest.fixture(scope="module")
def talos():
    return load_robot("talos")


@pytest.fixture(scope="module")
def page(tmp_path_factory, talos):
    """(motion.npz, page.html) of the swaying Talos."""
    d = tmp_path_factory.mktemp("view")
    sway_motion(talos).save(d / "motion.npz")
    return d / "motion.npz", view.write_html(d / "motion.npz", d / "page.html")


def page_commands(html: Path) -> list[dict]:
    """The Meshcat commands the page replays: base64 of deflated [uint32 LE length][msgpack]."""
    text = re.search(r'id="meshcat-commands">([^<]*)</script>', html.read_text()).group(1)
    records = zlib.decompress(base64.b64decode(text))
    out, off = [], 0
    while off < len(records):
        (n,) = struct.unpack_from("<I", records, off)
        out.append(umsgpack.unpackb(records[off + 4:off + 4 + n]))
        off += 4 + n
    return out


def test_page_animation_is_the_motion(page, talos):
    """One looping animation; every track has a key per frame (t[0] + k / 30 s); the pelvis
    mesh at frame k is FK of q at that time; the ZMP sphere is zmp_ref; the support polygons
    are the double support, the left sole alone during LIFT, the double support again."""
    motion_path, html = page
    motion = Motion.load(motion_path)
    cmds = page_commands(html)
    anims = [c for c in cmds if c["type"] == "set_animation"]
    assert len(anims) == 1 and anims[0]["options"]["play"] and anims[0]["options"]["repetitions"] == math.inf
    clips = {a["path"]: a["clip"] for a in anims[0]["animations"]}
    n_frames = int(round((motion.t[-1] - motion.t[0]) * FPS)) + 1
    assert n_frames == 61

    model = talos.model
    visual = pin.buildGeomFromUrdf(model, str(talos.urdf_path), pin.GeometryType.VISUAL, package_dirs=package_dirs())
    pelvis = next(g for g in visual.geometryObjects if g.parentJoint == model.getJointId("root_joint"))
    clip = clips[f"/meshcat/test/robot/visuals/{pelvis.name}"]
    assert clip["fps"] == FPS
    tracks = {tr["name"]: tr["keys"] for tr in clip["tracks"]}
    assert [k["time"] for k in tracks[".position"]] == list(range(n_frames))
    data = model.createData()
    for k in (0, 15, 45, 60):  # frame times 0, 0.5, 1.5, 2.0 s: samples 0, 50, 150, 200
        pin.forwardKinematics(model, data, motion.q[int(round(k / FPS / DT))])
        expected = data.oMi[pelvis.parentJoint] * pelvis.placement
        x, y, z, w = tracks[".quaternion"][k]["value"]
        assert np.allclose(tracks[".position"][k]["value"], expected.translation, atol=1e-6)
        assert np.allclose(pin.Quaternion(w, x, y, z).toRotationMatrix(), expected.rotation, atol=1e-6)

    zmp = {tr["name"]: tr["keys"] for tr in clips["/meshcat/test/zmp_ref"]["tracks"]}
    assert np.allclose(zmp[".position"][15]["value"][:2], motion.zmp_ref[50], atol=1e-6)
    assert "/meshcat/test/zmp" in clips  # the multibody ZMP of q

    phases = sorted((p, clips[p]["tracks"][0]["keys"]) for p in clips if p.startswith("/meshcat/test/support/"))
    starts = [[k["time"] for k in keys if k["value"]] for _, keys in phases]
    assert starts == [[0], [25], [36]]  # frames 25-35 (0.83-1.17 s) are inside LIFT
    length, width = talos.sole_size
    double = length * (2 * talos.foot_y + width)
    assert np.allclose([polygon_area(cmds, p) for p, _ in phases], [double, length * width, double], rtol=1e-4)


def polygon_area(cmds: list[dict], path: str) -> float:
    """[m^2] area of the support polygon mesh drawn at ``path`` (float32 xyz vertices)."""
    obj = next(c for c in cmds if c["type"] == "set_object" and c["path"] == path)["object"]
    xyz = np.frombuffer(obj["geometries"][0]["data"]["attributes"]["position"]["array"].data, np.float32)
    x, y = xyz.reshape(-1, 3)[:, :2].T.astype(float)
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    pytest.skip("no chromium binary on PATH (Debian: apt-get install chromium)")


def screenshot(browser: str, html: Path, t: float, out: Path) -> np.ndarray:
    """(H, W, 3) screenshot of the page paused at motion time t (WebGL by SwiftShader)."""
    subprocess.run([browser, "--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
                    f"--user-data-dir={out.parent / 'chromium-profile'}", "--use-angle=swiftshader",
                    "--enable-unsafe-swiftshader", "--window-size=640,480", "--hide-scrollbars",
                    "--virtual-time-budget=10000", f"--screenshot={out}", f"{html.resolve().as_uri()}#t={t}"],
                   check=True, capture_output=True, timeout=120)
    from PIL import Image

    return np.asarray(Image.open(out).convert("RGB"), int)[25:-70]  # without Meshcat's bar and the legend


def test_chromium_draws_the_robot_and_follows_the_time(page, tmp_path):
    """Against the same page with the motion's group hidden (same camera, floor, grid), the
    robot covers over 1 % of the view; the views at 0.5 s and 1.5 s (waist 5 cm left, then
    right) differ."""
    browser = chromium()
    motion_path, html = page
    vis = view.build_scene(motion_path)
    vis["test"].set_property("visible", False)
    empty = tmp_path / "empty.html"
    empty.write_text(view._html_page(vis, "empty", ""))
    background = screenshot(browser, empty, 0.5, tmp_path / "empty.png")
    a = screenshot(browser, html, 0.5, tmp_path / "a.png")
    b = screenshot(browser, html, 1.5, tmp_path / "b.png")
    drawn = np.abs(a - background).max(axis=2) > 40
    assert drawn.mean() > 0.01, f"robot not drawn: {drawn.sum()} pixels differ from the empty scene"
    moved = np.abs(a - b).max(axis=2) > 40
    assert moved.sum() > 300, f"the drawing does not follow the animation time ({moved.sum()} pixels differ)"


def test_bad_inputs_give_one_input_error(page, tmp_path):
    """A --compare of another robot or of another q size, a missing file, a file that is not
    a Motion, --markers without a problem: InputError naming the file and the field; nothing
    is written."""
    motion_path, _ = page
    g1 = load_robot("g1")
    t = np.arange(0.0, 0.1, DT)
    motion_of(g1, t, np.tile(g1.standing_q(), (len(t), 1))).save(tmp_path / "g1.npz")
    wrong_q = motion_of(g1, t, np.tile(g1.standing_q(), (len(t), 1)))
    wrong_q.robot = "talos"
    wrong_q.save(tmp_path / "wrong_q.npz")
    (tmp_path / "notes.npz").write_text("not a motion")
    out = tmp_path / "out" / "page.html"
    cases = [
        (dict(compare=tmp_path / "g1.npz"), "g1.npz", "robot"),
        (dict(compare=tmp_path / "wrong_q.npz"), "wrong_q.npz", "q"),
        (dict(compare=tmp_path / "missing"), "missing", ""),
        (dict(compare=tmp_path / "notes.npz"), "notes.npz", ""),
        (dict(markers=True), str(motion_path), "stats.problem"),
    ]
    for kwargs, source, field in cases:
        with pytest.raises(InputError) as e:
            view.write_html(motion_path, out, **kwargs)
        assert e.value.source.endswith(source) and e.value.field == field, str(e.value)
        assert "\n" not in str(e.value)
    assert not out.parent.exists() or not any(out.parent.iterdir())


def test_register_wires_the_view_command(page, tmp_path, capsys):
    """`view MOTION --compare DIR2 --markers --html FILE` parses into cmd_view's arguments;
    with --html, cmd_view writes the page atomically (no temporary file left) and says so."""
    ap = argparse.ArgumentParser(prog="ocp-dance")
    view.register(ap.add_subparsers(dest="cmd", required=True))
    args = ap.parse_args(["view", "d/motion.npz", "--compare", "d2", "--markers", "--html", "p.html"])
    assert (args.func, args.motion, args.compare, args.markers, args.html) == (view.cmd_view, "d/motion.npz", "d2", True, "p.html")
    args = ap.parse_args(["view", str(page[0].parent), "--html", str(tmp_path / "p.html")])
    assert (args.compare, args.markers) == (None, False)
    assert args.func(args) == 0
    assert [p.name for p in tmp_path.iterdir()] == ["p.html"]
    assert f"wrote {tmp_path / 'p.html'}" in capsys.readouterr().out


def test_markers_from_the_callers_prepared_are_the_problem_files(talos, tmp_path, monkeypatch):
    """The dancer's markers from a Prepared the caller holds (the demo's) are those recomputed
    from the motion's problem file, without preparing the dance again."""
    from ocp_dance import pipeline
    from ocp_dance.problem import load_problem

    prob = tmp_path / "p.toml"
    prob.write_text('capture = "synthetic"\nseed = 1\nrobot = "talos"\nend_s = 2.0\n')
    motion = sway_motion(talos)
    motion.stats = {"problem": str(prob)}
    motion.save(tmp_path / "motion.npz")
    own, t_own = view._dancer_markers(tmp_path / "motion.npz", motion)
    prep = pipeline.prepare(load_problem(prob))

    def no_prepare(*a, **k):
        raise AssertionError("prepared again")

    monkeypatch.setattr(pipeline, "prepare", no_prepare)
    given, t_given = view._dancer_markers(tmp_path / "motion.npz", motion, prep)
    assert given.keys() == own.keys() and len(own) > 10
    np.testing.assert_array_equal(t_given, t_own)
    for name in own:
        np.testing.assert_array_equal(given[name], own[name])
    shown = view._inputs(tmp_path / "motion.npz", None, True, prep)
    assert shown[0].markers.keys() == own.keys()
