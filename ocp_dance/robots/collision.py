"""Self-collision distances of a registry robot (Pinocchio + coal).

>>> from ocp_dance.robots import load_robot
>>> from ocp_dance.robots.collision import SelfCollision
>>> robot = load_robot("talos")
>>> sc = SelfCollision(robot)
>>> d, (a, b) = sc.min_distance(robot.standing_q())   # [m], closest pair's geometry names

The checked pairs are all pairs of the robot's collision geometries, minus

1. the pairs the robot's SRDF disables (``<disable_collisions>``), when it has one;
2. the pairs of adjacent links (they touch by design): geometries on the same joint, or on
   two joints of which one is the other's nearest ancestor that carries geometry. Joints whose
   bodies carry no collision geometry are looked through, as MoveIt's setup assistant does:
   the links of a shoulder or a waist built from several joints with coincident axes
   (iCub's upper arm and forearm across the elbow's geometry-less link; G1's pelvis and torso
   across the waist's yaw and roll links) are adjacent;
3. the pairs already touching or penetrating (distance <= ``touch_tol``) in the standing
   posture ``robot.standing_q()``: they would flag every motion (the meshes overlap by
   design, e.g. a hip cover over the pelvis); :meth:`SelfCollision.describe` reports them as
   "disabled: touching at standing posture".

Distances are signed [m]: > 0 apart, <= 0 in contact or penetrating (coal's penetration
depth for meshes is only a lower bound of the overlap; its sign is what matters).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .registry import Robot


@dataclass
class PairCounts:
    """Pair counts of each filtering stage.

    Attributes:
        total: pairs of ``addAllCollisionPairs`` (all pairs of geometries on different joints:
            Pinocchio already skips pairs on the same joint).
        srdf_removed: pairs disabled by the SRDF (0 without SRDF).
        adjacent_removed: pairs of adjacent links (after the SRDF): on the same joint, or on a
            joint and its nearest ancestor joint that carries geometry (:func:`geometric_parents`).
        standing_removed: pairs touching/penetrating in the standing posture (after the above).
        active: pairs left, checked by :meth:`SelfCollision.distances`.
    """

    total: int
    srdf_removed: int
    adjacent_removed: int
    standing_removed: int
    active: int


def _to_convex_hulls(geom: pin.GeometryModel) -> None:
    """Replace every mesh by its convex hull (conservative: distances can only shrink).

    Mesh-mesh distance queries cost ~0.15 s per Talos configuration; convex hulls (GJK) cost
    ~1 ms, and the robots' link meshes are nearly convex (Talos standing minimum: 11.85 mm
    for both).
    """
    import coal

    for go in geom.geometryObjects:
        g = go.geometry
        if isinstance(g, coal.BVHModelBase):
            g.buildConvexHull(True, "Qt")
            go.geometry = g.convex


def geometric_parents(model: pin.Model, geom: pin.GeometryModel) -> list[int]:
    """Per joint of ``model``, its nearest ancestor joint that carries a geometry of ``geom``
    (0, the universe, when none does): the parent in the tree of the links that have a shape."""
    carries = {go.parentJoint for go in geom.geometryObjects}
    out = [0] * model.njoints
    for j in range(1, model.njoints):
        p = model.parents[j]
        while p > 0 and p not in carries:
            p = model.parents[p]
        out[j] = p
    return out


@dataclass
class SelfCollision:
    """Self-collision checker of a robot: filtered collision pairs and their distances.

    Args:
        robot: a registry robot (its collision GeometryModel is copied, not modified).
        convex: use the convex hull of each mesh (default; ~100x faster, conservative).
        use_srdf: apply the SRDF's disabled pairs when the robot has an SRDF.
        touch_tol: [m] pairs with a standing distance <= this are disabled.

    Attributes:
        geom: the GeometryModel holding the active collision pairs.
        counts: :class:`PairCounts`.
        standing_touching: [(name_a, name_b, distance [m])] pairs disabled at the standing
            posture.
    """

    robot: Robot = field(repr=False)
    use_srdf: bool = True
    touch_tol: float = 0.0
    convex: bool = True
    geom: pin.GeometryModel = field(init=False, repr=False)
    counts: PairCounts = field(init=False)
    standing_touching: list[tuple[str, str, float]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        model = self.robot.model
        geom = self.robot.geometry_model.copy()
        if self.convex:
            _to_convex_hulls(geom)
        geom.removeAllCollisionPairs()
        geom.addAllCollisionPairs()
        total = len(geom.collisionPairs)

        srdf_removed = 0
        if self.use_srdf and self.robot.srdf_path is not None:
            pin.removeCollisionPairs(model, geom, str(self.robot.srdf_path))
            srdf_removed = total - len(geom.collisionPairs)

        # adjacent links: the same joint, or a joint and its nearest geometry-carrying ancestor
        parent = geometric_parents(model, geom)
        n_before = len(geom.collisionPairs)
        keep = []
        for cp in geom.collisionPairs:
            ja = geom.geometryObjects[cp.first].parentJoint
            jb = geom.geometryObjects[cp.second].parentJoint
            if ja == jb or parent[ja] == jb or parent[jb] == ja:
                continue
            keep.append(cp)
        self._set_pairs(geom, keep)
        adjacent_removed = n_before - len(geom.collisionPairs)

        # pairs touching at the standing posture
        self.geom = geom
        self._gdata = geom.createData()
        self._data = model.createData()
        d = self.distances(self.robot.standing_q())
        self.standing_touching = []
        keep = []
        for cp, di in zip(list(geom.collisionPairs), d):
            if di <= self.touch_tol:
                self.standing_touching.append((self._name(cp.first), self._name(cp.second), float(di)))
            else:
                keep.append(cp)
        self._set_pairs(geom, keep)
        self._gdata = geom.createData()
        self.counts = PairCounts(total, srdf_removed, adjacent_removed, len(self.standing_touching), len(keep))
        # per geometry, a sphere enclosing it (coal's local AABB: centre in the geometry's frame,
        # the radius of the box's circumscribed sphere), and the pairs' geometry indices
        centres, radii = [], []
        for go in geom.geometryObjects:
            go.geometry.computeLocalAABB()
            centres.append(np.array(go.geometry.aabb_center, float))
            radii.append(float(go.geometry.aabb_radius))
        self._centre, self._radius = centres, np.asarray(radii)
        self._pair_ab = np.array([(cp.first, cp.second) for cp in geom.collisionPairs], int).reshape(-1, 2)

    # ---------------------------------------------------------------------------------------
    @staticmethod
    def _set_pairs(geom: pin.GeometryModel, pairs: list) -> None:
        pairs = [pin.CollisionPair(cp.first, cp.second) for cp in pairs]
        geom.removeAllCollisionPairs()
        for cp in pairs:
            geom.addCollisionPair(cp)

    def _name(self, i: int) -> str:
        return self.geom.geometryObjects[i].name

    def pairs(self) -> list[tuple[str, str]]:
        """Active pairs as (geometry name, geometry name), in the order of :meth:`distances`."""
        return [(self._name(cp.first), self._name(cp.second)) for cp in self.geom.collisionPairs]

    def distances(self, q: np.ndarray) -> np.ndarray:
        """(n_pairs,) [m] signed distance of each active pair at configuration ``q`` (nq,)."""
        q = np.asarray(q, float)
        if q.shape != (self.robot.model.nq,):
            raise ValueError(f"q must have shape ({self.robot.model.nq},), got {q.shape}")
        pin.computeDistances(self.robot.model, self._data, self.geom, self._gdata, q)
        return np.array([r.min_distance for r in self._gdata.distanceResults], float)

    def at(self, q: np.ndarray) -> "Nearest":
        """The robot at configuration ``q`` (nq,), for smallest-distance queries (:class:`Nearest`)
        that compute only the pairs' distances that can decide them. Valid until the next call
        of :meth:`at`, :meth:`distances` or :meth:`min_distance` on this checker."""
        q = np.asarray(q, float)
        if q.shape != (self.robot.model.nq,):
            raise ValueError(f"q must have shape ({self.robot.model.nq},), got {q.shape}")
        pin.updateGeometryPlacements(self.robot.model, self._data, self.geom, self._gdata, q)
        c = np.array([M.act(ci) for M, ci in zip(self._gdata.oMg, self._centre)]).reshape(-1, 3)
        a, b = self._pair_ab[:, 0], self._pair_ab[:, 1]
        lower = np.linalg.norm(c[a] - c[b], axis=1) - self._radius[a] - self._radius[b]
        return Nearest(self, lower)

    def min_distance(self, q: np.ndarray) -> tuple[float, tuple[str, str]]:
        """Smallest signed distance [m] over the active pairs at ``q``, and that pair's names.

        Returns ``(inf, ("", ""))`` when no pair is active.
        """
        d, k = self.at(q).min()
        if k < 0:
            return float("inf"), ("", "")
        cp = self.geom.collisionPairs[k]
        return d, (self._name(cp.first), self._name(cp.second))

    def __repr__(self) -> str:
        return f"SelfCollision({self.robot.name!r}, {self.counts})"

    def describe(self) -> str:
        """Multi-line summary: the pair counts, then the pairs disabled at the standing posture."""
        c = self.counts
        lines = [f"{self.robot.name}: {self.geom.ngeoms} collision geometries, {c.total} pairs; "
                 f"SRDF-removed {c.srdf_removed}, adjacent-removed {c.adjacent_removed}, "
                 f"standing-removed {c.standing_removed}; active {c.active}"]
        lines += [f"  disabled: touching at standing posture: {a} - {b} (d = {d * 1e3:.1f} mm)"
                  for a, b, d in self.standing_touching]
        return "\n".join(lines)


class Nearest:
    """Smallest-distance queries on a robot placed by :meth:`SelfCollision.at`, by branch and bound:
    a pair's distance is at least its spheres' (the distance of their centres minus both radii;
    also when the geometries overlap, the overlap being smaller than the spheres'), so the pairs
    are taken in increasing order of that bound and computed exactly (coal, on the placed
    geometries) until the smallest value found is no larger than the next bound. The result is
    :meth:`SelfCollision.distances`' minimum (coal's GJK keeps warm starts between calls, so
    repeated computations of a pair agree to about 1e-6 m, not to the bit); each pair is
    computed at most once per placement."""

    __slots__ = ("_sc", "lower", "_exact")

    def __init__(self, sc: SelfCollision, lower: np.ndarray):
        self._sc, self.lower, self._exact = sc, lower, {}

    def distance(self, k: int) -> float:
        """The signed distance [m] of pair ``k``."""
        d = self._exact.get(k)
        if d is None:
            d = self._exact[k] = float(pin.computeDistance(self._sc.geom, self._sc._gdata, int(k)).min_distance)
        return d

    def min(self, pairs: np.ndarray | None = None, clearance: np.ndarray | float = 0.0) -> tuple[float, int]:
        """``(min over pairs of distance - clearance [m], its pair index)`` over the pair indices
        ``pairs`` (default all active pairs; ``clearance`` scalar or one per pair in ``pairs``);
        ``(inf, -1)`` without pairs."""
        idx = np.arange(len(self.lower)) if pairs is None else np.asarray(pairs, int).reshape(-1)
        if not len(idx):
            return float("inf"), -1
        bound = self.lower[idx] - clearance
        best, arg = math.inf, -1
        for j in np.argsort(bound, kind="stable"):
            if bound[j] >= best:
                break
            v = self.distance(idx[j]) - (clearance if np.ndim(clearance) == 0 else clearance[j])
            if v < best:
                best, arg = float(v), int(idx[j])
        return best, arg


__all__ = ["Nearest", "PairCounts", "SelfCollision", "geometric_parents"]
