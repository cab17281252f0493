"""The problem file's ``[ocp]`` table: parsing, validation, defaults (one line per error).

::

    [ocp]
    dt_ocp = 0.04        # [s] knot spacing (each segment between task boundaries split evenly)
    window_s = 20.0      # [s] window length; dances longer than window_s + overlap_s are cut
    overlap_s = 1.5      # [s] overlap of consecutive windows
    landing = "free"     # "free": landing poses optimised (cost to the dancer's); "fixed"
    codegen = true       # compile the derivative functions to C (cached; ~5x faster)
    max_iter = 300       # IPOPT iterations per window
    warm_start = "nominal"  # initial guess: "nominal" (leg IK of the task motion) or "baseline"
                            # (the baseline's motion, generated first)
    execution_rounds = 2 # after the solve, the motion is executed in MuJoCo (open loop and
                         # stabilized); where it falls, slips or spins the plan is tightened and
                         # the dance re-solved, at most this many times (0: check only;
                         # ocp_dance.refine)
    execution_check = true  # false: no execution check
    workers = 1          # 1: the windows of a long dance one after the other, each from the
                         # previous one's junction; N > 1: solved apart on N
                         # processes and joined by re-solved seams (ocp_dance.ocp.windows);
                         # 0: OCP_DANCE_WORKERS, else 1
    [ocp.weights]        # any field of ocp_dance.ocp.problem.Weights (units there)
    [ocp.margins]        # any field of ocp_dance.ocp.problem.Margins (units there)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from ..errors import ProblemDefinitionError
from .problem import LANDING_MODES, Margins, Weights

__all__ = ["OcpOptions", "ocp_options"]


@dataclass(frozen=True)
class OcpOptions:
    """Validated ``[ocp]`` table (see the module docstring)."""

    dt_ocp: float = 0.04
    window_s: float = 20.0
    overlap_s: float = 1.5
    landing: str = "free"
    codegen: bool = True
    max_iter: int = 300
    warm_start: str = "nominal"
    execution_rounds: int = 2
    execution_check: bool = True
    workers: int = 1
    weights: Weights = field(default_factory=Weights)
    margins: Margins = field(default_factory=Margins)


#: initial guesses of the OCP.
WARM_STARTS = ("nominal", "baseline")

_RANGES = {"dt_ocp": (0.005, 0.1), "window_s": (1.0, 1e4), "overlap_s": (0.0, 100.0)}


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def ocp_options(table: dict | None, source) -> OcpOptions:
    """Parse the ``[ocp]`` table of problem file ``source``.

    Raises:
        ProblemDefinitionError: unknown key, wrong type or out of range (names the field).
    """
    t = dict(table or {})
    known = {f.name for f in dataclasses.fields(OcpOptions)}
    unknown = sorted(set(t) - known)
    if unknown:
        raise ProblemDefinitionError(source, f"ocp.{unknown[0]}", f"a known key ({', '.join(sorted(known))})")
    kw = {}
    for key, (lo, hi) in _RANGES.items():
        if key in t:
            v = t[key]
            if not _number(v) or not lo <= v <= hi:
                raise ProblemDefinitionError(source, f"ocp.{key}", f"a number in [{lo:g}, {hi:g}], got {v!r}")
            kw[key] = float(v)
    if "landing" in t:
        if t["landing"] not in LANDING_MODES:
            raise ProblemDefinitionError(source, "ocp.landing", f"one of {', '.join(LANDING_MODES)}, got {t['landing']!r}")
        kw["landing"] = t["landing"]
    for key in ("codegen", "execution_check"):
        if key in t:
            if not isinstance(t[key], bool):
                raise ProblemDefinitionError(source, f"ocp.{key}", f"true or false, got {t[key]!r}")
            kw[key] = t[key]
    if "warm_start" in t:
        if t["warm_start"] not in WARM_STARTS:
            raise ProblemDefinitionError(source, "ocp.warm_start", f"one of {', '.join(WARM_STARTS)}, got {t['warm_start']!r}")
        kw["warm_start"] = t["warm_start"]
    for key, lo in (("max_iter", 1), ("execution_rounds", 0), ("workers", 0)):
        if key in t:
            v = t[key]
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ProblemDefinitionError(source, f"ocp.{key}", f"an integer >= {lo}, got {v!r}")
            kw[key] = v
    for key, cls in (("weights", Weights), ("margins", Margins)):
        if key not in t:
            continue
        sub = t[key]
        if not isinstance(sub, dict):
            raise ProblemDefinitionError(source, f"ocp.{key}", "a table")
        names = {f.name for f in dataclasses.fields(cls)}
        if key == "margins" and "mu" in sub:
            raise ProblemDefinitionError(source, "ocp.margins.mu", "the friction coefficient is the contact model's: [contact] mu")
        for k, v in sub.items():
            if k not in names:
                raise ProblemDefinitionError(source, f"ocp.{key}.{k}", f"a known key ({', '.join(sorted(names))})")
            if not _number(v) or v < 0:
                raise ProblemDefinitionError(source, f"ocp.{key}.{k}", f"a non-negative number, got {v!r}")
            if key == "margins" and k == "friction" and not 0 < v <= 1:
                raise ProblemDefinitionError(source, "ocp.margins.friction", f"a fraction of the contact model's mu in (0, 1], got {v!r}")
        kw[key] = cls(**{k: float(v) for k, v in sub.items()})
    opts = OcpOptions(**kw)
    if opts.overlap_s >= opts.window_s:
        raise ProblemDefinitionError(source, "ocp.overlap_s", f"less than ocp.window_s ({opts.window_s:g}), got {opts.overlap_s:g}")
    return opts
