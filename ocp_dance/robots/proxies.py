"""Sphere proxies of the legs' collision geometry, for smooth leg-vs-leg collision constraints.

The whole-body optimal-control problem cannot use the evaluator's mesh distances
(:mod:`ocp_dance.robots.collision`: coal GJK on convex hulls, not smooth). Instead each leg
link's collision geometry is replaced by a few spheres rigidly attached to the link's joint,
and every (left sphere, right sphere) pair gives the smooth constraint

    ||c_i(q) - c_j(q)|| - r_i - r_j >= 0          [m]

with ``c(q) = oMi[joint] * center`` (Pinocchio forward kinematics).

>>> from ocp_dance.robots import load_robot
>>> from ocp_dance.robots.proxies import fit_leg_proxies, sphere_distances
>>> robot = load_robot("talos")
>>> proxies = fit_leg_proxies(robot)
>>> d = sphere_distances(robot, proxies, robot.standing_q())   # (P,) [m], all > 0

Which geometry. The leg links are the collision objects carried by the joints of the leg
subtree starting at the thigh, i.e. the parent joint of ``robot.knee_joints[side]`` (thigh,
shin, ankle and foot); the hip housings above it are left out unless ``include_hip=True``.
Nothing is named: the subtree comes from the model tree.

Conservative by construction. Each geometry is first turned into a convex polytope that
contains it (the convex hull of a mesh's vertices, which is exactly the shape the
evaluator's convex-hull checker uses; box corners; an outer polytope of a cylinder or
capsule), then cut into a grid of ``n1 x n2 x n3`` boxes along three axes (the principal
axis of the hull surface, the direction towards the other leg in the standing posture made
orthogonal to it, and their cross product). Every non-empty cell ``hull ∩ box`` is a convex
polytope whose vertices are computed exactly (half-space intersection), and its sphere's
radius is the largest distance from the sphere's centre to those vertices: the sphere
contains the cell, the cells tile the hull, so the union of the spheres contains the whole
hull, hence every mesh vertex and face. Sphere primitives are copied as they are.
Distances between proxies are therefore never larger than the hull distances the evaluator
measures (as long as the pair is kept, see below).

Tight where it matters. The sphere centres are placed to minimise how far the sphere
sticks out of the hull, weighting each direction ``u`` (a fixed set of 262 directions in
the joint frame) by ``W_MIN + (1 - W_MIN) * max(0, u_world . m)^2`` where ``m`` is the
horizontal unit vector from this leg's sole centre to the other's in the standing posture
and ``u_world`` is ``u`` rotated by the joint's standing orientation: the sides that face
the other leg when standing are tight (Talos' thighs are only 12 mm apart there), the
others may stick out up to ``1 / W_MIN`` times more. For each link every grid with at most
``max_spheres_per_link`` cells is tried, and a leg's budget of ``max_spheres_per_leg``
spheres is handed out greedily to the link whose weighted excess (plus ``MEAN_WEIGHT``
times the mean excess over all directions) drops most per added sphere, while that drop
is at least ``MIN_GAIN`` [m] per sphere.

Pairs. Every left-leg sphere is paired with every right-leg sphere (spheres of one leg are
never paired). None is pruned for reach: within the joint limits every fitted link can get
within a few cm of every link of the other leg (sampled on Talos and G1). A pair already
overlapping in ``robot.standing_q()`` is dropped, since it would make the standing posture
infeasible; :attr:`LegProxies.dropped` records it with the overlap, and lists the leg
geometries left unfitted. The region such a pair covered loses its own constraint. On
Talos this happens to two pairs of the thighs: the flat medial caps of the hip-pitch
housings (coaxial with the hip pitch axis, 12 mm apart when standing) cannot be covered by
a sphere with less than ~6 mm of excess unless its radius is ~0.3 m. The caps stay near
the hip centres, so their distance changes slowly (>= 4.6 mm under pure hip abduction up
to the limit); in sampled near-standing configurations the caps were at times closer than
every kept pair (by up to ~3 cm), but whenever they touched some kept pair overlapped too.

Conventions: SI units (m, rad); sphere centres are in the frame of their parent joint, the
frame of ``data.oMi[model.getJointId(sphere.joint)]``; configurations are Pinocchio's
``[x y z qx qy qz qw, joints]`` of the robot's full model.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

SIDES = ("left", "right")

W_MIN = 0.1         # weight of the directions not facing the other leg (1 = facing it)
MEAN_WEIGHT = 0.2   # weight of the mean excess over all directions in a link's score
MIN_GAIN = 0.002    # [m] smallest score decrease per added sphere worth a sphere
RADIUS_PAD = 1e-7   # [m] added to every fitted radius (round-off of the cell vertices)
_N_DIRECTIONS = 256  # Fibonacci directions of the excess measure (plus the 6 axis ones)
_CENTRE_EPS = 0.1   # weight of the radius in a cell sphere's objective (prefers small spheres)
_SEARCH_LEVELS = 12  # pattern-search refinements of a cell sphere's centre (step halves)
_THIN = 1e-6       # [m] cells with a thinner inscribed ball are computed on a grown box
_GROW = 1e-5       # [m] growth of such a box
_SEARCH_GRID = np.array(list(itertools.product((-1.0, -0.5, 0.0, 0.5, 1.0), repeat=3)))


# --------------------------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Sphere:
    """One proxy sphere, rigidly attached to a joint.

    Attributes:
        joint: name of the Pinocchio joint the sphere moves with.
        link: name of the collision geometry object it was fitted to.
        center: (3,) [m] centre in the joint frame (read-only array).
        radius: [m] radius.
        side: ``"left"`` or ``"right"``, the leg it belongs to.
    """

    joint: str
    link: str
    center: np.ndarray
    radius: float
    side: str = ""

    def __post_init__(self) -> None:
        c = np.array(self.center, dtype=float).reshape(3)
        c.setflags(write=False)
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "radius", float(self.radius))


@dataclass(frozen=True, eq=False)
class LegProxies:
    """Sphere proxies of both legs and the left-vs-right pairs to constrain.

    Attributes:
        spheres: all spheres, left leg first; within a leg, grouped by geometry object.
        pairs: (P, 2) int indices into ``spheres``: column 0 a left-leg sphere, column 1 a
            right-leg sphere; every kept cross pair, in lexicographic order.
        dropped: human-readable notes: geometries of the legs not fitted, and the cross
            pairs dropped because they overlap in the standing posture (with the overlap;
            ``link[k]`` is the k-th sphere of that link, followed by the indices into
            ``spheres``).
    """

    spheres: tuple[Sphere, ...]
    pairs: np.ndarray
    dropped: tuple[str, ...]

    @property
    def centers(self) -> np.ndarray:
        """(S, 3) [m] sphere centres, each in its joint frame."""
        return np.array([s.center for s in self.spheres]).reshape(-1, 3)

    @property
    def radii(self) -> np.ndarray:
        """(S,) [m] sphere radii."""
        return np.array([s.radius for s in self.spheres], dtype=float)

    @property
    def joints(self) -> tuple[str, ...]:
        """(S,) joint names of the spheres."""
        return tuple(s.joint for s in self.spheres)

    def counts(self) -> dict[str, int]:
        """Number of spheres per geometry object (link), in sphere order."""
        out: dict[str, int] = {}
        for s in self.spheres:
            out[s.link] = out.get(s.link, 0) + 1
        return out

    def describe(self) -> str:
        """Multi-line summary: spheres per link, pair count, dropped notes."""
        lines = [f"{len(self.spheres)} spheres, {len(self.pairs)} left-right pairs"]
        lines += [f"  {link}: {n} sphere{'s' if n > 1 else ''}" for link, n in self.counts().items()]
        lines += [f"  dropped: {note}" for note in self.dropped]
        return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Public functions
# --------------------------------------------------------------------------------------------


def leg_geometry_ids(robot, include_hip: bool = False) -> dict[str, list[int]]:
    """Collision geometry objects of each leg, as indices into ``robot.geometry_model``.

    Args:
        robot: a registry :class:`~ocp_dance.robots.registry.Robot`.
        include_hip: start at the first leg joint instead of the thigh (the knee's parent).

    Returns:
        ``{"left": [...], "right": [...]}`` geometry indices, in geometry-model order.
    """
    model, geom = robot.model, robot.geometry_model
    out = {}
    for i, side in enumerate(SIDES):
        root = _leg_root(robot, i, include_hip)
        out[side] = [k for k, go in enumerate(geom.geometryObjects) if root in model.supports[go.parentJoint]]
    return out


def fit_leg_proxies(robot, max_spheres_per_link: int = 6, max_spheres_per_leg: int = 20,
                    include_hip: bool = False) -> LegProxies:
    """Fit sphere proxies to both legs' collision geometry and list the pairs to constrain.

    Deterministic (fixed seeds). Takes ~1 s (Talos) to ~3 s (G1, dense meshes).

    Args:
        robot: a registry :class:`~ocp_dance.robots.registry.Robot`.
        max_spheres_per_link: most spheres per collision geometry object (a grid of at most
            this many cells is fitted to it).
        max_spheres_per_leg: the leg's sphere budget, shared between its links (sphere
            primitives of the URDF count too and are always kept).
        include_hip: also fit the hip housings above the thigh.

    Returns:
        :class:`LegProxies`; every kept pair has a positive distance at ``robot.standing_q()``.

    Raises:
        ValueError: a leg geometry has a type that cannot be enclosed (not a mesh, convex,
            box, sphere, capsule or cylinder), or the budgets are < 1.
    """
    if max_spheres_per_link < 1 or max_spheres_per_leg < 1:
        raise ValueError("max_spheres_per_link and max_spheres_per_leg must be >= 1")
    model, geom = robot.model, robot.geometry_model
    q0 = robot.standing_q()
    data = model.createData()
    pin.forwardKinematics(model, data, q0)
    soles = [robot.sole_placement(q0, s, data).translation for s in SIDES]

    directions = _directions()
    fitted_ids, whole_legs = leg_geometry_ids(robot, include_hip), leg_geometry_ids(robot, True)
    spheres: list[Sphere] = []
    notes: list[str] = []
    for i, side in enumerate(SIDES):
        medial = soles[1 - i] - soles[i]
        medial[2] = 0.0
        medial /= np.linalg.norm(medial)
        fitted = fitted_ids[side]
        above = [geom.geometryObjects[k].name for k in whole_legs[side] if k not in fitted]
        if above:
            notes.append(f"{side} leg geometries above the thigh not fitted (include_hip=True fits them): "
                         + ", ".join(above))
        links = []
        for k in fitted:
            go = geom.geometryObjects[k]
            rot = data.oMi[go.parentJoint].rotation          # joint frame -> world, standing
            links.append((go, _link_candidates(go, directions, rot.T @ medial, max_spheres_per_link)))
        counts = _allocate([cands for _, cands in links], max_spheres_per_leg)
        for (go, cands), n in zip(links, counts):
            spheres += [Sphere(model.names[go.parentJoint], go.name, c, r, side) for c, r in cands[n][1]]

    pairs, dropped = _standing_pairs(robot, spheres, q0, data)
    notes += dropped
    return LegProxies(tuple(spheres), pairs, tuple(notes))


def sphere_centers(robot, proxies: LegProxies, q: np.ndarray, data: pin.Data | None = None) -> np.ndarray:
    """(S, 3) [m] world positions of the sphere centres at configuration ``q`` (nq,).

    Args:
        robot: the robot the proxies were fitted to.
        proxies: :class:`LegProxies`.
        q: (nq,) configuration of the full model.
        data: Pinocchio data to use (default: a new one, ~1 ms on Talos: pass one in loops).
    """
    model = robot.model
    q = np.asarray(q, dtype=float)
    if q.shape != (model.nq,):
        raise ValueError(f"q must have shape ({model.nq},), got {q.shape}")
    data = model.createData() if data is None else data
    pin.forwardKinematics(model, data, q)
    names = sorted(set(proxies.joints))
    ids = [model.getJointId(n) for n in names]
    rot = np.array([data.oMi[j].rotation for j in ids])
    pos = np.array([data.oMi[j].translation for j in ids])
    k = np.array([names.index(j) for j in proxies.joints], dtype=int)
    return np.einsum("sij,sj->si", rot[k], proxies.centers) + pos[k]


def sphere_distances(robot, proxies: LegProxies, q: np.ndarray, data: pin.Data | None = None) -> np.ndarray:
    """(P,) [m] ``||c_i - c_j|| - r_i - r_j`` of every pair of ``proxies.pairs`` at ``q``.

    Numeric forward kinematics of the robot's full model (negative: the spheres overlap).

    Args:
        robot: the robot the proxies were fitted to.
        proxies: :class:`LegProxies`.
        q: (nq,) configuration.
        data: Pinocchio data to use (default: a new one).
    """
    c = sphere_centers(robot, proxies, q, data)
    r = proxies.radii
    i, j = proxies.pairs[:, 0], proxies.pairs[:, 1]
    return np.linalg.norm(c[i] - c[j], axis=1) - r[i] - r[j]


# --------------------------------------------------------------------------------------------
# Leg structure and pairs
# --------------------------------------------------------------------------------------------


def _leg_root(robot, side_index: int, include_hip: bool) -> int:
    """Joint id at the top of the fitted part of a leg: the thigh (knee's parent) or the hip."""
    model = robot.model
    if include_hip:
        return model.getJointId(robot.leg_joints[SIDES[side_index]][0])
    return model.parents[model.getJointId(robot.knee_joints[side_index])]


def _standing_pairs(robot, spheres: list[Sphere], q0: np.ndarray, data: pin.Data) -> tuple[np.ndarray, list[str]]:
    """All left x right pairs, minus those overlapping at ``q0``, and notes on the dropped."""
    left = [k for k, s in enumerate(spheres) if s.side == "left"]
    right = [k for k, s in enumerate(spheres) if s.side == "right"]
    every = np.array([(a, b) for a in left for b in right], dtype=int).reshape(-1, 2)
    trial = LegProxies(tuple(spheres), every, ())
    d = sphere_distances(robot, trial, q0, data)
    index = _index_in_link(spheres)
    notes = [f"pair {spheres[a].link}[{index[a]}] - {spheres[b].link}[{index[b]}] (spheres {a}, {b}): overlaps "
             f"by {-dk * 1e3:.1f} mm in the standing posture (a constraint there would forbid standing)"
             for (a, b), dk in zip(every, d) if dk <= 0]
    return every[d > 0], notes


def _index_in_link(spheres: list[Sphere]) -> list[int]:
    seen: dict[str, int] = {}
    out = []
    for s in spheres:
        out.append(seen.get(s.link, 0))
        seen[s.link] = out[-1] + 1
    return out


def _allocate(candidates: list[dict[int, tuple[float, list]]], budget: int) -> list[int]:
    """Sphere count of each link: greedy on the score decrease per added sphere."""
    counts = [min(c) for c in candidates]
    while True:
        best = None
        total = sum(counts)
        for k, cands in enumerate(candidates):
            for n, (score, _) in cands.items():
                if n > counts[k] and total - counts[k] + n <= budget:
                    gain = (cands[counts[k]][0] - score) / (n - counts[k])
                    if best is None or gain > best[0]:
                        best = (gain, k, n)
        if best is None or best[0] < MIN_GAIN:
            return counts
        counts[best[1]] = best[2]


# --------------------------------------------------------------------------------------------
# Geometry -> enclosing polytope
# --------------------------------------------------------------------------------------------


def _directions() -> np.ndarray:
    """(262, 3) unit directions: a Fibonacci sphere plus the six axis directions."""
    i = np.arange(_N_DIRECTIONS) + 0.5
    phi = np.arccos(1.0 - 2.0 * i / _N_DIRECTIONS)
    theta = np.pi * (1.0 + 5.0**0.5) * i
    fib = np.c_[np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)]
    return np.vstack([fib, np.eye(3), -np.eye(3)])


def _outer_polytope(support, n: int = 64) -> np.ndarray:
    """Vertices of ``{x : u.x <= support(u)}`` over ``n`` directions (contains the shape)."""
    u = _directions()[:: max(1, (_N_DIRECTIONS + 6) // n)]
    u = np.vstack([u, np.eye(3), -np.eye(3)])
    h = np.array([support(v) for v in u])
    return HalfspaceIntersection(np.c_[u, -h], np.zeros(3)).intersections


def _geometry_points(go) -> np.ndarray | tuple[np.ndarray, float]:
    """Points in the joint frame whose convex hull contains the geometry, or an exact sphere.

    Returns:
        (n, 3) [m] points, or ``(center (3,), radius)`` for a sphere primitive.

    Raises:
        ValueError: unsupported geometry type.
    """
    import coal

    g, placement = go.geometry, go.placement
    if isinstance(g, coal.Sphere):
        return placement.translation.copy(), float(g.radius)
    if hasattr(g, "vertices") and hasattr(g, "num_vertices"):        # BVHModel*
        local = np.asarray(g.vertices(), dtype=float).reshape(-1, 3)
    elif isinstance(g, coal.ConvexBase):
        local = np.asarray(g.points(), dtype=float).reshape(-1, 3)
    elif isinstance(g, coal.Box):
        local = np.array(list(itertools.product((-1.0, 1.0), repeat=3))) * np.asarray(g.halfSide, dtype=float)
    elif isinstance(g, coal.Capsule):
        r, hl = float(g.radius), float(g.halfLength)
        local = _outer_polytope(lambda u: r + hl * abs(u[2]))
    elif isinstance(g, coal.Cylinder):
        r, hl = float(g.radius), float(g.halfLength)
        local = _outer_polytope(lambda u: r * np.sqrt(max(0.0, 1.0 - u[2] ** 2)) + hl * abs(u[2]))
    else:
        raise ValueError(f"leg geometry {go.name!r}: cannot enclose a {type(g).__name__} in spheres")
    return local @ placement.rotation.T + placement.translation


# --------------------------------------------------------------------------------------------
# Fitting one link
# --------------------------------------------------------------------------------------------


def _link_candidates(go, directions: np.ndarray, medial: np.ndarray, max_spheres: int) -> dict[int, tuple[float, list]]:
    """Best fit of each sphere count for one geometry object.

    Args:
        go: pinocchio GeometryObject.
        directions: (D, 3) unit directions of the excess measure (joint frame).
        medial: (3,) unit direction towards the other leg at standing, in the joint frame.
        max_spheres: most cells of a grid.

    Returns:
        ``{n: (score [m], [(center (3,), radius), ...])}``.
    """
    pts = _geometry_points(go)
    if isinstance(pts, tuple):
        return {1: (0.0, [pts])}
    weights = W_MIN + (1.0 - W_MIN) * np.maximum(directions @ medial, 0.0) ** 2
    try:
        hull = ConvexHull(pts)
    except QhullError:  # flat or degenerate geometry: one enclosing sphere
        c = (pts.min(0) + pts.max(0)) / 2
        return {1: (np.inf, [(c, float(np.linalg.norm(pts - c, axis=1).max()) + RADIUS_PAD)])}
    return _fit_hull(hull, directions, weights, medial, max_spheres)


def _surface_axis(hull: ConvexHull) -> np.ndarray:
    """(3,) principal axis of the hull surface (largest second moment of area)."""
    tri = hull.points[hull.simplices]                                      # (F, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    mean = (area[:, None] * tri.mean(1)).sum(0) / area.sum()
    rel = tri - mean
    s = rel.sum(1)
    moment = np.einsum("f,fki,fkj->ij", area, rel, rel) + np.einsum("f,fi,fj->ij", area, s, s)
    return np.linalg.eigh(moment)[1][:, -1]


def _grid_frame(hull: ConvexHull, medial: np.ndarray) -> np.ndarray:
    """(3, 3) columns: principal axis, medial direction orthogonalised, their cross product."""
    a1 = _surface_axis(hull)
    a2 = medial - (medial @ a1) * a1
    if np.linalg.norm(a2) < 0.3:                  # medial direction along the link: any normal
        a2 = np.cross(a1, [1.0, 0.0, 0.0] if abs(a1[0]) < 0.9 else [0.0, 1.0, 0.0])
    a2 /= np.linalg.norm(a2)
    return np.c_[a1, a2, np.cross(a1, a2)]


def _grids(max_spheres: int) -> list[tuple[int, int, int]]:
    return [(a, b, c) for a in range(1, max_spheres + 1) for b in (1, 2) for c in (1, 2) if a * b * c <= max_spheres]


def _fit_hull(hull: ConvexHull, directions: np.ndarray, weights: np.ndarray, medial: np.ndarray,
              max_spheres: int) -> dict[int, tuple[float, list]]:
    planes = hull.equations                                   # (F, 4): n.x + b <= 0 inside
    verts = hull.points[hull.vertices]
    support = (verts @ directions.T).max(0)                   # (D,) hull support function
    axes = _grid_frame(hull, medial)
    u = verts @ axes
    lo, hi = u.min(0), u.max(0)
    rng = np.random.default_rng(0)
    # interior points: random convex combinations of hull vertices (inside the hull)
    inner = np.einsum("ij,ijk->ik", rng.dirichlet(np.ones(4), 3000), verts[rng.integers(0, len(verts), (3000, 4))])
    inner_u = inner @ axes
    out: dict[int, tuple[float, list]] = {}
    for grid in _grids(max_spheres):
        edges = [np.linspace(lo[a], hi[a], grid[a] + 1) for a in range(3)]
        edges = [np.r_[e[0] - 1e-9, e[1:-1], e[-1] + 1e-9] for e in edges]
        cells = []
        for idx in itertools.product(*(range(n) for n in grid)):
            c_lo = np.array([edges[a][idx[a]] for a in range(3)])
            c_hi = np.array([edges[a][idx[a] + 1] for a in range(3)])
            cell = _cell_vertices(planes, axes, c_lo, c_hi, inner, inner_u)
            if cell is not None:
                cells.append(_cell_sphere(cell, directions, support, weights))
        excess = np.max([directions @ c + r - support for c, r in cells], axis=0)     # (D,)
        score = float(np.max(weights * excess) + MEAN_WEIGHT * np.mean(np.maximum(excess, 0.0)))
        n = len(cells)
        if n not in out or score < out[n][0]:
            out[n] = (score, cells)
    return out


def _cell_vertices(planes: np.ndarray, axes: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                   inner: np.ndarray, inner_u: np.ndarray) -> np.ndarray | None:
    """Vertices (n, 3) of ``hull ∩ {lo <= axes^T x <= hi}``, or None when they do not meet.

    A cell thinner than ``_THIN`` is computed on the box grown by ``_GROW`` on every side
    (a superset, so its sphere still contains the cell).
    """
    inside = np.all((inner_u > lo) & (inner_u < hi), axis=1)
    if inside.sum() >= 4:
        halfspaces = _cell_halfspaces(planes, axes, lo, hi)
        try:
            return _vertices(halfspaces, inner[inside].mean(0))
        except QhullError:
            pass
    for grow in (0.0, _GROW):
        halfspaces = _cell_halfspaces(planes, axes, lo - grow, hi + grow)
        centre = _chebyshev_centre(halfspaces)
        if centre is None:                     # hull and box do not meet
            return None
        if centre[1] >= _THIN:
            return _vertices(halfspaces, centre[0])
    return None


def _cell_halfspaces(planes: np.ndarray, axes: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(H, 4) half-spaces ``A x + b <= 0`` of the cell: hull planes cutting the box, and the box."""
    box = np.r_[np.c_[axes.T, -hi], np.c_[-axes.T, lo]]                       # (6, 4)
    corners = np.array(list(itertools.product(*zip(lo, hi)))) @ axes.T       # (8, 3)
    cutting = (corners @ planes[:, :3].T + planes[:, 3]).max(0) > 0           # others: redundant
    return np.vstack([planes[cutting], box])


def _vertices(halfspaces: np.ndarray, interior: np.ndarray) -> np.ndarray:
    v = HalfspaceIntersection(halfspaces, interior).intersections
    return np.unique(np.round(v, 12), axis=0)


def _chebyshev_centre(halfspaces: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Centre and radius of the largest ball inside ``{x : A x + b <= 0}``; None if empty."""
    a, b = halfspaces[:, :3], halfspaces[:, 3]
    res = linprog(np.r_[0.0, 0.0, 0.0, -1.0], A_ub=np.c_[a, np.linalg.norm(a, axis=1)], b_ub=-b,
                  bounds=[(None, None)] * 3 + [(0.0, None)], method="highs")
    if not res.success or res.x[3] <= 0.0:
        return None
    return res.x[:3], float(res.x[3])


def _cell_sphere(cell: np.ndarray, directions: np.ndarray, support: np.ndarray,
                 weights: np.ndarray) -> tuple[np.ndarray, float]:
    """Sphere containing the cell's vertices that sticks out of the hull least (weighted).

    The centre minimises ``max_u w(u) (u.c + r(c) - h(u)) + _CENTRE_EPS r(c)``, a convex
    function of ``c`` with ``r(c)`` the largest distance to the cell's vertices and ``h``
    the hull's support function, by a pattern search; the radius is then exactly ``r(c)``
    (plus :data:`RADIUS_PAD`), so the sphere contains the cell whatever the search's accuracy.
    """
    lo, hi = cell.min(0), cell.max(0)
    diameter = float(np.linalg.norm(hi - lo))
    near = (support - (cell @ directions.T).max(0)) < diameter      # directions it can reach
    u, h, w = directions[near], support[near], weights[near]
    sq = (cell**2).sum(1)

    def objective(c: np.ndarray) -> np.ndarray:
        r = np.sqrt(np.maximum(((c**2).sum(1)[:, None] - 2.0 * c @ cell.T + sq).max(1), 0.0))
        sticking = (w * (c @ u.T + r[:, None] - h)).max(1) if len(u) else 0.0
        return sticking + _CENTRE_EPS * r

    centre = (lo + hi) / 2
    best = objective(centre[None])[0]
    step = (hi - lo).max() / 2
    for _ in range(_SEARCH_LEVELS):
        trial = centre + step * _SEARCH_GRID
        f = objective(trial)
        k = int(np.argmin(f))
        if f[k] < best:
            best, centre = f[k], trial[k]
        step /= 2
    radius = float(np.sqrt(((cell - centre) ** 2).sum(1).max())) + RADIUS_PAD
    return centre, radius


__all__ = ["LegProxies", "Sphere", "fit_leg_proxies", "leg_geometry_ids", "sphere_centers", "sphere_distances"]
