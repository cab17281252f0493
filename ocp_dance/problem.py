"""Problem files (``problems/*.toml``): what to dance, on which robot, with which settings.

Top-level keys: ``capture`` (a path relative to the TOML file, or ``"synthetic"``), ``seed``
(synthetic only), ``robot`` (registry name or robot TOML), optional ``rate_hz`` (for formats
that store none), ``units``, ``markers`` (preset), ``skeleton`` (ASF for AMC), ``start_s`` /
``end_s`` [s]; tables ``[recognition]`` (thresholds, see :class:`Thresholds`),
``[execution]``, ``[contact]`` (overrides of the robot's contact model,
:class:`~ocp_dance.contact.ContactModel`, checked here), ``[baseline]``, ``[ocp]``, ``[sim]``
(overrides of the robot's MuJoCo parameters, :class:`~ocp_dance.simparams.SimParams`, checked
here). Unknown keys are an error naming them.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from .errors import InputError, ProblemDefinitionError
from .tasks.recognize import Thresholds

TOP = {"capture", "seed", "robot", "rate_hz", "units", "markers", "skeleton", "start_s", "end_s", "name"}
TABLES = {"recognition", "execution", "contact", "baseline", "ocp", "sim"}
UNITS = {"m", "cm", "mm", "inch"}


@dataclass
class Problem:
    """A parsed, checked problem file."""

    path: Path
    name: str
    capture: str  # "synthetic" or an absolute path
    seed: int = 1
    robot: str = "talos"
    rate_hz: float | None = None
    units: str | None = None
    markers: str | None = None
    skeleton: str | None = None
    start_s: float | None = None
    end_s: float | None = None
    thresholds: Thresholds = field(default_factory=Thresholds)
    tables: dict[str, dict[str, Any]] = field(default_factory=dict)


def _type(path: Path, key: str, v: Any, types: tuple, what: str) -> Any:
    if isinstance(v, bool) or not isinstance(v, types):
        raise ProblemDefinitionError(path, key, f"expected {what}, got {v!r}")
    return v


def load_problem(path: str | Path) -> Problem:
    """Read and check a problem TOML file."""
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ProblemDefinitionError(p, "", "no such problem file") from None
    except OSError as e:
        raise ProblemDefinitionError(p, "", f"cannot read ({e.strerror})") from None
    except tomllib.TOMLDecodeError as e:
        raise ProblemDefinitionError(p, "", f"expected TOML ({e})") from None
    return problem_from_table(raw, p)


def problem_from_table(raw: dict[str, Any], p: Path, base: Path | None = None) -> Problem:
    """Check the problem-file keys of ``raw`` (a problem file's content, or one clip of a capture
    library) and build the Problem; relative paths are taken from ``base`` (default the folder of
    ``p``, the file named in errors)."""
    base = p.parent if base is None else base
    unknown = sorted(set(raw) - TOP - TABLES)
    if unknown:
        raise ProblemDefinitionError(p, ", ".join(unknown), f"unknown key(s); known: {', '.join(sorted(TOP | TABLES))}")
    if "capture" not in raw:
        raise ProblemDefinitionError(p, "capture", "missing: a capture file path or \"synthetic\"")
    cap = _type(p, "capture", raw["capture"], (str,), "a path or \"synthetic\"")
    if cap != "synthetic":
        cp = Path(cap)
        cp = cp if cp.is_absolute() else (base / cp)
        if not cp.exists():
            raise ProblemDefinitionError(p, "capture", f"file {cp} does not exist")
        cap = str(cp.resolve())
    prob = Problem(path=p, name=str(raw.get("name", p.stem)), capture=cap)
    if "seed" in raw:
        prob.seed = _type(p, "seed", raw["seed"], (int,), "an integer")
    if "robot" in raw:
        prob.robot = _type(p, "robot", raw["robot"], (str,), "a robot name")
    for key in ("rate_hz", "start_s", "end_s"):
        if key in raw:
            v = _type(p, key, raw[key], (int, float), "a number")
            if key == "rate_hz" and v <= 0:
                raise ProblemDefinitionError(p, key, f"expected a positive rate [Hz], got {v}")
            setattr(prob, key, float(v))
    if "units" in raw:
        u = _type(p, "units", raw["units"], (str,), "a unit name")
        if u not in UNITS:
            raise ProblemDefinitionError(p, "units", f"expected one of {', '.join(sorted(UNITS))}, got {u!r}")
        prob.units = u
    for key in ("markers", "skeleton"):
        if key in raw:
            setattr(prob, key, _type(p, key, raw[key], (str,), "a string"))
    if prob.skeleton and not Path(prob.skeleton).is_absolute():
        prob.skeleton = str((base / prob.skeleton).resolve())
    rec = raw.get("recognition", {})
    if not isinstance(rec, dict):
        raise ProblemDefinitionError(p, "recognition", "expected a table")
    names = {f.name for f in fields(Thresholds)}
    bad = sorted(set(rec) - names)
    if bad:
        raise ProblemDefinitionError(p, "recognition." + ", ".join(bad), f"unknown key(s); known: {', '.join(sorted(names))}")
    th = {k: float(_type(p, f"recognition.{k}", v, (int, float), "a number [m] or [m/s]")) for k, v in rec.items()}
    for k, v in th.items():
        if v <= 0:
            raise ProblemDefinitionError(p, f"recognition.{k}", f"expected a positive value, got {v}")
    prob.thresholds = Thresholds(**th)
    for tname in TABLES - {"recognition"}:
        t = raw.get(tname, {})
        if not isinstance(t, dict):
            raise ProblemDefinitionError(p, tname, "expected a table")
        prob.tables[tname] = t
    if prob.tables["sim"]:
        from .simparams import SimParams

        try:
            SimParams.from_table(prob.tables["sim"], p, "sim")
        except InputError as e:
            raise ProblemDefinitionError(p, e.field, e.expected) from None
    if prob.tables["contact"]:
        from .contact import ContactModel

        try:  # the keys and values now; the robot's model is the base when it is loaded
            ContactModel.from_table(prob.tables["contact"], p, "contact", base=ContactModel(sole_size=(1.0, 1.0)))
        except InputError as e:
            raise ProblemDefinitionError(p, e.field, e.expected) from None
    return prob
