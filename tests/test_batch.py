"""``ocp-dance batch``: the library readers, the job keys, and a run on a local Ray: a good clip,
a corrupt one and one over the time limit each give their row; a second run does no work; a
deleted result is the only job run again; the index renders."""

import json
import shutil
import subprocess
import time

import pytest

from ocp_dance.batch import discover, job_key, run_batch
from ocp_dance.errors import InputError


@pytest.fixture(scope="module")
def synth_c3d(tmp_path_factory):
    from ocp_dance.synth import write_synthetic

    d = tmp_path_factory.mktemp("synth")
    return write_synthetic(d, seed=1)["c3d"]


def test_folder_matches_each_amc_to_its_asf_by_prefix(tmp_path):
    (tmp_path / "cmu_05.asf").write_text("x")
    (tmp_path / "cmu_05_01_walk.amc").write_text("x")
    (tmp_path / "cmu_0.asf").write_text("x")  # a shorter prefix: not the best match
    (tmp_path / "other.amc").write_text("x")
    (tmp_path / "notes.txt").write_text("x")
    clips = {c.name: c for c in discover(tmp_path)}
    assert set(clips) == {"cmu_05_01_walk", "other"}
    assert clips["cmu_05_01_walk"].raw["skeleton"].endswith("cmu_05.asf") and clips["cmu_05_01_walk"].error is None
    assert "no ASF" in clips["other"].error
    assert [c.name for c in discover(str(tmp_path / "*.amc"))] == ["cmu_05_01_walk", "other"]


def test_library_toml_merges_defaults_and_names_bad_keys(tmp_path, synth_c3d):
    lib = tmp_path / "library.toml"
    lib.write_text(f'[defaults]\nend_s = 5.0\n[defaults.recognition]\nl_step = 0.05\n\n'
                   f'[[clip]]\ncapture = "{synth_c3d}"\nname = "a"\n[clip.recognition]\nd_step = 0.3\n\n'
                   f'[[clip]]\ncapture = "missing.c3d"\n')
    a, b = discover(lib)
    assert a.raw["end_s"] == 5.0 and a.raw["recognition"] == {"l_step": 0.05, "d_step": 0.3}
    assert b.name == "missing" and "does not exist" in b.error
    lib.write_text(f'[[clip]]\ncapture = "{synth_c3d}"\nspeed = 2\n')
    with pytest.raises(InputError, match=r"clip\[0\]\.speed"):
        discover(lib)
    with pytest.raises(InputError, match="expected a folder"):
        discover(tmp_path / "nothing_here")


def test_job_key_follows_the_inputs(tmp_path, synth_c3d):
    cap = tmp_path / "c.c3d"
    shutil.copy(synth_c3d, cap)
    (clip,) = discover(str(tmp_path / "*.c3d"))
    k = job_key(clip, "talos", "ocp", False, ())
    assert k == job_key(clip, "talos", "ocp", False, ())
    assert len({k, job_key(clip, "g1", "ocp", False, ()), job_key(clip, "talos", "baseline", False, ()),
                job_key(clip, "talos", "ocp", True, ()), job_key(clip, "talos", "ocp", False, ("csv",))}) == 5
    clip.raw["end_s"] = 3.0
    assert job_key(clip, "talos", "ocp", False, ()) != k
    del clip.raw["end_s"]
    with open(cap, "ab") as fh:
        fh.write(b"\0")
    assert job_key(clip, "talos", "ocp", False, ()) != k


def test_batch_on_ray_isolates_resumes_and_indexes(tmp_path, synth_c3d):
    from ocp_dance.synth import write_synthetic

    lib = tmp_path / "library.toml"
    (tmp_path / "corrupt.c3d").write_bytes(b"not a c3d file at all")
    long_c3d = write_synthetic(tmp_path / "long", seed=2, duration_s=240.0)["c3d"]
    lib.write_text(f'[[clip]]\nname = "short"\ncapture = "{synth_c3d}"\nend_s = 3.0\n\n'
                   f'[[clip]]\nname = "corrupt"\ncapture = "corrupt.c3d"\n\n'
                   f'[[clip]]\nname = "long"\ncapture = "{long_c3d}"\n')
    out = tmp_path / "out"
    # the long clip (4 min of dance: minutes of baseline on any machine) cannot finish in 60 s; the
    # short one (3 s: about 16 s here) can, with room for a loaded machine
    rows = run_batch(lib, out, ["talos"], ["baseline"], jobs=2, timeout_s=60.0, export=("csv",), progress=False,
                     say=lambda s: None)
    by = {r["clip"]: r for r in rows}
    assert by["short"]["status"] == "ok", by["short"]
    assert by["short"]["ev"]["zmp_margin_min_m"] is not None and by["short"]["recognition"]["STEP"] > 0
    assert by["corrupt"]["status"] == "failed" and "corrupt" in by["corrupt"]["reason"]
    assert by["long"]["status"] == "timeout" and "60" in by["long"]["reason"]
    index = json.loads((out / "index.json").read_text())
    assert index["counts"] == {"ok": 1, "failed": 1, "timeout": 1} and len(index["rows"]) == 3
    assert (out / "short" / "talos" / "baseline" / "motion.npz").is_file()
    assert json.loads((out / "short" / "talos" / "baseline" / "motion_export.csv.json").read_text())["robot"] == "talos"
    html = (out / "index.html").read_text()
    assert "short/talos/baseline/zmp.png" in html and "sortBy" in html
    # the same run again: nothing runs (the time limit is the same)
    t0 = time.perf_counter()
    again = run_batch(lib, out, ["talos"], ["baseline"], jobs=2, timeout_s=60.0, export=("csv",), progress=False,
                      say=lambda s: None)
    assert all(r.get("skipped") for r in again) and time.perf_counter() - t0 < 30
    # one result deleted: only that job runs
    shutil.rmtree(out / "corrupt")
    third = run_batch(lib, out, ["talos"], ["baseline"], jobs=2, timeout_s=60.0, export=("csv",), progress=False,
                      say=lambda s: None)
    assert [r["clip"] for r in third if not r.get("skipped")] == ["corrupt"]
    assert json.loads((out / "index.json").read_text())["counts"] == {"ok": 1, "failed": 1, "timeout": 1}


def test_index_renders_in_headless_chromium(tmp_path):
    from ocp_dance.batch import write_index

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("no chromium on this machine")
    rows = [{"clip": "a", "robot": "talos", "method": "ocp", "status": "ok", "reason": None, "duration_s": 8.0,
             "total_s": 30.0, "ev": {"zmp_margin_min_m": 0.05}, "files": []},
            {"clip": "b", "robot": "g1", "method": "ocp", "status": "failed", "reason": "flight phases", "files": []}]
    files = write_index(tmp_path, rows)
    shot = tmp_path / "shot.png"
    p = subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", f"--screenshot={shot}",
                        "--window-size=1200,800", files["html"].as_uri()], capture_output=True, text=True, timeout=120)
    assert shot.is_file() and shot.stat().st_size > 5000, p.stderr[-500:]
    dom = subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--dump-dom", files["html"].as_uri()],
                         capture_output=True, text=True, timeout=120).stdout
    assert "flight phases" in dom and dom.count("<tr>") == 3


def test_bad_batch_requests_are_one_line_errors_and_write_nothing(tmp_path, synth_c3d):
    import sys

    lib = tmp_path / "library.toml"
    lib.write_text(f'[[clip]]\ncapture = "{synth_c3d}"\n')
    out = tmp_path / "out"
    for extra, field in ((["--robot", "romeo"], "--robot"), (["--export", "bvh"], "--export"),
                         (["--timeout-s", "0"], "--timeout-s"), (["--address", f"127.0.0.1:{_free_port()}"], "--address")):
        p = subprocess.run([sys.executable, "-m", "ocp_dance.cli", "batch", str(lib), "--out", str(out), *extra],
                           capture_output=True, text=True)
        assert p.returncode == 2 and p.stderr.count("\n") == 1 and field in p.stderr, p.stderr
    p = subprocess.run([sys.executable, "-m", "ocp_dance.cli", "batch", str(tmp_path / "none"), "--out", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "expected a folder of captures" in p.stderr
    assert not out.exists()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray_processes(marker: str) -> list:
    import psutil

    found = []
    for p in psutil.process_iter(["cmdline"]):
        try:
            if any(marker in a for a in (p.info["cmdline"] or [])):
                found.append(p)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            pass
    return found


@pytest.fixture
def two_node_cluster():
    """A Ray cluster of two nodes on this machine, each with one CPU: ``ray start --head`` and a
    second ``ray start --address`` (both ``--block``, in their own sessions); stopped after the
    test, and every process of the cluster checked gone."""
    import os
    import secrets
    import signal
    import sys
    import tempfile
    from pathlib import Path

    ray_cli = str(Path(sys.executable).parent / "ray")
    temp = tempfile.mkdtemp(prefix="ocpd-ray-", dir="/tmp")  # short: Ray's socket paths must fit
    port = _free_port()
    address = f"127.0.0.1:{port}"
    # Ray 2.5x+ starts clusters with token authentication: one token for the nodes and the driver
    token = Path(temp) / "auth_token"
    token.write_text(secrets.token_hex(32))
    os.environ["RAY_AUTH_TOKEN_PATH"] = str(token)  # inherited by the nodes, the probe and the batch
    common = ["--num-cpus=1", "--block", "--disable-usage-stats", "--node-ip-address=127.0.0.1"]
    logs = open(Path(temp) / "ray_start.log", "w")
    procs = [subprocess.Popen([ray_cli, "start", "--head", f"--port={port}", "--include-dashboard=false",
                               f"--temp-dir={temp}", *common], stdout=logs, stderr=subprocess.STDOUT,
                              start_new_session=True)]
    try:
        probe = ("import ray,sys; ray.init(address=sys.argv[1], log_to_driver=False); "
                 "print(sum(1 for n in ray.nodes() if n['Alive']))")
        for i in range(2):
            if i == 1:
                procs.append(subprocess.Popen([ray_cli, "start", f"--address={address}", *common], stdout=logs,
                                              stderr=subprocess.STDOUT, start_new_session=True))
            t0 = time.monotonic()
            while True:
                p = subprocess.run([sys.executable, "-c", probe, address], capture_output=True, text=True, timeout=120)
                if p.returncode == 0 and p.stdout.strip() == str(i + 1):
                    break
                assert time.monotonic() - t0 < 120, f"the Ray cluster did not reach {i + 1} node(s): {p.stderr[-800:]}"
                time.sleep(1.0)
        yield address
    finally:
        for pr in reversed(procs):  # `ray start --block` stops its node's processes on SIGTERM
            if pr.poll() is None:
                pr.send_signal(signal.SIGTERM)
        for pr in procs:
            try:
                pr.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(pr.pid, signal.SIGKILL)
        logs.close()
        t0 = time.monotonic()
        while _ray_processes(temp) and time.monotonic() - t0 < 30:
            time.sleep(0.5)
        left = _ray_processes(temp)
        for p in left:
            p.kill()
        shutil.rmtree(temp, ignore_errors=True)
        os.environ.pop("RAY_AUTH_TOKEN_PATH", None)
        assert not left, f"Ray processes still running after the cluster stopped: {[p.pid for p in left]}"


def test_batch_spreads_its_jobs_on_a_two_node_cluster(tmp_path, synth_c3d, two_node_cluster):
    import sys

    lib = tmp_path / "library.toml"
    lib.write_text("".join(f'[[clip]]\nname = "c{i}"\ncapture = "{synth_c3d}"\nstart_s = {2.0 * i}\n'
                           f'end_s = {2.0 * i + 3.0}\n\n' for i in range(2)))
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "ocp_dance.cli", "batch", str(lib), "--out", str(out), "--robot", "talos",
                        "--method", "baseline", "--address", two_node_cluster, "--no-progress"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    index = json.loads((out / "index.json").read_text())
    assert index["counts"] == {"ok": 2}, [r.get("reason") for r in index["rows"]]
    nodes = {r["node"]["node_id"] for r in index["rows"]}
    assert len(nodes) == 2 and None not in nodes and index["nodes"] == {n: 1 for n in nodes}
    assert all(n[:8] in (out / "index.md").read_text() for n in nodes)
