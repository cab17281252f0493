"""Meshcat viewer of a Motion: the robot playing it, its ZMP and support polygon, in a browser.

``ocp-dance view DIR/motion.npz`` serves the scene live (a Meshcat server, until Ctrl-C);
``--html FILE`` writes it as one self-contained page instead (no server needed to open it).
Everything that moves is a Meshcat animation (three.js keyframe tracks at ``fps`` frames
per second of motion time, each frame the motion sample nearest to it), so the browser plays
it in real time, loops, and Meshcat's panel has play / pause / time controls.

Scene, under ``/meshcat/ROLE`` (ROLE is the motion's method, e.g. ``ocp``; the ``--compare``
motion's group is ``<method>_compare``, shifted by :data:`COMPARE_OFFSET_Y` and tinted):

* ``ROLE/robot/visuals/<geometry>``: the robot's visual meshes (Pinocchio's MeshcatVisualizer).
* ``ROLE/zmp_ref``: red sphere, the motion's desired ZMP ``zmp_ref`` on the floor.
* ``ROLE/zmp``: blue sphere, the multibody ZMP of ``q`` (:func:`ocp_dance.zmp.multibody_zmp`,
  the evaluator's computation), hidden where undefined (no positive vertical force).
* ``ROLE/support/<k>``: the support polygon of the k-th support phase (the convex hull of the
  soles in contact, as :mod:`ocp_dance.evaluate` builds it), visible during that phase. A
  phase is a run of frames with the same soles in contact, none of them moved by more than
  :data:`PHASE_MOVE_M` / :data:`PHASE_TURN_RAD`.
* ``ROLE/markers/<name>`` (``--markers``): the dancer's markers in the robot's space and time
  base: the capture scaled by the problem's scale about the dancer's initial feet midpoint
  (where :func:`ocp_dance.scale.robot_sequence` places the robot), its floor at z = 0, times
  shifted by the lead-in ``lead_s``.

The page of :func:`write_html` reads ``#t=SECONDS`` in its address (on load and on change):
it pauses the animation at that motion time (tests take screenshots that way).
"""

from __future__ import annotations

import argparse
import base64
import math
import os
import signal
import struct
import tempfile
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import meshcat
import meshcat.geometry as mg
import meshcat.transformations as tf
import numpy as np
import pinocchio as pin
import umsgpack
from meshcat.animation import Animation, AnimationClip, AnimationTrack
from meshcat.commands import SetAnimation

from ..errors import InputError, RobotNotFound
from ..motion import Motion
from ..robots.registry import Robot, build_collision_model, load_motion_robot

#: [1/s] animation frames per second of motion time (the page's and the live server's).
FPS = 30
#: [m] lateral (world y) offset of the ``--compare`` motion.
COMPARE_OFFSET_Y = 1.5
#: RGBA tint of the ``--compare`` robot.
COMPARE_COLOR = (0.35, 0.55, 0.95, 1.0)
#: A support phase ends when a sole in contact moves more than this [m] or turns more [rad].
PHASE_MOVE_M = 0.005
PHASE_TURN_RAD = 0.02
ZMP_RADIUS = 0.025  # [m]
MARKER_RADIUS = 0.015  # [m]
SIDES = ("left", "right")
#: three.js material settings of the ZMP and support polygon: drawn in the transparent pass
#: without depth test, so they show through the soles that cover them.
_ON_TOP = {"opacity": 0.9, "transparent": True, "depthTest": False}


@dataclass
class _Shown:
    """One motion in the scene: its node name, what it is, where it is drawn."""

    role: str
    path: Path
    motion: Motion
    robot: Robot
    offset_y: float  # [m]
    color: tuple[float, float, float, float] | None  # robot tint (None: the URDF colours)
    markers: dict[str, np.ndarray] | None = None  # name -> (N_capture, 3) [m], robot space
    marker_t: np.ndarray | None = None  # (N_capture,) [s], motion time base


# ------------------------------------------------------------------------------ inputs
def _motion_file(path: str | Path) -> Path:
    """``path`` itself, or the ``motion.npz`` inside it when it is a folder."""
    p = Path(path)
    return p / "motion.npz" if p.is_dir() else p


def _load(path: str | Path) -> tuple[Path, Motion, Robot]:
    """The Motion at ``path`` and its registry robot, checked against each other."""
    p = _motion_file(path)
    motion = Motion.load(p)
    try:
        robot = load_motion_robot(motion)
    except RobotNotFound as e:
        raise InputError(p, "robot", f"a registry robot ({', '.join(e.known)}), got {motion.robot!r}") from None
    if motion.q.shape[1] != robot.nq:
        raise InputError(p, "q", f"{robot.nq} columns for {robot.name}, got {motion.q.shape[1]}")
    if len(motion.t) < 1:
        raise InputError(p, "t", "at least one sample")
    return p, motion, robot


def _dancer_markers(path: Path, motion: Motion, prep=None) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The dancer's markers in the robot's space (name -> (N, 3) [m]) and time base (N,) [s].

    From ``prep``, the :class:`~ocp_dance.pipeline.Prepared` the motion was generated from, or
    recomputed from the problem file named in ``motion.stats["problem"]`` by
    :func:`ocp_dance.pipeline.prepare` (the scale, lead-in, floor and initial feet the
    generators used); :class:`~ocp_dance.pipeline.Prepared` holds the capture in its own
    frame, mapped by :meth:`~ocp_dance.pipeline.Prepared.robot_xy` (as
    :func:`ocp_dance.scale.robot_sequence` maps the tasks), heights scaled above the floor.
    """
    from ..pipeline import prepare
    from ..problem import load_problem

    name = motion.stats.get("problem")
    if prep is None:
        if not name:
            raise InputError(path, "stats.problem", "the problem TOML that produced the motion (written by "
                                                    "`ocp-dance solve`), needed by --markers; none recorded")
        if not Path(name).is_file():
            raise InputError(path, "stats.problem", f"problem file {name} not found (a relative path is from "
                                                    "the folder where `ocp-dance solve` ran)")
        prep = prepare(load_problem(name))
    if prep.robot.name != motion.robot:
        raise InputError(path, "stats.problem", f"problem {prep.problem.path} is for {prep.robot.name}, "
                                                f"the motion for {motion.robot}")
    floor = float(prep.recognition.floor_z)
    out = {}
    for marker, p in prep.capture.points.items():
        q = np.empty_like(p)
        q[:, :2] = prep.robot_xy(p)
        q[:, 2] = prep.scale * (p[:, 2] - floor)
        out[marker] = q
    return out, prep.capture.times + prep.lead_s


def _inputs(motion_path: str | Path, compare: str | Path | None, markers: bool, prep=None) -> list[_Shown]:
    """Load and check everything the scene shows (before any server is started); ``prep``: see
    :func:`write_html`."""
    path, motion, robot = _load(motion_path)
    shown = [_Shown(motion.method, path, motion, robot, 0.0, None)]
    if compare is not None:
        cpath, cmotion, crobot = _load(compare)
        if cmotion.robot != motion.robot:
            raise InputError(cpath, "robot", f"{motion.robot} like {path}, got {cmotion.robot!r}")
        role = cmotion.method if cmotion.method != motion.method else f"{cmotion.method}_compare"
        shown.append(_Shown(role, cpath, cmotion, crobot, COMPARE_OFFSET_Y, COMPARE_COLOR))
    if markers:  # last: without ``prep`` it runs the pipeline's preparation (seconds)
        shown[0].markers, shown[0].marker_t = _dancer_markers(path, motion, prep)
    return shown


# ------------------------------------------------------------------------------ scene
def _frame_samples(t: np.ndarray, fps: float) -> np.ndarray:
    """(K,) index of the sample nearest to each animation frame time ``t[0] + k / fps``."""
    frames = t[0] + np.arange(int(math.floor((t[-1] - t[0]) * fps + 1e-6)) + 1) / fps
    return _nearest(t, frames)


def _nearest(t: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(K,) index into the sorted ``t`` of the sample nearest to each of ``times``."""
    if len(t) == 1:
        return np.zeros(len(times), int)
    i = np.clip(np.searchsorted(t, times), 1, len(t) - 1)
    return np.where(np.abs(t[i - 1] - times) <= np.abs(t[i] - times), i - 1, i)


def _clip(tracks: list[AnimationTrack], fps: float) -> AnimationClip:
    return AnimationClip(tracks={tr.name: tr for tr in tracks}, fps=fps)


def _pose_tracks(frames: list[int], poses: list[pin.SE3]) -> list[AnimationTrack]:
    """Position and quaternion (x, y, z, w) tracks of placements, one per frame."""
    return [AnimationTrack("position", "vector3", frames, [M.translation.tolist() for M in poses]),
            AnimationTrack("quaternion", "quaternion", frames, [pin.Quaternion(M.rotation).coeffs().tolist() for M in poses])]


def _visibility_track(visible: np.ndarray) -> AnimationTrack:
    """Boolean ``visible`` track with keys only where the value changes (discrete in three.js)."""
    keys = [0] + [k for k in range(1, len(visible)) if visible[k] != visible[k - 1]]
    return AnimationTrack("visible", "boolean", keys, [bool(visible[k]) for k in keys])


def _point_tracks(points: np.ndarray) -> list[AnimationTrack]:
    """Tracks of a point (K, 3) [m] finite at some frame: its position, and where it has NaNs,
    its visibility (hidden there, its position held at the last finite one, so that three.js
    does not interpolate through a gap)."""
    ok = np.all(np.isfinite(points), axis=1)
    last = np.maximum.accumulate(np.where(ok, np.arange(len(ok)), -1))  # last finite frame so far
    held = points[np.where(last >= 0, last, int(np.argmax(ok)))]
    tracks = [AnimationTrack("position", "vector3", list(range(len(points))), held.tolist())]
    if not ok.all():
        tracks.append(_visibility_track(ok))
    return tracks


def _visual_model(robot: Robot) -> pin.GeometryModel:
    """The robot's visual GeometryModel (the URDF's ``<visual>`` meshes)."""
    return build_collision_model(robot.model, robot.urdf_path, robot.root_yaw, pin.GeometryType.VISUAL,
                                 xml=robot.urdf_xml)


def _support_phases(s: _Shown, samples: np.ndarray) -> list[tuple[int, int, np.ndarray]]:
    """[(first frame, last frame, (M, 2) CCW hull [m])] of the support phases of the frames."""
    from ..evaluate import convex_hull, planar_pose, sole_corners

    data = s.robot.model.createData()
    phases: list[tuple[int, int, np.ndarray]] = []
    start, ref = 0, None
    for k, i in enumerate(samples):
        feet = tuple(bool(c) for c in s.motion.contact[i])
        poses = np.array([planar_pose(s.robot.sole_placement(s.motion.q[i], side, data)) for side in SIDES])
        if ref is not None:
            same = ref[0] == feet and all(
                np.linalg.norm(poses[j, :2] - ref[1][j, :2]) <= PHASE_MOVE_M
                and abs(math.remainder(poses[j, 2] - ref[1][j, 2], 2 * math.pi)) <= PHASE_TURN_RAD
                for j in range(2) if feet[j])
            if same:
                continue
            phases.append((start, k - 1, ref[2]))
        start = k
        hull = (convex_hull(np.vstack([sole_corners(poses[j], s.motion.sole_size) for j in range(2) if feet[j]]))
                if any(feet) else np.zeros((0, 2)))
        ref = (feet, poses, hull)
    phases.append((start, len(samples) - 1, ref[2]))
    return [p for p in phases if len(p[2]) >= 3]


def _draw_robot(vis: meshcat.Visualizer, anim: Animation, s: _Shown, samples: np.ndarray, fps: float) -> None:
    from pinocchio.visualize import MeshcatVisualizer

    model = s.robot.model
    visual = _visual_model(s.robot)
    viz = MeshcatVisualizer(model, None, visual)
    viz.initViewer(viewer=vis)
    viz.loadViewerModel(rootNodeName=f"{s.role}/robot", visual_color=s.color)
    viz.display(s.motion.q[samples[0]])
    data, gdata = model.createData(), visual.createData()
    poses: list[list[pin.SE3]] = [[] for _ in visual.geometryObjects]
    for i in samples:
        pin.forwardKinematics(model, data, s.motion.q[i])
        pin.updateGeometryPlacements(model, data, visual, gdata)
        for g, M in enumerate(gdata.oMg):
            poses[g].append(M.copy())
    frames = list(range(len(samples)))
    for g, obj in enumerate(visual.geometryObjects):
        node = vis[viz.getViewerNodeName(obj, pin.GeometryType.VISUAL)]
        anim.clips[node.path] = _clip(_pose_tracks(frames, poses[g]), fps)


def _draw_zmp(vis: meshcat.Visualizer, anim: Animation, s: _Shown, samples: np.ndarray, fps: float) -> None:
    from ..zmp import multibody_zmp

    z = np.full((len(samples), 1), ZMP_RADIUS / 2)
    points = {"zmp_ref": (np.hstack([s.motion.zmp_ref[samples], z]), 0xE41A1C)}
    if len(s.motion.t) >= 3:
        zmp, _ = multibody_zmp(s.robot.model, s.motion.q, s.motion.dt, undefined="nan")
        points["zmp"] = (np.hstack([zmp[samples], z]), 0x377EB8)
    for name, (p, color) in points.items():
        if not np.isfinite(p).all(axis=1).any():
            continue  # never defined (no sample with a positive vertical force)
        node = vis[f"{s.role}/{name}"]
        node.set_object(mg.Sphere(ZMP_RADIUS), mg.MeshLambertMaterial(color=color, **_ON_TOP))
        node.set_property("renderOrder", 1)  # after the support polygon (three.js group order)
        anim.clips[node.path] = _clip(_point_tracks(p), fps)


def _draw_support(vis: meshcat.Visualizer, anim: Animation, s: _Shown, samples: np.ndarray, fps: float) -> None:
    material = mg.MeshBasicMaterial(color=0x4DAF4A, **{**_ON_TOP, "opacity": 0.45})
    for n, (first, last, hull) in enumerate(_support_phases(s, samples)):
        node = vis[f"{s.role}/support/{n}"]
        vertices = np.hstack([hull, np.full((len(hull), 1), 0.002)])
        faces = np.array([[0, j, j + 1] for j in range(1, len(hull) - 1)])
        node.set_object(mg.TriangularMeshGeometry(vertices, faces), material)
        visible = np.zeros(len(samples), bool)
        visible[first:last + 1] = True
        node.set_property("visible", bool(visible[0]))
        anim.clips[node.path] = _clip([_visibility_track(visible)], fps)


def _draw_markers(vis: meshcat.Visualizer, anim: Animation, s: _Shown, samples: np.ndarray, fps: float) -> None:
    idx = _nearest(s.marker_t, s.motion.t[samples])
    for name, p in s.markers.items():
        if not np.isfinite(p[idx]).all(axis=1).any():
            continue  # a marker never seen during the motion
        node = vis[f"{s.role}/markers/{name}"]
        node.set_object(mg.Sphere(MARKER_RADIUS), mg.MeshLambertMaterial(color=0xFFB000))
        anim.clips[node.path] = _clip(_point_tracks(p[idx]), fps)


def _place_camera(vis: meshcat.Visualizer, shown: list[_Shown]) -> None:
    """Aim the view: Meshcat's orbit camera looks at the world origin (three.js OrbitControls
    under Meshcat's rotated camera frame: its target cannot move), so the drawing is shifted
    to put the robots' mean horizontal position there; the camera is in front, to the right,
    3.4 root heights away horizontally and 2 up."""
    centre = np.mean([[s.motion.q[:, 0].mean(), s.motion.q[:, 1].mean() + s.offset_y] for s in shown], axis=0)
    vis.set_transform(tf.translation_matrix([-centre[0], -centre[1], 0.0]))
    h = float(shown[0].motion.q[0, 2])  # [m] the root's height scales the view
    dx, dy, dz = 2.4 * h, -2.4 * h - 0.5 * (len(shown) - 1) * COMPARE_OFFSET_Y, 2.0 * h
    vis["/Cameras/default/rotated/<object>"].set_property("position", [dx, dz, -dy])  # three.js y up


def build_scene(motion_path: str | Path, compare: str | Path | None = None, markers: bool = False,
                vis: meshcat.Visualizer | None = None, fps: float = FPS) -> meshcat.Visualizer:
    """Draw a motion (and optionally a second one, and the dancer's markers) as an animation.

    Args:
        motion_path: ``motion.npz`` or the folder holding it.
        compare: another motion of the same robot, drawn :data:`COMPARE_OFFSET_Y` further in +y
            (the robots' left at the start), tinted blue.
        markers: also draw the dancer's markers (needs the problem file in ``stats.problem``).
        vis: the Visualizer to draw into (e.g. a live server's); default: a recording one,
            whose commands the page of :func:`write_html` replays.
        fps: [1/s] animation frames per second of motion time.

    Returns:
        the Visualizer, with the animation set (playing, looping).

    Raises:
        InputError: a file is missing or not a Motion, a Motion's robot is unknown or its q
            has the wrong size, ``compare`` is of another robot, or ``markers`` has no problem.
    """
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    return _draw(vis if vis is not None else _recording_visualizer(), _inputs(motion_path, compare, markers), fps)


def _draw(vis: meshcat.Visualizer, shown: list[_Shown], fps: float) -> meshcat.Visualizer:
    """Draw the checked motions into ``vis``: each one's group (shifted by its offset) with
    its robot, ZMPs, support polygons and markers; the camera; one looping animation."""
    anim = Animation(default_framerate=fps)
    for s in shown:
        vis[s.role].set_transform(tf.translation_matrix([0.0, s.offset_y, 0.0]))
        samples = _frame_samples(s.motion.t, fps)
        _draw_robot(vis, anim, s, samples, fps)
        _draw_zmp(vis, anim, s, samples, fps)
        _draw_support(vis, anim, s, samples, fps)
        if s.markers is not None:
            _draw_markers(vis, anim, s, samples, fps)
    _place_camera(vis, shown)
    vis.window.send(SetAnimation(anim, play=True, repetitions=float("inf")))
    return vis


# ------------------------------------------------------------------------------ page
class _RecordingWindow:
    """A Meshcat window that keeps the commands sent to it (msgpack, as a server gets them).

    Stands in for meshcat's ViewerWindow: ``Visualizer.static_html()`` needs a running ZMQ
    server subprocess and replays the scene through one asynchronous ``fetch`` per command;
    the page of :func:`write_html` replays these commands in order, with no server. Floats
    are packed as float32 (half the size of float64; sub-micrometre at dance scale).
    """

    def __init__(self) -> None:
        self.commands: list[bytes] = []

    def send(self, command) -> None:
        self.commands.append(umsgpack.packb(command.lower(), force_float_precision="single"))


def _recording_visualizer() -> meshcat.Visualizer:
    """A Visualizer drawing into a :class:`_RecordingWindow` (no server, no browser)."""
    return meshcat.Visualizer(window=_RecordingWindow())


def _pack_commands(commands: list[bytes]) -> str:
    """The page's scene: base64 of the zlib-deflated ``[uint32 LE length][msgpack]`` records.

    Deflate halves the page (STL meshes and float32 tracks compress about 2:1); the browser
    inflates it with ``DecompressionStream("deflate")``.
    """
    records = b"".join(struct.pack("<I", len(c)) + c for c in commands)
    return base64.b64encode(zlib.compress(records, 6)).decode("ascii")


_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#legend {{ position: absolute; left: 8px; bottom: 8px; font: 13px sans-serif; padding: 4px 8px;
           background: rgba(255, 255, 255, 0.8); }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="legend">{legend}</div>
<script>{meshcat_js}</script>
<script type="application/x-meshcat-commands" id="meshcat-commands">{commands}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
async function loadScene() {{
  const s = atob(document.getElementById("meshcat-commands").textContent.trim());
  const packed = new Uint8Array(s.length);
  for (let i = 0; i < s.length; i++) packed[i] = s.charCodeAt(i);
  const stream = new Blob([packed]).stream().pipeThrough(new DecompressionStream("deflate"));
  const records = new Uint8Array(await new Response(stream).arrayBuffer());
  const view = new DataView(records.buffer);
  for (let off = 0; off < records.length; ) {{
    const n = view.getUint32(off, true);
    viewer.handle_command_bytearray(records.slice(off + 4, off + 4 + n));
    off += 4 + n;
  }}
}}
function seekFromHash() {{
  const m = /(?:^#|&)t=([0-9.eE+-]+)/.exec(location.hash);
  if (!m) return;
  const t = parseFloat(m[1]);
  viewer.animator.pause();
  viewer.animator.seek(t);
  viewer.animator.display_progress(t);
}}
loadScene().then(() => {{
  seekFromHash();
  window.addEventListener("hashchange", seekFromHash);
}});
</script>
</body>
</html>
"""


def _html_page(vis: meshcat.Visualizer, title: str, legend: str) -> str:
    """The self-contained page of a recording Visualizer: Meshcat's viewer and the commands."""
    js = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
    return _PAGE.format(title=title, legend=legend, meshcat_js=js.read_text(), commands=_pack_commands(vis.window.commands))


def _where(s: _Shown) -> str:
    """How to tell a motion's robot in the scene."""
    return f"{s.robot.name}, y + {s.offset_y:.1f} m, blue" if s.offset_y else f"{s.robot.name}, URDF colours"


def _legend(shown: list[_Shown]) -> str:
    """One line: which robot is which motion (HTML-escaped)."""
    from html import escape

    parts = [f"<b>{escape(s.role)}</b>: {escape(str(s.path))} ({_where(s)})" for s in shown]
    return " &middot; ".join(parts) + " &middot; ZMP: red desired, blue multibody; green: support polygon"


def write_html(motion_path: str | Path, out_path: str | Path, compare: str | Path | None = None,
               markers: bool = False, prep=None) -> Path:
    """Write the scene of :func:`build_scene` as one self-contained HTML page. With ``markers``,
    ``prep`` is the :class:`~ocp_dance.pipeline.Prepared` the motion was generated from, if the
    caller holds it (the dancer's markers are otherwise recomputed from the motion's problem
    file, which takes seconds).

    The page is written to a temporary file in the same folder, then renamed: an existing
    page is replaced only by a complete one.

    Returns:
        the page's path.

    Raises:
        InputError: as :func:`build_scene`.
    """
    shown = _inputs(motion_path, compare, markers, prep)
    vis = _draw(_recording_visualizer(), shown, FPS)
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    page = _html_page(vis, title=" vs ".join(s.role for s in shown) + f" ({shown[0].robot.name})", legend=_legend(shown))
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(page)
        os.chmod(tmp, 0o644)  # a page to share (mkstemp makes it private)
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


# ------------------------------------------------------------------------------ command line
def cmd_view(args: argparse.Namespace) -> int:
    """`view MOTION [--compare DIR2] [--markers] [--html FILE]`: write the page or serve live."""
    if args.html:
        t0 = time.perf_counter()
        out = write_html(args.motion, args.html, compare=args.compare, markers=args.markers)
        print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - t0:.1f} s", flush=True)
        return 0
    shown = _inputs(args.motion, args.compare, args.markers)
    vis = meshcat.Visualizer()
    _draw(vis, shown, FPS)
    for s in shown:
        print(f"  {s.role}: {s.path} ({_where(s)})", flush=True)
    print(f"view: {vis.url()} (Ctrl-C to stop)", flush=True)
    previous = signal.signal(signal.SIGTERM, _interrupt)  # `kill` stops the server as Ctrl-C does
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        print("view: stopped", flush=True)
    finally:
        signal.signal(signal.SIGTERM, previous)
        vis.window.server_proc.kill()
        vis.window.server_proc.wait()
    return 0


def _interrupt(signum: int, frame) -> None:
    raise KeyboardInterrupt


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``view`` sub-command to an argparse sub-parsers object; returns its parser."""
    p = subparsers.add_parser("view", help="play a motion.npz in a Meshcat scene in the browser (live, or one HTML page)")
    p.add_argument("motion", help="motion.npz, or the folder holding it")
    p.add_argument("--compare", metavar="DIR2", help=f"another motion of the same robot (folder or motion.npz), "
                                                     f"drawn {COMPARE_OFFSET_Y} m further in +y, in blue")
    p.add_argument("--markers", action="store_true",
                   help="also draw the dancer's markers in the robot's space (recomputed from the motion's problem file)")
    p.add_argument("--html", metavar="FILE", help="write a self-contained HTML page instead of serving live")
    p.set_defaults(func=cmd_view)
    return p


__all__ = ["build_scene", "cmd_view", "register", "write_html"]
