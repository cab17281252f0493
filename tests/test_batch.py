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
    lib = tmp_path / "library.toml"
    (tmp_path / "corrupt.c3d").write_bytes(b"not a c3d file at all")
    lib.write_text(f'[[clip]]\nname = "short"\ncapture = "{synth_c3d}"\nend_s = 6.0\n\n'
                   f'[[clip]]\nname = "corrupt"\ncapture = "corrupt.c3d"\n\n'
                   f'[[clip]]\nname = "long"\ncapture = "{synth_c3d}"\n')
    out = tmp_path / "out"
    # the long clip (38 s of dance) cannot finish in 25 s; the short one (6 s) can
    rows = run_batch(lib, out, ["talos"], ["baseline"], jobs=2, timeout_s=25.0, export=("csv",), progress=False,
                     say=lambda s: None)
    by = {r["clip"]: r for r in rows}
    assert by["short"]["status"] == "ok", by["short"]
    assert by["short"]["ev"]["zmp_margin_min_m"] is not None and by["short"]["recognition"]["STEP"] > 0
    assert by["corrupt"]["status"] == "failed" and "corrupt" in by["corrupt"]["reason"]
    assert by["long"]["status"] == "timeout" and "25" in by["long"]["reason"]
    index = json.loads((out / "index.json").read_text())
    assert index["counts"] == {"ok": 1, "failed": 1, "timeout": 1} and len(index["rows"]) == 3
    assert (out / "short" / "talos" / "baseline" / "motion.npz").is_file()
    assert json.loads((out / "short" / "talos" / "baseline" / "motion_export.csv.json").read_text())["robot"] == "talos"
    html = (out / "index.html").read_text()
    assert "short/talos/baseline/zmp.png" in html and "sortBy" in html
    # the same run again: nothing runs (the time limit is the same)
    t0 = time.perf_counter()
    again = run_batch(lib, out, ["talos"], ["baseline"], jobs=2, timeout_s=25.0, export=("csv",), progress=False,
                      say=lambda s: None)
    assert all(r.get("skipped") for r in again) and time.perf_counter() - t0 < 30
    # one result deleted: only that job runs
    shutil.rmtree(out / "corrupt")
    third = run_batch(lib, out, ["talos"], ["baseline"], jobs=2, timeout_s=25.0, export=("csv",), progress=False,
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
                         (["--timeout-s", "0"], "--timeout-s")):
        p = subprocess.run([sys.executable, "-m", "ocp_dance.cli", "batch", str(lib), "--out", str(out), *extra],
                           capture_output=True, text=True)
        assert p.returncode == 2 and p.stderr.count("\n") == 1 and field in p.stderr, p.stderr
    p = subprocess.run([sys.executable, "-m", "ocp_dance.cli", "batch", str(tmp_path / "none"), "--out", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "expected a folder of captures" in p.stderr
    assert not out.exists()
