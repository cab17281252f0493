"""Marker-set presets (which markers/joints play which body role) and gap filling.

A preset is a TOML file in ``ocp_dance/mocap/presets/``::

    description = "..."
    [roles]                       # role -> marker names; several names = their mean
    left_toe = ["LTOE"]
    pelvis = ["LFWT", "RFWT", "LBWT", "RBWT"]
    [fallback]                    # optional: tried when none of the role's names is present
    left_toe = ["LeftToe"]

Roles, per side ``s`` in ``left``/``right``: ``{s}_toe``, ``{s}_heel``, ``{s}_ankle``,
``{s}_mt5`` (optional), ``{s}_ball`` (skeletons, optional), ``{s}_knee``, ``{s}_hip`` (hip joint
centre or ASIS/front-waist marker), ``{s}_shoulder``, ``{s}_elbow``, ``{s}_wrist``,
``{s}_hand``; and ``pelvis``, ``head``, ``neck``, ``thorax``. Names match case-insensitively.

Required for recognition (:data:`REQUIRED_ROLES`): each foot's toe and at least one of its
heel/ankle, and the pelvis.
"""

from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import CaptureError
from .capture import Capture
from ..util import true_runs

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

PRESET_DIR = Path(__file__).with_name("presets")
SIDES = ("left", "right")
ROLES: tuple[str, ...] = tuple(
    [f"{s}_{r}" for s in SIDES for r in ("toe", "heel", "ankle", "mt5", "ball", "knee", "hip")]
    + ["pelvis", "head", "neck", "thorax"]
    + [f"{s}_{r}" for s in SIDES for r in ("shoulder", "elbow", "wrist", "hand")]
)
#: each entry is satisfied by any one of its roles.
REQUIRED_ROLES: tuple[tuple[str, ...], ...] = (
    ("left_toe",), ("left_heel", "left_ankle"), ("right_toe",), ("right_heel", "right_ankle"), ("pelvis",),
)


@dataclass
class MarkerMap:
    """Roles resolved against one capture: role -> the capture's marker names (present ones only).

    Attributes:
        preset: the preset's name.
        roles: role -> list of track names in the capture (their mean is the role's point).
    """

    preset: str
    roles: dict[str, list[str]] = field(default_factory=dict)

    def has(self, role: str) -> bool:
        """True when the role resolved to at least one track."""
        return bool(self.roles.get(role))

    def names(self, role: str) -> list[str]:
        """The tracks of ``role`` (empty when it did not resolve)."""
        return list(self.roles.get(role, []))

    def points(self, capture: Capture, role: str) -> np.ndarray:
        """(N, 3) point of ``role`` [m]: the NaN-aware mean of its tracks (NaN where all are missing).

        Raises:
            CaptureError: the role did not resolve for this capture.
        """
        names = self.roles.get(role)
        if not names:
            have = ", ".join(r for r in self.roles if self.roles[r])
            raise CaptureError(capture.source, role, f"role not available with preset {self.preset!r}; resolved roles: {have}")
        stack = np.stack([capture.point(n) for n in names], axis=0)
        if len(names) == 1:
            return stack[0].copy()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanmean(stack, axis=0)

    def required_markers(self) -> list[str]:
        """Every track used by a required role (the ones :func:`fill_gaps` must fill), no repeats."""
        out: list[str] = []
        for alts in REQUIRED_ROLES:
            for role in alts:
                for n in self.roles.get(role, []):
                    if n not in out:
                        out.append(n)
        return out


@lru_cache(maxsize=None)
def _load_preset(name: str) -> tuple[dict[str, tuple[str, ...]], dict[str, tuple[str, ...]], str]:
    path = PRESET_DIR / f"{name}.toml"
    with open(path, "rb") as f:
        d = tomllib.load(f)
    roles = {k: tuple(v) for k, v in d.get("roles", {}).items()}
    fb = {k: tuple(v) for k, v in d.get("fallback", {}).items()}
    for k in list(roles) + list(fb):
        if k not in ROLES:
            raise ValueError(f"{path}: unknown role {k!r}")
    return roles, fb, str(d.get("description", ""))


def list_presets() -> list[str]:
    """Names of the marker-set presets shipped in ``presets/`` (sorted)."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def preset_roles(name: str) -> dict[str, list[str]]:
    """The role table of preset ``name`` (primary names; fallbacks not included)."""
    return {k: list(v) for k, v in _load_preset(name)[0].items()}


def _resolve(preset: str, lower: dict[str, str]) -> dict[str, list[str]]:
    """role -> the capture's names present for ``preset`` (``lower``: lowercase -> real name)."""
    roles, fb, _ = _load_preset(preset)
    out: dict[str, list[str]] = {}
    for role in ROLES:
        for names in (roles.get(role, ()), fb.get(role, ())):
            got = [lower[n.lower()] for n in names if n.lower() in lower]
            if got:
                out[role] = got
                break
    return out


def _score(preset: str, res: dict[str, list[str]], lower: dict[str, str]) -> tuple[int, int, float]:
    req = sum(any(res.get(r) for r in alts) for alts in REQUIRED_ROLES)
    roles, _, _ = _load_preset(preset)
    wanted = {n.lower() for v in roles.values() for n in v}
    frac = len(wanted & set(lower)) / max(len(wanted), 1)
    return req, len(res), frac


def _shown(names: list[str], limit: int = 40) -> str:
    if len(names) <= limit:
        return ", ".join(names)
    return ", ".join(names[:limit]) + f" ... and {len(names) - limit} more"


def resolve_markers(capture: Capture, preset: str | None = None) -> MarkerMap:
    """Map body roles to the capture's tracks with a preset (picked automatically when None).

    The automatic pick is the preset covering most required roles, then most roles, then the
    largest fraction of its names present; the pick is recorded in ``capture.notes``. Tracks
    with no valid sample are dropped from multi-track roles (noted); a required role whose
    tracks are all empty is an error.

    Args:
        capture: the capture.
        preset: a name from :func:`list_presets`, or None.
    Returns:
        The resolved :class:`MarkerMap`.
    Raises:
        CaptureError: unknown preset (lists the presets); required roles missing (lists the
        capture's names); a required track all NaN (names it).
    """
    known = list_presets()
    lower: dict[str, str] = {}
    for n in capture.names:
        lower.setdefault(n.lower(), n)
    if preset is not None:
        if preset not in known:
            raise CaptureError(capture.source, "preset", f"unknown marker preset {preset!r}; known presets: {', '.join(known)}")
        pick = preset
        res = _resolve(pick, lower)
        how = "as given"
    else:
        scored = [(_score(p, r, lower), p, r) for p in known for r in [_resolve(p, lower)]]
        scored.sort(key=lambda x: x[0], reverse=True)
        (req, n_roles, frac), pick, res = scored[0]
        how = f"picked automatically ({req}/{len(REQUIRED_ROLES)} required roles, {n_roles} roles, {frac:.0%} of its names present)"
    missing = [alts for alts in REQUIRED_ROLES if not any(res.get(r) for r in alts)]
    if missing:
        roles, _, _ = _load_preset(pick)
        want = "; ".join("/".join(f"{r} ({'/'.join(roles.get(r, ()))})" for r in alts) for alts in missing)
        feet = all(not any(res.get(r) for r in alts) for alts in REQUIRED_ROLES[:4])
        what = "no foot markers of a known marker set" if feet and preset is None else f"preset {pick!r} misses {want}"
        raise CaptureError(
            capture.source, "markers",
            f"{what}; expected toe and heel/ankle markers per foot and pelvis markers "
            f"(presets: {', '.join(known)}); the capture has: {_shown(capture.names)}",
        )
    empty = {n for n in capture.names if not np.isfinite(capture.points[n]).all(axis=1).any()}
    for role in list(res):
        if any(n in empty for n in res[role]):
            kept = [n for n in res[role] if n not in empty]
            dropped = [n for n in res[role] if n in empty]
            is_req = any(role in alts for alts in REQUIRED_ROLES)
            if not kept:
                alts = next((a for a in REQUIRED_ROLES if role in a), ())
                others = [r for r in alts if r != role and res.get(r) and not all(n in empty for n in res[r])]
                if is_req and not others:
                    raise CaptureError(capture.source, dropped[0],
                                       f"track is all NaN (no valid sample); it is needed for role {role}")
                del res[role]
            else:
                res[role] = kept
            capture.notes.append(f"markers: dropped all-NaN track(s) {', '.join(dropped)} from role {role}")
    capture.notes.append(f"markers: preset {pick!r} {how}")
    return MarkerMap(pick, res)


# --------------------------------------------------------------------------------------------
# gaps


def _runs(missing: np.ndarray) -> list[tuple[int, int]]:
    """``[start, stop)`` index runs where ``missing`` (N,) is True."""
    return true_runs(missing)


def fill_gaps(capture: Capture, names: list[str], max_gap_s: float = 0.25) -> list[str]:
    """Fill short gaps (NaN runs) in the named tracks, in place.

    Interior gaps up to ``max_gap_s`` are filled by a cubic spline through up to 4 valid samples
    on each side (linear when a side has fewer than 2); gaps at the start/end up to
    ``max_gap_s`` hold the nearest valid sample. A sample with any NaN coordinate counts as
    missing. Nothing is changed when an error is raised.

    Args:
        capture: the capture (its tracks are modified).
        names: the needed tracks.
        max_gap_s: longest gap to fill [s]; a gap lasts (missing frames) / rate.
    Returns:
        One note per track that had gaps (count, frames, longest); also appended to
        ``capture.notes``.
    Raises:
        CaptureError: a track is absent or all NaN, or has a gap longer than ``max_gap_s``
        (``LTOE: gap of 0.80 s at 12.30-13.10 s exceeds 0.25 s``).
    """
    from scipy.interpolate import CubicSpline

    rate, t = capture.rate_hz, capture.times
    plan: list[tuple[str, np.ndarray, list[tuple[int, int]]]] = []
    for name in names:
        p = capture.point(name)
        missing = ~np.isfinite(p).all(axis=1)
        if missing.all():
            raise CaptureError(capture.source, name, "track is all NaN (no valid sample); it is needed")
        runs = _runs(missing)
        for a, b in runs:
            dur = (b - a) / rate
            if dur > max_gap_s + 1e-9:
                where = " (start of the clip)" if a == 0 else " (end of the clip)" if b == len(p) else ""
                raise CaptureError(
                    capture.source, name,
                    f"gap of {dur:.2f} s at {t[a]:.2f}-{t[a] + dur:.2f} s{where} exceeds {max_gap_s:g} s",
                )
        if runs:
            plan.append((name, missing, runs))
    notes: list[str] = []
    for name, missing, runs in plan:
        p = capture.points[name]
        p[missing] = np.nan
        valid = np.flatnonzero(~missing)
        n_cubic = n_lin = n_hold = 0
        for a, b in runs:
            if a == 0 or b == len(p):
                p[a:b] = p[b] if a == 0 else p[a - 1]
                n_hold += 1
                continue
            before = valid[valid < a][-4:]
            after = valid[valid >= b][:4]
            idx = np.arange(a, b)
            if len(before) >= 2 and len(after) >= 2:
                knots = np.concatenate([before, after])
                p[a:b] = CubicSpline(t[knots], p[knots], axis=0)(t[idx])
                n_cubic += 1
            else:
                i0, i1 = before[-1], after[0]
                w = ((t[idx] - t[i0]) / (t[i1] - t[i0]))[:, None]
                p[a:b] = (1 - w) * p[i0] + w * p[i1]
                n_lin += 1
        longest = max(b - a for a, b in runs)
        how = ", ".join(f"{k} {w}" for k, w in ((n_cubic, "cubic"), (n_lin, "linear"), (n_hold, "held at an edge")) if k)
        notes.append(
            f"gaps: {name}: filled {len(runs)} gap(s), {int(missing.sum())} frame(s) ({how}); "
            f"longest {longest / rate:.3f} s ({longest} frames)"
        )
    capture.notes.extend(notes)
    return notes
