"""The OCP's layout: the named blocks of one knot's decision values ``z`` and of its parameters.

One knot's decision values are the rows of ``Z`` (n_z, K), ``x = vec(Z)`` knot-major (see
:mod:`ocp_dance.ocp.transcription`). :func:`knot_layout` is the one place that says which block
sits where; everything else (the stage functions, the constraint groups, the bounds, the warm
start, the result's read-out, the windows' seams) asks a :class:`Layout` by name instead of
counting offsets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FEET_RAYS", "Layout", "knot_layout", "param_layout"]

#: friction-pyramid ray weights per foot: 4 sole corners x 4 edge rays
FEET_RAYS = 16


@dataclass(frozen=True)
class Layout:
    """Named, contiguous blocks of a vector: ``blocks`` ((name, size, meaning), ...) in order."""

    blocks: tuple

    @property
    def size(self) -> int:
        return sum(n for _, n, _ in self.blocks)

    @property
    def names(self) -> tuple:
        return tuple(b[0] for b in self.blocks)

    def sl(self, name: str) -> slice:
        """The block's rows (slice)."""
        o = 0
        for b, n, _ in self.blocks:
            if b == name:
                return slice(o, o + n)
            o += n
        raise KeyError(f"no block {name!r}; blocks: {', '.join(self.names)}")

    def start(self, name: str) -> int:
        return self.sl(name).start

    def split(self, z) -> dict:
        """{name: z[block]} of a vector (numpy or CasADi)."""
        return {b: z[self.sl(b)] for b in self.names}

    def offsets(self) -> dict:
        """{name: (start, stop)}."""
        return {b: (self.sl(b).start, self.sl(b).stop) for b in self.names}

    def index(self, name: str, rows, knots) -> np.ndarray:
        """Indices into the knot-major ``x = vec(Z)`` of the block's ``rows`` (relative to the
        block) at the given knots, knot by knot."""
        r0, n = self.start(name), self.size
        return np.array([k * n + r0 + int(r) for k in knots for r in rows], dtype=int)

    def x_blocks(self, K: int) -> dict:
        """{name: (slice of the rows of one knot's z, (rows, K))} (:attr:`Nlp.x_blocks`)."""
        return {b: (self.sl(b), (n, K)) for b, n, _ in self.blocks}


def knot_layout(nv: int) -> Layout:
    """One knot's decision values for ``nv`` free tangent directions (free-flyer first)."""
    return Layout((
        ("dq", nv, "tangent offset of the free configuration around the nominal [m, rad]"),
        ("v", nv, "tangent velocity of the free joints [m/s, rad/s]"),
        ("a", nv, "tangent acceleration of the free joints [m/s^2, rad/s^2]"),
        ("f", 2 * FEET_RAYS, "friction-pyramid ray weights per foot [left, right], corner and ray [in m g]"),
        ("s", 6, "planar stance poses (x, y, yaw) [left; right] [m, m, rad]"),
        ("j", 6, "the root's acceleration increment h jerk on the interval from the knot [m/s^2, rad/s^2]"),
    ))


def param_layout(nq_t: int, n_terms: int, n_driven: int) -> Layout:
    """One knot's numeric parameters of the knot function (twin of nq_t, n_terms cost terms,
    n_driven driven joints)."""
    return Layout((
        ("qn", nq_t, "nominal twin configuration (driven entries: the spline's)"),
        ("pref", 6, "swing sole-centre reference positions [left; right] [m]"),
        ("Rref", 18, "swing sole reference rotations, column-major 3x3 [left; right]"),
        ("wz", 1, "reference waist height [m]"),
        ("wyaw", 1, "reference waist yaw [rad]"),
        ("wterm", n_terms, "per cost term: weight x time weight (or per STEP) x emphasis"),
        ("masks", 6, "swing l/r, force contact l/r, landing l/r (0/1)"),
        ("sref", 6, "the dancer's stance poses [left; right] [m, m, rad]"),
        ("vd", n_driven, "driven joints' velocity [rad/s]"),
        ("ad", n_driven, "driven joints' acceleration [rad/s^2]"),
    ))
