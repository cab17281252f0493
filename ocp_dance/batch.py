"""A capture library, every clip on every robot by every method (``ocp-dance batch``).

:func:`discover` reads the library: a folder of captures (``.c3d``, ``.bvh``, ``.amc``, ``.mat``;
an AMC gets the ASF of the same folder whose name is the longest prefix of its own), a glob
pattern, or a ``library.toml``: ``[defaults]`` (problem-file keys for every clip) and
``[[clip]]`` tables (problem-file keys: ``capture``, ``name``, ``rate_hz``, ``skeleton``,
``units``, ``markers``, ``start_s``, ``end_s``, ``[clip.recognition]`` ...; paths relative to the
library file). A folder's files get what the readers infer (their default rate, with its note).

:func:`run_batch` runs one job per (clip, robot, method) on **Ray**: a local Ray started for the
run with ``jobs`` CPUs, or the cluster at ``address`` (``ray start --head`` on one machine,
``ray start --address ...`` on the others). A job (:func:`run_job`) is self-contained: it is
given the capture's bytes (and the skeleton's, and a robot file's), works in a temporary folder
of its worker, and returns its row and its files' bytes; the driver writes them under
``OUT/<clip>/<robot>/<method>/``, ``row.json`` last. So a worker needs only the installed package
(and, for the OCP, its compile cache, built once per worker machine in ``~/.cache/ocp-dance``).

* **Resumable:** a job whose ``row.json`` holds the same key (a hash of the capture's and the
  skeleton's bytes, the clip's settings, the robot, the method, ``--simulate``, the exports and
  the package version) is skipped; ``force`` re-runs it. A job that ended by its worker dying is
  re-run; one over the time limit is re-run when the limit is larger.
* **Isolated:** a bad file, a failed method, a worker that dies, the time limit: a row with its
  reason; the run goes on. Rows reach the disk as jobs end; an interrupted driver (Ctrl-C, killed)
  loses only the jobs in flight, and the next run's index is complete again.

:func:`write_index` writes ``OUT/index.json`` (``ocp-dance/batch-index@1``), ``index.md``,
``index.html`` (one sortable row per job, thumbnails of its ZMP figure, links to its folder,
figures and viewer page, the Ray node that ran it) and the library's figures ``outcomes.png`` and
``length_vs_time.png``.
"""

from __future__ import annotations

import glob as globmod
import hashlib
import html
import json
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from . import __version__
from .errors import InputError, OcpDanceError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["CAPTURE_SUFFIXES", "INDEX_FORMAT", "Clip", "discover", "job_key", "run_batch", "run_job", "write_index"]

CAPTURE_SUFFIXES = (".c3d", ".bvh", ".amc", ".mat")
INDEX_FORMAT = "ocp-dance/batch-index@1"
ROW_FILE = "row.json"
#: what stands for the job's folder in a worker's messages until the driver writes it
_JOB_DIR = "<job folder>"
#: the evaluator's figures a row carries (``ev.<key>`` in the index)
EVAL_KEYS = ("zmp_margin_min_m", "joint_pos_violations", "joint_vel_ratio_max", "torque_ratio_max",
             "self_collision_min_m", "support_slip_max_m", "landing_err_max_m", "switch_timing_err_max_s",
             "squat_depth_err_max_m", "zmp_undefined_in_contact")
SIM_MODES = ("open_loop", "stabilizer")


@dataclass
class Clip:
    """One capture of a library: its name, its problem-file keys (``capture`` and ``skeleton``
    absolute), where it was listed, and why it cannot run (None when it can)."""

    name: str
    raw: dict[str, Any]
    source: str
    error: str | None = None
    notes: list[str] = field(default_factory=list)


def _asf_for(amc: Path) -> Path | None:
    best = None
    for asf in amc.parent.glob("*.asf"):
        if amc.stem.startswith(asf.stem) and (best is None or len(asf.stem) > len(best.stem)):
            best = asf
    return best


def _clip_of_file(f: Path, source: str) -> Clip:
    raw: dict[str, Any] = {"capture": str(f.resolve()), "name": f.stem}
    clip = Clip(f.stem, raw, source)
    if f.suffix.lower() == ".amc":
        asf = _asf_for(f)
        if asf is None:
            clip.error = f"{f}: skeleton: no ASF in {f.parent} whose name starts the AMC's"
        else:
            raw["skeleton"] = str(asf.resolve())
            clip.notes.append(f"skeleton {asf.name} (matched by prefix)")
    return clip


def discover(library: str | Path) -> list[Clip]:
    """The clips of ``library`` (module docstring), in a stable order; names are unique.

    Raises:
        InputError: no such folder or file, nothing matched, a library file that is not valid.
    """
    lib = str(library)
    p = Path(lib)
    if p.is_dir():
        files = sorted(f for f in p.iterdir() if f.is_file() and f.suffix.lower() in CAPTURE_SUFFIXES)
        clips = [_clip_of_file(f, str(p)) for f in files]
    elif p.suffix == ".toml" and p.is_file():
        clips = _library_toml(p)
    elif any(c in lib for c in "*?["):
        files = sorted(Path(f) for f in globmod.glob(lib) if Path(f).is_file()
                       and Path(f).suffix.lower() in CAPTURE_SUFFIXES)
        clips = [_clip_of_file(f, lib) for f in files]
    else:
        raise InputError(lib, "", "expected a folder of captures, a glob pattern or a library.toml")
    if not clips:
        raise InputError(lib, "", f"no captures ({', '.join(CAPTURE_SUFFIXES)}) found")
    seen: dict[str, int] = {}
    for c in clips:  # unique names: a second "walk" becomes "walk_2"
        n = seen.get(c.name, 0) + 1
        seen[c.name] = n
        if n > 1:
            c.name = f"{c.name}_{n}"
            c.raw["name"] = c.name
    return clips


def _library_toml(p: Path) -> list[Clip]:
    from .problem import TABLES, TOP

    try:
        raw = tomllib.loads(p.read_text())
    except OSError as e:
        raise InputError(p, "", f"cannot read ({e.strerror})") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(p, "", f"expected TOML ({e})") from None
    bad = sorted(set(raw) - {"defaults", "clip"})
    if bad:
        raise InputError(p, ", ".join(bad), "unknown key(s); expected [defaults] and [[clip]] tables")
    defaults = raw.get("defaults", {})
    entries = raw.get("clip", [])
    if not isinstance(defaults, dict) or not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise InputError(p, "clip", "expected a [defaults] table and [[clip]] tables")
    clips = []
    for i, e in enumerate(entries):
        merged = {**defaults, **e}
        for tname in TABLES:  # tables merge key by key
            if isinstance(defaults.get(tname), dict) and isinstance(e.get(tname), dict):
                merged[tname] = {**defaults[tname], **e[tname]}
        unknown = sorted(set(merged) - TOP - TABLES)
        if unknown:
            raise InputError(p, f"clip[{i}].{', '.join(unknown)}", "unknown key(s) of a problem file")
        if "capture" not in merged or not isinstance(merged["capture"], str):
            raise InputError(p, f"clip[{i}].capture", "missing: the capture file's path")
        cap = Path(merged["capture"])
        cap = cap if cap.is_absolute() else p.parent / cap
        merged["capture"] = str(cap.resolve())
        if isinstance(merged.get("skeleton"), str):
            sk = Path(merged["skeleton"])
            merged["skeleton"] = str((sk if sk.is_absolute() else p.parent / sk).resolve())
        elif cap.suffix.lower() == ".amc":
            asf = _asf_for(cap)
            if asf is not None:
                merged["skeleton"] = str(asf.resolve())
        name = str(merged.get("name", cap.stem))
        merged["name"] = name
        clip = Clip(name, merged, f"{p} clip[{i}]")
        if not cap.is_file():
            clip.error = f"{p}: clip[{i}].capture: file {cap} does not exist"
        clips.append(clip)
    return clips


# ------------------------------------------------------------------------------------- jobs


def _file_hash(path: str | None) -> str | None:
    if not path:
        return None
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _robot_file(robot: str) -> Path | None:
    p = Path(robot)
    return p if p.suffix == ".toml" and p.is_file() else None


def job_key(clip: Clip, robot: str, method: str, simulate: bool, export: tuple[str, ...]) -> str:
    """The hash that says a job's result is for these inputs (module docstring)."""
    settings = {k: v for k, v in clip.raw.items() if k not in ("capture", "skeleton")}
    rf = _robot_file(robot)
    blob = json.dumps({"capture": _file_hash(clip.raw.get("capture")) if not clip.error else None,
                       "skeleton": _file_hash(clip.raw.get("skeleton")) if not clip.error else None,
                       "settings": settings, "robot": robot, "robot_file": _file_hash(str(rf)) if rf else None,
                       "method": method, "simulate": bool(simulate), "export": sorted(export),
                       "version": __version__}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def _robot_label(robot: str) -> str:
    rf = _robot_file(robot)
    return rf.stem if rf else robot


def _base_row(spec: dict) -> dict:
    return {"clip": spec["clip"], "robot": spec["robot_label"], "method": spec["method"], "key": spec["key"],
            "status": "failed", "reason": None, "transient": False, "timeout_s": spec.get("timeout_s"),
            "source": spec.get("source"), "notes": list(spec.get("notes", ()))}


def _metrics_row(row: dict, run, prep) -> None:
    rep = run.report or {}
    row["recognition"] = prep.recognition.tasks.counts()
    row["recognition_warnings"] = list(prep.recognition.warnings)
    row["duration_s"] = float(prep.upper_t[-1] - prep.upper_t[0]) if len(prep.upper_t) else None
    row["generation_s"] = run.timings.get("generation_s")
    row["total_s"] = run.timings.get("total_s")
    ev = rep.get("evaluation") or {}
    row["ev"] = {k: ev.get(k) for k in EVAL_KEYS}
    if run.method == "ocp":
        row["iterations"] = rep.get("iterations")


def run_job(spec: dict, blobs: dict[str, bytes]) -> dict:
    """One (clip, robot, method) in a temporary folder of this process: recognition, the method,
    the evaluator, with ``spec["simulate"]`` both MuJoCo executions, the figures, the viewer page
    and the exports. Never raises for the clip's sake: the row says what failed.

    Args:
        spec: ``clip``, ``raw`` (the clip's problem-file keys; ``capture`` / ``skeleton`` / a robot
            file are file names in ``blobs``), ``robot``, ``robot_label``, ``method``, ``simulate``,
            ``export`` (formats), ``key``, ``library``.
        blobs: file name -> bytes (the capture, its skeleton, a robot TOML).

    Returns:
        ``{"row": dict, "files": {relative path: bytes}}``.
    """
    os.environ["OCP_DANCE_THREADS"] = os.environ.get("OCP_DANCE_JOB_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    row = _base_row(spec)
    row["node"] = _where()
    t_all = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix="ocp-dance-job-"))
    try:
        for name, data in blobs.items():
            (tmp / name).write_bytes(data)
        raw = dict(spec["raw"])
        for k in ("capture", "skeleton"):
            if k in raw:
                raw[k] = str(tmp / raw[k])
        raw["robot"] = str(tmp / spec["robot_blob"]) if spec.get("robot_blob") else spec["robot"]
        out = tmp / "out"
        out.mkdir()
        try:
            _job_body(spec, raw, out, row)
        except OcpDanceError as e:
            row["status"], row["reason"] = "failed", str(e)
        except Exception as e:  # noqa: BLE001 - the row says it; the batch goes on
            row["status"], row["reason"] = "failed", f"{type(e).__name__}: {e}"
        row["wall_s"] = time.perf_counter() - t_all
        if row.get("reason"):  # the job's files are written into its folder of OUT by the driver
            row["reason"] = row["reason"].replace(str(out), _JOB_DIR)
        files = {str(f.relative_to(out)): f.read_bytes() for f in sorted(out.rglob("*")) if f.is_file()}
        return {"row": row, "files": files}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _where() -> dict:
    """Where this job runs: the host, the process and, inside a Ray task, the Ray node (its id and
    address: two nodes on one machine share a host name but not a node id)."""
    import socket

    where: dict[str, Any] = {"host": socket.gethostname(), "pid": os.getpid(), "node_id": None, "node_ip": None}
    try:
        import ray

        if ray.is_initialized():
            where["node_id"] = ray.get_runtime_context().get_node_id()
            where["node_ip"] = ray.util.get_node_ip_address()
    except Exception:  # noqa: BLE001 - outside Ray, or an older Ray: the host says enough
        pass
    return where


def _job_body(spec: dict, raw: dict, out: Path, row: dict) -> None:
    from .compare import simulate_mode, write_figures
    from .pipeline import prepare
    from .problem import problem_from_table
    from .runs import run_method

    prob = problem_from_table(raw, Path(spec["library"]), base=out.parent)
    prep = prepare(prob)
    run = run_method(spec["method"], prob, out, prep=prep, progress=None)
    _metrics_row(row, run, prep)
    if not run.ok:
        row["status"], row["reason"] = "failed", run.error
        reach = [w for w in row["recognition_warnings"] if "flight" in w or "outside the paper's target class" in w]
        if reach:  # why the dance may be beyond the method: what recognition saw
            row["reason"] = f"{run.error}; recognition: {reach[0][:200]}"
        return
    row["status"] = "ok"
    sims: dict = {}
    if spec["simulate"]:
        row["sim"] = {}
        for mode in SIM_MODES:
            rep = simulate_mode(run.motion, prep.robot, mode)
            sims[mode] = rep
            row["sim"][mode] = {"completed": bool(rep.completed), "fall_t_s": rep.fall_t_s,
                                "fall_reason": rep.fall_reason or None, "slip_max_m": rep.slip_max_m,
                                "spin_max_rad": rep.spin_max_rad}
        if not all(v["completed"] for v in row["sim"].values()):
            row["status"] = "fell"
            fell = [f"{m.replace('_', ' ')} at {v['fall_t_s']:.2f} s ({v['fall_reason']})"
                    for m, v in row["sim"].items() if not v["completed"]]
            row["reason"] = "fell in MuJoCo: " + "; ".join(fell)
    write_figures(out, prep, {spec["method"]: run}, {spec["method"]: sims})
    from .viz.view import write_html

    write_html(out / "motion.npz", out / "viewer.html")
    if spec.get("export"):
        from .export import export

        ext = {"csv": "motion_export.csv", "npz": "motion_export.npz", "mjcf": "motion_export.xml"}
        for fmt in spec["export"]:
            export(run.motion, prep.robot, fmt, out / ext[fmt], motion_path="motion.npz")


# ------------------------------------------------------------------------------------ driver


def _job_dir(out: Path, clip: str, robot: str, method: str) -> Path:
    return out / clip / robot / method


def _read_row(d: Path) -> dict | None:
    try:
        row = json.loads((d / ROW_FILE).read_text())
        return row if isinstance(row, dict) else None
    except (OSError, json.JSONDecodeError):
        return None


def _done(row: dict | None, key: str, timeout_s: float | None) -> bool:
    if row is None or row.get("key") != key or row.get("transient"):
        return False
    if row.get("status") == "timeout":  # re-run under a larger limit
        old = row.get("timeout_s")
        return not (timeout_s is None or (old is not None and timeout_s > old))
    return True


def _store(out: Path, result: dict) -> dict:
    """Write a job's files into its folder, replacing an earlier run's: staged in a sibling
    folder (``row.json`` last), then renamed into place."""
    from .runs import write_json

    row = result["row"]
    d = _job_dir(out, row["clip"], row["robot"], row["method"])
    if row.get("reason"):
        row["reason"] = row["reason"].replace(_JOB_DIR, str(d))
    d.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{d.name}.new.", dir=d.parent))
    for rel, data in result["files"].items():
        f = staging / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_bytes(data)
    row["files"] = sorted(result["files"])
    write_json(staging / ROW_FILE, row)
    old = None
    if d.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{d.name}.old.", dir=d.parent))
        os.replace(d, old / d.name)
    os.replace(staging, d)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return row


def _fail_row(spec: dict, status: str, reason: str, transient: bool = False) -> dict:
    row = _base_row(spec)
    row.update(status=status, reason=reason, transient=transient)
    return row


def _blobs(clip: Clip, robot: str) -> tuple[dict, dict[str, bytes], str | None]:
    raw = dict(clip.raw)
    blobs = {}
    for k in ("capture", "skeleton"):
        if raw.get(k):
            name = ("capture_" if k == "capture" else "skeleton_") + Path(raw[k]).name
            blobs[name] = Path(raw[k]).read_bytes()
            raw[k] = name
    rf = _robot_file(robot)
    robot_blob = None
    if rf is not None:
        robot_blob = "robot_" + rf.name
        blobs[robot_blob] = rf.read_bytes()
    return raw, blobs, robot_blob


def run_batch(library: str | Path, out: str | Path, robots: list[str], methods: list[str], simulate: bool = False,
              address: str | None = None, jobs: int | None = None, timeout_s: float | None = None,
              force: bool = False, export: tuple[str, ...] = (), progress: bool = True,
              say: Callable[[str], None] = print) -> list[dict]:
    """Run every (clip, robot, method) of ``library`` on Ray (module docstring); write the index.

    Returns the rows of this run's jobs (done now, or skipped as done before).

    Raises:
        InputError: a bad library, robot, method or export format; KeyboardInterrupt after
            writing the index of what is done.
    """
    import ray

    from .export import FORMATS
    from .robots import list_robots
    from .runs import METHODS
    from .util import cpu_count

    out = Path(out)
    for m in methods:
        if m not in METHODS:
            raise InputError("--method", "", f"expected ocp, baseline or both, got {m!r}")
    known = set(list_robots())
    for r in robots:
        if r not in known and _robot_file(r) is None:
            raise InputError("--robot", "", f"expected registry robots ({', '.join(sorted(known))}) or robot TOML "
                                            f"files, got {r!r}")
    for f in export:
        if f not in FORMATS:
            raise InputError("--export", "", f"expected some of {', '.join(FORMATS)}, got {f!r}")
    if timeout_s is not None and not timeout_s > 0:
        raise InputError("--timeout-s", "", f"expected a time > 0 [s], got {timeout_s}")
    clips = discover(library)
    if address:
        _check_address(address)
    out.mkdir(parents=True, exist_ok=True)
    specs, rows = [], {}
    for clip in clips:
        for robot in robots:
            for method in methods:
                key = job_key(clip, robot, method, simulate, tuple(export))
                spec = {"clip": clip.name, "robot": robot, "robot_label": _robot_label(robot), "method": method,
                        "simulate": bool(simulate), "export": list(export), "key": key, "timeout_s": timeout_s,
                        "library": str(library), "source": clip.source, "notes": clip.notes}
                ident = (clip.name, spec["robot_label"], method)
                old = _read_row(_job_dir(out, *ident))
                if not force and _done(old, key, timeout_s):
                    rows[ident] = {**old, "skipped": True}
                elif clip.error:
                    rows[ident] = _store(out, {"row": _fail_row(spec, "failed", clip.error), "files": {}})
                else:
                    specs.append((ident, spec, clip))
    say(f"batch: {len(clips)} clip(s) x {len(robots)} robot(s) x {len(methods)} method(s): "
        f"{len(specs)} to run, {len(rows)} done before or not runnable")
    if specs:
        _run_on_ray(ray, specs, rows, out, address, jobs or cpu_count(), timeout_s, progress, say)
    all_rows = [rows[(c.name, _robot_label(r), m)] for c in clips for r in robots for m in methods
                if (c.name, _robot_label(r), m) in rows]
    write_index(out, all_rows)
    n = {s: sum(1 for r in all_rows if r.get("status") == s) for s in ("ok", "fell", "failed", "timeout")}
    say(f"batch: {n['ok']} ok, {n['fell']} fell in MuJoCo, {n['failed']} failed, {n['timeout']} over the time limit "
        f"({sum(1 for r in all_rows if r.get('skipped'))} skipped as done); index: {out / 'index.html'}")
    return all_rows


def _check_address(address: str) -> None:
    """A ``host:port`` that nothing answers is a one-line error now (Ray itself would retry for
    minutes). Other forms (``auto``, ``ray://...``) are Ray's to judge."""
    import socket

    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or "/" in host:
        return
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=5.0).close()
    except OSError as e:
        raise InputError("--address", "", f"no Ray cluster answers at {address} ({e.strerror or e}); start one "
                                          f"with `ray start --head --port {port}`") from None


def _run_on_ray(ray, specs, rows, out, address, jobs, timeout_s, progress, say) -> None:
    from tqdm import tqdm

    started_here = not ray.is_initialized()
    if started_here:
        kw = {"address": address} if address else {"num_cpus": int(jobs)}
        try:
            ray.init(include_dashboard=False, log_to_driver=False, ignore_reinit_error=True, **kw)
        except ConnectionError as e:  # Ray's AuthenticationError is one too
            raise InputError("--address" if address else "ray", "", "cannot start or join Ray: "
                             + " ".join(str(e).split())[:400]) from None
    task = ray.remote(num_cpus=1, max_retries=0)(run_job)
    slots = max(1, int(ray.cluster_resources().get("CPU", jobs)))
    queue = list(specs)
    inflight: dict = {}  # ref -> (ident, spec, t_submit)
    bar = tqdm(total=len(specs), unit="job", disable=not progress, dynamic_ncols=True)
    n_fail = 0
    try:
        while queue or inflight:
            while queue and len(inflight) < slots:
                ident, spec, clip = queue.pop(0)
                raw, blobs, robot_blob = _blobs(clip, spec["robot"])
                ref = task.remote({**spec, "raw": raw, "robot_blob": robot_blob}, blobs)
                inflight[ref] = (ident, spec, time.monotonic())
            ready, _ = ray.wait(list(inflight), num_returns=1, timeout=1.0)
            now = time.monotonic()
            for ref in list(inflight):
                ident, spec, t0 = inflight[ref]
                if ref in ready:
                    try:
                        result = ray.get(ref)
                    except ray.exceptions.TaskCancelledError:
                        result = {"row": _fail_row(spec, "timeout", f"over the time limit of {timeout_s:g} s"),
                                  "files": {}}
                    except (ray.exceptions.WorkerCrashedError, ray.exceptions.RayTaskError,
                            ray.exceptions.RayError) as e:
                        result = {"row": _fail_row(spec, "failed", "worker died: " + " ".join(str(e).split())[:300],
                                                   transient=True), "files": {}}
                    del inflight[ref]
                    rows[ident] = _store(out, result)
                    n_fail += rows[ident]["status"] != "ok"
                    bar.update(1)
                elif timeout_s is not None and now - t0 > timeout_s:
                    ray.cancel(ref, force=True)  # its worker is killed
                    timeout_row = _fail_row(spec, "timeout", f"over the time limit of {timeout_s:g} s")
                    rows[ident] = _store(out, {"row": timeout_row, "files": {}})
                    del inflight[ref]
                    n_fail += 1
                    bar.update(1)
            bar.set_postfix(done=bar.n - n_fail, failed=n_fail, running=len(inflight), refresh=False)
    except KeyboardInterrupt:
        for ref in inflight:
            ray.cancel(ref, force=True)
        bar.close()
        done = [r for r in rows.values()]
        write_index(out, sorted(done, key=lambda r: (r["clip"], r["robot"], r["method"])))
        say(f"batch: interrupted; {len(inflight)} job(s) in flight dropped, {len(queue)} not started; "
            f"the index lists what is done")
        raise
    finally:
        bar.close()
        if started_here:
            ray.shutdown()


# ------------------------------------------------------------------------------------- index


def _fmt(v, scale: float = 1.0, digits: int = 1) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        return f"{v * scale:.{digits}f}"
    return str(v)


#: index columns: (title, getter, unit)
def _columns():
    def ev(k, s=1.0, d=1):
        return lambda r: _fmt((r.get("ev") or {}).get(k), s, d)

    def sim(mode):
        def get(r):
            s = (r.get("sim") or {}).get(mode)
            if not s:
                return ""
            return "completed" if s["completed"] else f"fell {s['fall_t_s']:.2f} s"
        return get

    def slip(r):
        s = r.get("sim") or {}
        v = [x.get("slip_max_m") for x in s.values() if x.get("slip_max_m") is not None]
        return _fmt(max(v), 1e3) if v else ""

    def node(r):  # the Ray node's id (shortened) and host; empty for a job that never ran
        w = r.get("node") or {}
        return " ".join(x for x in ((w.get("node_id") or "")[:8], w.get("host") or "") if x)

    def rec(r):
        c = r.get("recognition") or {}
        return " ".join(f"{k} {v}" for k, v in c.items()) if c else ""

    return [("clip", lambda r: r["clip"], ""), ("robot", lambda r: r["robot"], ""), ("method", lambda r: r["method"], ""),
            ("status", lambda r: r.get("status", ""), ""), ("reason", lambda r: (r.get("reason") or "")[:160], ""),
            ("tasks", rec, ""), ("warnings", lambda r: str(len(r.get("recognition_warnings") or [])), ""),
            ("length", lambda r: _fmt(r.get("duration_s")), "s"), ("solve", lambda r: _fmt(r.get("total_s")), "s"),
            ("ZMP margin", ev("zmp_margin_min_m", 1e3), "mm"), ("joint violations", ev("joint_pos_violations", 1, 0), ""),
            ("velocity ratio", ev("joint_vel_ratio_max", 1, 2), ""), ("torque ratio", ev("torque_ratio_max", 1, 2), ""),
            ("landing err", ev("landing_err_max_m", 1e3), "mm"), ("timing err", ev("switch_timing_err_max_s", 1e3), "ms"),
            ("squat err", ev("squat_depth_err_max_m", 1e3), "mm"), ("open loop", sim("open_loop"), ""),
            ("stabilizer", sim("stabilizer"), ""), ("MuJoCo slip", slip, "mm"), ("node", node, "")]


def write_index(out: str | Path, rows: list[dict]) -> dict[str, Path]:
    """``index.json``, ``index.md``, ``index.html``, ``outcomes.png`` and ``length_vs_time.png`` in
    ``out`` for ``rows`` (module docstring); returns name -> path."""
    from .runs import write_atomic, write_json

    out = Path(out)
    files = {"json": out / "index.json", "md": out / "index.md", "html": out / "index.html",
             "outcomes": out / "outcomes.png", "length_vs_time": out / "length_vs_time.png"}
    counts: dict[str, int] = {}
    for r in rows:
        counts[r.get("status", "?")] = counts.get(r.get("status", "?"), 0) + 1
    nodes: dict[str, int] = {}  # jobs per Ray node (or host, outside Ray) that ran them
    for r in rows:
        w = r.get("node") or {}
        n = w.get("node_id") or w.get("host")
        if n:
            nodes[n] = nodes.get(n, 0) + 1
    write_json(files["json"], {"format": INDEX_FORMAT, "version": __version__, "counts": counts, "nodes": nodes,
                               "rows": rows})
    cols = _columns()
    head = [f"{t} [{u}]" if u else t for t, _, u in cols]
    md = ["# Batch results", "", ", ".join(f"{k}: {v}" for k, v in sorted(counts.items())), "",
          "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [g(r).replace("|", "/") for _, g, _ in cols]
        cells[0] = f"[{cells[0]}]({r['clip']}/{r['robot']}/{r['method']}/)"
        md.append("| " + " | ".join(cells) + " |")
    write_atomic(files["md"], lambda p: p.write_text("\n".join(md) + "\n"))
    write_atomic(files["html"], lambda p: p.write_text(_html(rows, cols, head, counts)))
    _figures(rows, files)
    return files


def _html(rows, cols, head, counts) -> str:
    e = html.escape
    trs = []
    for r in rows:
        d = f"{r['clip']}/{r['robot']}/{r['method']}"
        have = set(r.get("files") or [])
        thumb = (f'<a href="{e(d)}/zmp.png"><img src="{e(d)}/zmp.png" alt="ZMP of {e(r["clip"])}" width="160"></a>'
                 if "zmp.png" in have else "")
        links = " ".join(f'<a href="{e(d)}/{f}">{t}</a>' for f, t in (("trajectories.png", "trajectories"),
                                                                        ("timeline.png", "timeline"),
                                                                        ("viewer.html", "viewer")) if f in have)
        tds = []
        for i, (_, g, _) in enumerate(cols):
            v = g(r)
            tds.append(f'<td><a href="{e(d)}/">{e(v)}</a></td>' if i == 0 else f'<td class="{e(r.get("status", ""))}"'
                       f'>{e(v)}</td>' if cols[i][0] == "status" else f"<td>{e(v)}</td>")
        trs.append(f"<tr>{''.join(tds)}<td>{thumb}</td><td>{links}</td></tr>")
    ths = "".join(f'<th onclick="sortBy({i})">{e(h)}</th>' for i, h in enumerate(head))
    summary = ", ".join(f"{e(k)}: {v}" for k, v in sorted(counts.items()))
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>ocp-dance batch results</title>
<style>
body {{ font-family: sans-serif; margin: 1em; }}
table {{ border-collapse: collapse; font-size: 13px; }}
th, td {{ border: 1px solid #ccc; padding: 3px 6px; vertical-align: top; }}
th {{ background: #eee; cursor: pointer; position: sticky; top: 0; }}
td.ok {{ background: #d9f2d9; }} td.failed, td.timeout {{ background: #f7d4d4; }} td.fell {{ background: #fbe9c6; }}
</style></head><body>
<h1>Batch results</h1>
<p id="summary">{summary} &mdash; click a column's title to sort.</p>
<p><img src="outcomes.png" alt="outcomes" height="260"> <img src="length_vs_time.png" alt="length vs time" height="260"></p>
<table id="rows"><thead><tr>{ths}<th>ZMP</th><th>figures</th></tr></thead>
<tbody>
{chr(10).join(trs)}
</tbody></table>
<script>
var dir = {{}};
function sortBy(c) {{
  var tb = document.querySelector('#rows tbody');
  var rs = Array.from(tb.rows);
  dir[c] = -(dir[c] || -1);
  rs.sort(function (a, b) {{
    var x = a.cells[c].innerText, y = b.cells[c].innerText;
    var nx = parseFloat(x), ny = parseFloat(y);
    var r = (!isNaN(nx) && !isNaN(ny)) ? nx - ny : x.localeCompare(y);
    return dir[c] * r;
  }});
  rs.forEach(function (r) {{ tb.appendChild(r); }});
}}
</script>
</body></html>
"""


def _figures(rows: list[dict], files: dict[str, Path]) -> None:
    from .runs import write_atomic
    from .viz.figures import _plt

    plt = _plt()
    statuses = ["ok", "fell", "failed", "timeout"]
    methods = sorted({r["method"] for r in rows}) or ["-"]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    w = 0.8 / len(methods)
    for i, m in enumerate(methods):
        ax.bar([j + i * w for j in range(len(statuses))],
               [sum(1 for r in rows if r["method"] == m and r.get("status") == s) for s in statuses], w, label=m)
    ax.set_xticks([j + 0.4 - w / 2 for j in range(len(statuses))], statuses)
    ax.set_ylabel("jobs")
    ax.set_title("outcomes per method")
    ax.legend()
    write_atomic(files["outcomes"], lambda p: fig.savefig(p, dpi=90, bbox_inches="tight", format="png"))
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for m in methods:
        pts = [(r["duration_s"], r["total_s"]) for r in rows
               if r["method"] == m and r.get("duration_s") is not None and r.get("total_s") is not None]
        if pts:
            ax.scatter(*zip(*pts), label=m)
    ax.set_xlabel("dance length [s]")
    ax.set_ylabel("generation + evaluation [s]")
    ax.set_title("dance length against solve time")
    if ax.has_data():
        ax.legend()
    write_atomic(files["length_vs_time"], lambda p: fig.savefig(p, dpi=90, bbox_inches="tight", format="png"))
    plt.close(fig)
