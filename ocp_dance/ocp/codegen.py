"""Compiled-function cache for CasADi functions (C code generation + system C compiler).

:func:`compiled` turns a CasADi ``Function`` (typically one of the per-knot SX functions:
values, Jacobians, Lagrangian Hessians, which are ``map``-ped over the knots inside IPOPT)
into an ``external`` Function loaded from a shared library:

1. C source from ``casadi.CodeGenerator`` (no header, no comments);
2. key = sha256(C source, casadi version, compiler command, flags, and the compiler's
   predefined macros under those flags: compiler version and target ISA, so a library
   built by another compiler or for another CPU is never reused); the library is
   ``<cache>/<name>_<key[:20]>.so`` with ``<cache>`` = ``cache_dir``, else
   ``$OCP_DANCE_CACHE``, else ``~/.cache/ocp-dance/casadi``;
3. if absent, compile (``$CC``, else ``cc``/``gcc``/``clang``) into a private temporary
   directory inside the cache and ``os.replace`` it into place, so concurrent processes
   compiling the same function never see a partial file (the last one wins, both files
   are complete and identical; no lock, so both pay the compile);
4. load with ``casadi.external(name, path)`` and check the signature (inputs/outputs,
   names, sparsities) against the original.

Every failure (disabled, no compiler, code generation / compilation / load error, timeout)
returns the original Function unchanged with one :class:`CodegenWarning` saying why; it
never raises. :func:`compile_stats` reports, per function name, the last call's
``cache_hit``, ``compile_s`` and ``path`` (and code-generation / load times). A cache hit
still pays the code generation used for the key (0.4 s for the 200k-instruction
``H_knot``) and one dlopen.

Behaviour of the returned external:

* same ``name``, input/output names and sparsities (sparse outputs stay sparse);
* ``map(K)``, ``map(K, "thread", n)`` and symbolic calls inside MX graphs work; the
  generated code is re-entrant (no static mutable state, work arrays are passed in by
  CasADi), so the threaded map is safe;
* **no derivatives**: ``casadi.jacobian`` (and nlpsol's automatic ``grad_f``, ``jac_g``,
  ``hess_lag`` and ``nlp_grad``) through it raises ``RuntimeError: ... Derivatives cannot be
  calculated for <name>``. Compile the derivative functions explicitly (``J_knot``,
  ``H_knot``) and pass them to nlpsol. If the objective / constraints themselves go
  through a compiled function, nlpsol also needs ``grad_f`` and ``"no_nlp_grad": True``
  (else it fails at construction building ``nlp_grad``); keeping the cheap value functions
  uncompiled avoids that;
* a function that itself calls another external does not link (``-Wl,-z,defs``): warning
  and fallback, not a process abort at the first call.

Flags (measured on this project's 2-core Xeon with AVX-512, gcc 12.2, other jobs running:
compile = compiler CPU time, eval = CPU time of ``F.map(200)`` / 200; ``VM`` = CasADi's
interpreted SXFunction; ``synthetic`` = Hessian of ``lam . p + |p|^2`` over a 50-joint
chain of axis rotations (sin/cos products, 170k instructions, 1275 nz); ``H_knot`` /
``J_knot``: the transcription's per-knot Lagrangian Hessian (81 vars, 200k instr.) and
constraint Jacobian (43k instr.) of the Talos step test)::

    flags                  synthetic           H_knot              J_knot
                           compile  eval       compile  eval       compile  eval
    SX VM                     -     338 us        -     670 us        -     140 us
    -O0                    5.8 s    404 us     6.7 s    505 us     1.4 s    33 us
    -O1                   17.1 s     82 us    24.6 s    136 us     4.0 s    19 us
    -O2                    410 s    108 us      418 s    169 us    26.7 s    19 us
    -Os                    400 s     59 us
    -O1 -mavx / x86-64-v3  9.0 s     45 us
    -O1 -march=native      9.0 s     39 us    20.1 s     88 us     3.5 s    17 us

* -O0 barely beats (H_knot 1.3x) or loses to (synthetic 0.84x) the VM on big Hessians;
* -O2 / -Os cost 6-25x the -O1 compile time (and 2.6-3.5 GB of RAM) for code that is at
  best 1.4x faster (-Os, synthetic) and often slower (-O2); -fira-region=one,
  -fira-algorithm=priority, -fno-tree-ter change -O1 by < 10 %;
* the AVX (VEX three-operand) encoding is the big win: -mavx alone gives it, cutting the
  eval time by 1.5-2x and the -O1 compile time by 20-50 % (register allocation is 40 % of
  an SSE2 -O1 compile). Hence the default ``-O1 -march=native``: 7.5-9x faster than the
  VM, 0.05-0.1 s of compile per 1k instructions. It is safe with a shared cache (the
  target ISA is in the key) and dropped, with a note in the stats, if the compiler
  rejects it. Results equal the VM's (max relative difference 0 on these functions; FMA
  contraction could change last bits elsewhere).

Break-even: ``H_knot.map(52)`` costs 35 ms interpreted vs 4.7 ms compiled (3.4 ms with
``map(52, "thread", 2)`` on the loaded machine) per IPOPT iteration, so its 20 s compile
pays off through the cache (same function: same robot, margins and other baked-in
constants) or on long solves. :func:`compiled` may be called from a thread pool to
compile several functions at once (the compiler runs outside the GIL).
"""

from __future__ import annotations

import functools
import hashlib
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import casadi as ca

__all__ = ["CodegenWarning", "compile_stats", "compiled", "default_cache_dir", "find_compiler"]

#: Optimisation flags used when ``opt`` is not given (see the module docstring).
DEFAULT_OPT = "-O1 -march=native"
#: Host-specific flags: dropped (with a note in the stats) if the compiler rejects them.
_NATIVE_FLAGS = ("-march=native", "-mcpu=native", "-mtune=native")
#: Flags always passed: a position-independent shared library whose only exported symbols
#: are CasADi's entry points (``CASADI_SYMBOL_EXPORT`` honours ``GCC_HASCLASSVISIBILITY``),
#: so helpers such as ``<name>_sq`` can be inlined and never clash between libraries.
#: On Linux ``-Wl,-z,defs`` turns an unresolved symbol (e.g. a function that calls another
#: external) into a link error instead of a process abort at the first call.
BASE_FLAGS = ("-fPIC", "-shared", "-fvisibility=hidden", "-DGCC_HASCLASSVISIBILITY",
              *(("-Wl,-z,defs",) if sys.platform.startswith("linux") else ()))
_LIBS = ("-lm",)
_SUFFIX = ".dylib" if sys.platform == "darwin" else ".dll" if os.name == "nt" else ".so"
_CODEGEN_OPTS = {"with_header": False, "verbose": False, "main": False, "mex": False}

_STATS: dict[str, dict] = {}
_RUNNING: set = set()  # compiler processes running now (killed by kill_running)
_LOADED: dict[Path, ca.Function] = {}  # library path -> external loaded in this process


class CodegenWarning(UserWarning):
    """:func:`compiled` fell back to the original (uncompiled) Function."""


def compile_stats() -> dict[str, dict]:
    """{function name: stats of the last :func:`compiled` call for it}.

    Keys of each entry: ``compiled`` (bool: an external is returned), ``cache_hit``
    (bool: no compiler run), ``compile_s`` (compiler wall time, 0 on a hit), ``codegen_s``
    (C generation + hashing), ``load_s`` (dlopen + checks), ``path`` (library or None),
    ``flags`` (the optimisation flags used) and ``reason`` (why it fell back, or a note
    such as dropped ``-march=native``, else None).
    """
    return {k: dict(v) for k, v in _STATS.items()}


def default_cache_dir() -> Path:
    """``$OCP_DANCE_CACHE`` if set, else ``~/.cache/ocp-dance/casadi``."""
    env = os.environ.get("OCP_DANCE_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "ocp-dance" / "casadi"


def find_compiler() -> tuple[list[str] | None, str]:
    """(compiler command, description): ``$CC`` (may hold arguments, e.g. ``"ccache gcc"``)
    else the first of ``cc``, ``gcc``, ``clang`` on the PATH; (None, why) if none."""
    cc = os.environ.get("CC", "").strip()
    if cc:
        parts = shlex.split(cc)
        exe = shutil.which(parts[0])
        if exe is None:
            return None, f"compiler CC={cc!r} not found (or not executable)"
        return [exe, *parts[1:]], f"CC={cc}"
    for name in ("cc", "gcc", "clang"):
        exe = shutil.which(name)
        if exe:
            return [exe], exe
    return None, "no C compiler found (set $CC or install cc/gcc/clang)"


def _env_enabled() -> bool:
    return os.environ.get("OCP_DANCE_CODEGEN", "1").strip().lower() not in ("0", "false", "no", "off")


def _same_signature(a: ca.Function, b: ca.Function) -> bool:
    if (a.n_in(), a.n_out()) != (b.n_in(), b.n_out()):
        return False
    if a.name_in() != b.name_in() or a.name_out() != b.name_out():
        return False
    return (all(a.sparsity_in(i) == b.sparsity_in(i) for i in range(a.n_in()))
            and all(a.sparsity_out(i) == b.sparsity_out(i) for i in range(a.n_out())))


def _run(cmd: list[str], timeout_s: float) -> tuple[int | None, str]:
    """Run the compiler in its own process group (so a timeout kills cc1 too)."""
    try:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                start_new_session=(os.name == "posix"))
    except OSError as e:
        return -1, f"cannot execute {cmd[0]}: {e}"
    _RUNNING.add(proc)
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    except BaseException as e:  # timeout, or KeyboardInterrupt: cc1 is not in our session
        _kill(proc)
        proc.communicate()
        if isinstance(e, subprocess.TimeoutExpired):
            return None, ""
        raise
    finally:
        _RUNNING.discard(proc)
    return proc.returncode, out


def _kill(proc) -> bool:
    """Kill a compiler and its process group (cc1 runs in it); False if it was gone."""
    try:
        if os.name == "posix":
            os.killpg(proc.pid, signal.SIGKILL)
        else:
            proc.kill()
        return True
    except (ProcessLookupError, PermissionError):
        return False


def kill_running() -> int:
    """Kill every compiler this process is running (their own process groups: a Ctrl-C does
    not reach them); returns how many. The threads waiting on them see a failed compile."""
    return sum(_kill(proc) for proc in list(_RUNNING))


def compiled(fun: ca.Function, *, cache_dir: str | Path | None = None, opt: str = DEFAULT_OPT,
             enabled: bool | None = None, timeout_s: float = 600, progress=None) -> ca.Function:
    """``fun`` compiled to C and loaded as a ``casadi.external`` (cached on disk).

    Args:
        fun: a CasADi Function that supports code generation (SXFunction, or an MX graph
            of such, including ``map``-ped ones).
        cache_dir: where the shared libraries live; default :func:`default_cache_dir`.
        opt: optimisation flags, split like a shell line (e.g. ``"-O1"``,
            ``"-O1 -march=native"``); part of the cache key.
        enabled: False returns ``fun``; None reads ``$OCP_DANCE_CODEGEN`` (``"0"``
            disables).
        timeout_s: compiler wall-time limit [s]; on expiry the compiler is killed and
            ``fun`` returned.
        progress: callable(str) told when the compiler actually runs (why, and how big the
            code is) and when it is done; a cache hit says nothing.

    Returns:
        The external Function (same name, input/output names and sparsities; no
        derivatives, see the module docstring), or ``fun`` itself with one
        :class:`CodegenWarning` when disabled or anything fails.
    """
    name = fun.name()
    stats = {"compiled": False, "cache_hit": False, "compile_s": 0.0, "codegen_s": 0.0, "load_s": 0.0,
             "path": None, "flags": opt, "reason": None}
    _STATS[name] = stats
    try:
        out = _compiled(fun, stats, cache_dir, opt, enabled, timeout_s, progress)
    except Exception as e:  # never crash the caller over an optimisation
        out = f"unexpected {type(e).__name__}: {_first_line(e)}"
    if isinstance(out, str):
        stats.update(compiled=False, reason=out)
        warnings.warn(f"ocp_dance codegen: using uncompiled CasADi function {name!r}: {out}",
                      CodegenWarning, stacklevel=2)
        return fun
    stats["compiled"] = True
    return out


def _compiled(fun: ca.Function, stats: dict, cache_dir, opt: str, enabled: bool | None, timeout_s: float,
              progress=None) -> ca.Function | str:
    """The external, or why not (str)."""
    name = fun.name()
    if enabled is None:
        if not _env_enabled():
            return f"disabled by OCP_DANCE_CODEGEN={os.environ.get('OCP_DANCE_CODEGEN')!r}"
    elif not enabled:
        return "disabled by enabled=False"
    cc, cc_desc = find_compiler()
    if cc is None:
        return cc_desc
    try:
        opt_flags = shlex.split(opt)
    except ValueError as e:
        return f"bad opt {opt!r}: {e}"

    t0 = time.perf_counter()
    try:
        cg = ca.CodeGenerator(f"{name}.c", dict(_CODEGEN_OPTS))
        cg.add(fun)
        src = cg.dump()
    except Exception as e:  # e.g. a Callback or a node without code generation
        return f"code generation failed: {_first_line(e)}"
    flags, probe, note = _resolve_flags(tuple(cc), tuple(opt_flags))
    stats.update(flags=" ".join(flags[:len(flags) - len(BASE_FLAGS)]), reason=note)
    h = hashlib.sha256()
    for part in (src, ca.__version__, " ".join(cc), " ".join(flags), " ".join(_LIBS), probe):
        h.update(part.encode())
        h.update(b"\0")
    key = h.hexdigest()
    stats["codegen_s"] = time.perf_counter() - t0

    cdir = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    path = cdir / f"{name}_{key[:20]}{_SUFFIX}"
    stats["path"] = str(path)

    if path in _LOADED or path.is_file():
        ext = _load(fun, path)
        if ext is not None:
            stats.update(cache_hit=True, reason=note)
            return ext
        # unloadable or mismatching file: fall through and rebuild it

    try:
        cdir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=f".tmp-{name}-", dir=cdir) as tmp:
            c_file = Path(tmp) / f"{name}.c"
            c_file.write_text(src)
            tmp_lib = Path(tmp) / path.name
            cmd = [*cc, *flags, str(c_file), "-o", str(tmp_lib), *_LIBS]
            if progress is not None:
                progress(f"derivatives: compiling {name} to C ({len(src) / 1e6:.1f} MB of code; no library for this "
                         f"code in {cdir}: first run of this robot, margins or formulation here)")
            t1 = time.perf_counter()
            rc, out = _run(cmd, timeout_s)
            stats["compile_s"] = time.perf_counter() - t1
            if progress is not None and rc == 0:
                progress(f"derivatives: {name} compiled in {stats['compile_s']:.0f} s")
            if rc is None:
                return f"compilation timed out after {timeout_s:g} s ({cc_desc} {stats['flags']})"
            if rc != 0 or not tmp_lib.is_file():
                msg = _first_line(out) or f"exit status {rc}"
                return f"compilation failed ({cc_desc} {stats['flags']}): {msg}"
            os.replace(tmp_lib, path)
    except OSError as e:
        return f"cache directory {cdir} not usable: {_first_line(e)}"
    except subprocess.SubprocessError as e:
        return f"could not run {cc_desc}: {_first_line(e)}"

    _LOADED.pop(path, None)
    ext = _load(fun, path)
    if ext is None:
        return stats.get("reason") or f"could not load {path}"
    stats["reason"] = note
    return ext


@functools.lru_cache(maxsize=None)
def _probe(cc: tuple[str, ...], flags: tuple[str, ...]) -> str | None:
    """The compiler's predefined macros under ``flags`` (``-E -dM``: version, target ISA,
    e.g. ``__AVX2__`` under ``-march=native``), or None if it rejects the flags. Part of
    the cache key, so a library built for another CPU or compiler is never reused (a
    shared cache directory stays safe with ``-march=native``)."""
    try:
        r = subprocess.run([*cc, *flags, "-E", "-dM", "-x", "c", os.devnull], capture_output=True,
                           text=True, timeout=60, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return "\n".join(sorted(r.stdout.splitlines())) if r.returncode == 0 else None


def _resolve_flags(cc: tuple[str, ...], opt_flags: tuple[str, ...]) -> tuple[list[str], str, str | None]:
    """(all compile flags, probe text for the key, note): drops the ``*=native`` flags if
    the compiler rejects them but accepts the rest (e.g. an old Apple clang)."""
    flags = [*opt_flags, *BASE_FLAGS]
    probe = _probe(cc, tuple(flags))
    if probe is None:
        portable = [f for f in opt_flags if f not in _NATIVE_FLAGS]
        if len(portable) < len(opt_flags):
            probe2 = _probe(cc, (*portable, *BASE_FLAGS))
            if probe2 is not None:
                dropped = " ".join(f for f in opt_flags if f in _NATIVE_FLAGS)
                return [*portable, *BASE_FLAGS], probe2, f"compiler rejects {dropped}: compiled without it"
    return flags, probe or "", None  # an unusable compiler fails (and is reported) below


def _load(fun: ca.Function, path: Path) -> ca.Function | None:
    """The external in ``path`` if it loads and has ``fun``'s signature, else None
    (reason in the stats)."""
    stats = _STATS[fun.name()]
    t0 = time.perf_counter()
    try:
        ext = _LOADED.get(path)
        if ext is None:
            ext = ca.external(fun.name(), str(path))
        if not _same_signature(ext, fun):
            stats["reason"] = f"{path.name}: signature differs from the original"
            return None
    except Exception as e:
        stats["reason"] = f"loading {path.name} failed: {_first_line(e)}"
        return None
    finally:
        stats["load_s"] = time.perf_counter() - t0
    _LOADED[path] = ext
    return ext


def _first_line(e: object) -> str:
    """The informative line of an exception / compiler output (CasADi errors start with
    location lines, gcc with "In function ..."), at most 300 characters."""
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
    if not lines:
        return ""
    pick = next((ln for ln in lines if ("error" in ln.lower() or "undefined" in ln.lower())
                 and not ln.startswith(("Error in", "collect2"))), None)
    if pick is None:
        pick = lines[-1] if isinstance(e, Exception) else lines[0]
    return pick[:300]
