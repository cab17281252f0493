"""Compiled-function cache (:mod:`ocp_dance.ocp.codegen`): values, cache hits, maps, MX use,
fallbacks. Small functions only (each compile is a fraction of a second)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import warnings

import casadi as ca
import numpy as np
import pytest

from ocp_dance.ocp import codegen
from ocp_dance.ocp.codegen import CodegenWarning, compile_stats, compiled, find_compiler

needs_cc = pytest.mark.skipif(find_compiler()[0] is None, reason="no C compiler")


@pytest.fixture(autouse=True)
def _clean_env(monkeypatch):
    for var in ("CC", "OCP_DANCE_CODEGEN", "OCP_DANCE_CACHE"):
        monkeypatch.delenv(var, raising=False)


def kin_fun(name: str = "cg_test") -> ca.Function:
    """Small kinematics-like function: 3 outputs, one of them a sparse (upper-triangular,
    block-structured) Hessian."""
    x = ca.SX.sym("x", 6)
    p = ca.SX.sym("p", 2)
    c, s = ca.cos(x), ca.sin(x)
    pos = ca.vertcat(c[0] * c[1] + s[2] * x[3], s[0] * c[1] * p[0], x[4] * x[5] + ca.exp(0.1 * x[3]))
    lag = p[1] * ca.sumsqr(pos) + ca.sin(x[4] * x[5]) + x[0] * x[2]
    H = ca.triu(ca.hessian(lag, x)[0])
    return ca.Function(name, [x, p], [pos, H, ca.jacobian(pos, x)], ["x", "p"], ["pos", "H", "J"])


def rand_args(f: ca.Function, rng, cols: int = 1) -> list[np.ndarray]:
    return [rng.standard_normal((f.size1_in(i), cols * f.size2_in(i))) for i in range(f.n_in())]


def assert_same(out_a, out_b, tol: float = 1e-12):
    out_a = out_a if isinstance(out_a, (list, tuple)) else [out_a]
    out_b = out_b if isinstance(out_b, (list, tuple)) else [out_b]
    assert len(out_a) == len(out_b)
    for a, b in zip(out_a, out_b):
        assert a.sparsity() == b.sparsity()
        a, b = np.asarray(a.nonzeros()), np.asarray(b.nonzeros())
        assert np.abs(a - b).max(initial=0.0) <= tol * max(1.0, np.abs(b).max(initial=0.0))


@needs_cc
def test_compiled_equals_original(tmp_path):
    f = kin_fun()
    assert f.sparsity_out("H").nnz() < f.sparsity_out("H").numel()  # really sparse
    with warnings.catch_warnings():
        warnings.simplefilter("error", CodegenWarning)
        g = compiled(f, cache_dir=tmp_path)
    assert g is not f and g.class_name() == "External"
    assert g.name() == f.name() and g.name_in() == f.name_in() and g.name_out() == f.name_out()
    for i in range(f.n_out()):
        assert g.sparsity_out(i) == f.sparsity_out(i)
    rng = np.random.default_rng(0)
    for _ in range(5):
        args = rand_args(f, rng)
        assert_same(g(*args), f(*args))
    st = compile_stats()[f.name()]
    assert st["compiled"] and not st["cache_hit"] and st["compile_s"] > 0
    assert os.path.dirname(st["path"]) == str(tmp_path) and os.path.isfile(st["path"])
    # only the library is left in the cache (the temporary build directory is gone)
    assert os.listdir(tmp_path) == [os.path.basename(st["path"])]
    # keyword calls by name work as for the original
    d = g(x=args[0], p=args[1])
    assert_same(d["H"], f(x=args[0], p=args[1])["H"])


@needs_cc
def test_second_call_is_a_cache_hit(tmp_path, monkeypatch):
    f = kin_fun()
    g1 = compiled(f, cache_dir=tmp_path)
    path = compile_stats()[f.name()]["path"]
    compiled(kin_fun(), cache_dir=tmp_path)  # a rebuilt, identical function
    st = compile_stats()[f.name()]
    assert st["cache_hit"] and st["compile_s"] == 0.0 and st["path"] == path
    # a fresh process (nothing loaded yet) hits the file on disk, found via $OCP_DANCE_CACHE
    monkeypatch.setattr(codegen, "_LOADED", {})
    monkeypatch.setenv("OCP_DANCE_CACHE", str(tmp_path))
    g3 = compiled(kin_fun())
    st = compile_stats()[f.name()]
    assert st["cache_hit"] and st["path"] == path
    args = rand_args(f, np.random.default_rng(1))
    assert_same(g3(*args), g1(*args), tol=0.0)
    # other flags, other library
    compiled(f, cache_dir=tmp_path, opt="-O0")
    st = compile_stats()[f.name()]
    assert not st["cache_hit"] and st["path"] != path


@needs_cc
def test_mapped_serial_and_thread(tmp_path):
    f = kin_fun()
    g = compiled(f, cache_dir=tmp_path)
    K = 64
    args = rand_args(f, np.random.default_rng(2), cols=K)
    ref = f.map(K)(*args)
    assert_same(g.map(K)(*args), ref)
    assert_same(g.map(K, "thread", 2)(*args), ref)
    assert_same(compiled(f.map(K, "thread", 2), cache_dir=tmp_path)(*args), ref)  # compile a map too


@needs_cc
def test_inside_mx_graph_and_no_derivatives(tmp_path):
    f = kin_fun()
    g = compiled(f, cache_dir=tmp_path)
    X, P = ca.MX.sym("X", 6), ca.MX.sym("P", 2)
    pos_c, H_c, _ = g(X, P)
    pos_o, H_o, _ = f(X, P)
    mx_c = ca.Function("mx_c", [X, P], [ca.sumsqr(pos_c) + ca.sum1(ca.sum2(H_c)), 2 * pos_c])
    mx_o = ca.Function("mx_o", [X, P], [ca.sumsqr(pos_o) + ca.sum1(ca.sum2(H_o)), 2 * pos_o])
    args = rand_args(f, np.random.default_rng(3))
    assert_same(mx_c(*args), mx_o(*args))
    # the external has no derivatives: differentiating through it fails ...
    with pytest.raises(RuntimeError, match="Derivatives cannot be calculated"):
        ca.jacobian(pos_c, X)
    # ... so the Jacobian is compiled explicitly and used in its place
    jf = ca.Function("cg_test_jac", [X, P], [ca.jacobian(pos_o, X)])
    jc = compiled(jf.expand(), cache_dir=tmp_path)
    assert_same(jc(*args), jf(*args))


def test_disabled_by_env_returns_original(tmp_path, monkeypatch):
    f = kin_fun()
    monkeypatch.setenv("OCP_DANCE_CODEGEN", "0")
    with pytest.warns(CodegenWarning, match="OCP_DANCE_CODEGEN") as rec:
        g = compiled(f, cache_dir=tmp_path)
    assert g is f and len(rec) == 1
    assert not compile_stats()[f.name()]["compiled"]
    assert not any(tmp_path.iterdir())
    with pytest.warns(CodegenWarning, match="enabled=False"):
        assert compiled(f, cache_dir=tmp_path, enabled=False) is f


def test_broken_compiler_warns_and_returns_original(tmp_path, monkeypatch):
    f = kin_fun()
    monkeypatch.setenv("CC", "/bin/false")
    with pytest.warns(CodegenWarning, match="compilation failed") as rec:
        g = compiled(f, cache_dir=tmp_path)
    assert g is f and len(rec) == 1
    st = compile_stats()[f.name()]
    assert not st["compiled"] and "compilation failed" in st["reason"]
    assert list(tmp_path.iterdir()) == []  # no partial library, no temporary left
    monkeypatch.setenv("CC", "no-such-compiler-xyz")
    with pytest.warns(CodegenWarning, match="not found"):
        assert compiled(f, cache_dir=tmp_path) is f


@needs_cc
def test_timeout_warns_and_returns_original(tmp_path):
    f = kin_fun()
    with pytest.warns(CodegenWarning, match="timed out"):
        assert compiled(f, cache_dir=tmp_path, timeout_s=1e-3) is f
    assert list(tmp_path.iterdir()) == []


@needs_cc
def test_two_processes_compile_the_same_function(tmp_path):
    script = textwrap.dedent(f"""
        import sys, warnings
        warnings.simplefilter("error")
        sys.path.insert(0, {os.path.dirname(__file__)!r})
        from test_codegen import kin_fun
        from ocp_dance.ocp.codegen import compiled, compile_stats
        g = compiled(kin_fun(), cache_dir={str(tmp_path)!r})
        print(g.class_name(), compile_stats()["cg_test"]["path"])
    """)
    procs = [subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=60)[0].split() for p in procs]
    assert [p.returncode for p in procs] == [0, 0]
    assert outs[0] == outs[1] and outs[0][0] == "External"
    assert os.listdir(tmp_path) == [os.path.basename(outs[0][1])]
    g = compiled(kin_fun(), cache_dir=tmp_path)
    assert compile_stats()["cg_test"]["cache_hit"]
    args = rand_args(g, np.random.default_rng(4))
    assert_same(g(*args), kin_fun()(*args))


@needs_cc
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="-Wl,-z,defs is GNU ld")
def test_function_calling_an_external_falls_back(tmp_path):
    """Generated code calling another external does not link: a warning, not a process
    abort at the first call."""
    g = compiled(kin_fun(), cache_dir=tmp_path)
    X, P = ca.MX.sym("X", 6), ca.MX.sym("P", 2)
    h = ca.Function("calls_ext", [X, P], [2 * g(X, P)[0]])
    with pytest.warns(CodegenWarning, match="compilation failed"):
        assert compiled(h, cache_dir=tmp_path) is h


@needs_cc
@pytest.mark.skipif(os.name != "posix", reason="shell-script compiler wrapper")
def test_native_flags_dropped_if_the_compiler_rejects_them(tmp_path, monkeypatch):
    cc = find_compiler()[0][0]
    wrapper = tmp_path / "cc_no_native"
    wrapper.write_text("#!/bin/sh\n"
                       'for a in "$@"; do [ "$a" = "-march=native" ] && { echo "error: no native" >&2; exit 1; }; done\n'
                       f'exec {cc} "$@"\n')
    wrapper.chmod(0o755)
    monkeypatch.setenv("CC", str(wrapper))
    cache = tmp_path / "cache"
    with warnings.catch_warnings():
        warnings.simplefilter("error", CodegenWarning)
        g = compiled(kin_fun(), cache_dir=cache, opt="-O1 -march=native")
    st = compile_stats()["cg_test"]
    assert g.class_name() == "External" and st["flags"] == "-O1" and "-march=native" in st["reason"]


def test_a_compile_is_said_and_a_cache_hit_is_silent(tmp_path):
    heard = []
    compiled(kin_fun(), cache_dir=tmp_path, progress=heard.append)
    assert len(heard) == 2 and "compiling" in heard[0] and "first run" in heard[0] and "compiled in" in heard[1]
    again = []
    compiled(kin_fun(), cache_dir=tmp_path, progress=again.append)
    assert again == [] and compile_stats()[kin_fun().name()]["cache_hit"]


def test_functions_compiled_on_threads_equal_the_originals(tmp_path, monkeypatch):
    """The transcription compiles its functions on a thread pool: each external still equals
    its original (the compilers run in parallel, the code generation and loading do not
    interfere)."""
    import casadi as ca

    from ocp_dance.ocp.transcription import _compile_all

    monkeypatch.setenv("OCP_DANCE_CACHE", str(tmp_path))
    monkeypatch.setenv("OCP_DANCE_THREADS", "2")
    x = ca.SX.sym("x", 3)
    fns = {f"f{i}": ca.Function(f"f{i}", [x], [ca.sin(x * (i + 1)) + ca.dot(x, x) ** i]) for i in range(4)}
    heard = []
    out = _compile_all(fns, heard.append)
    args = np.array([0.3, -0.2, 0.5])
    for n, f in fns.items():
        assert np.allclose(np.asarray(out[n](args)), np.asarray(f(args)), rtol=1e-14, atol=0)
        assert compile_stats()[n]["compiled"]
    assert heard[-1].startswith("derivatives: 4 of 4 functions compiled")


def test_running_compilers_can_be_killed():
    """A Ctrl-C during the transcription's threaded compiles kills the compilers (they run in
    their own process groups, which the terminal's SIGINT does not reach)."""
    import threading
    import time

    out = {}
    th = threading.Thread(target=lambda: out.setdefault("r", codegen._run(["sleep", "30"], 60)))
    th.start()
    t0 = time.perf_counter()
    while not codegen._RUNNING and time.perf_counter() - t0 < 5:
        time.sleep(0.01)
    assert codegen.kill_running() == 1
    th.join(5)
    assert not th.is_alive() and out["r"][0] != 0 and time.perf_counter() - t0 < 5
