"""Sphere proxies of the legs: coverage, conservativeness against the mesh checker, frames.

Measured (seeded; 30 configurations: the 12 leg joints of the standing posture perturbed by
up to +/-0.4 rad, clipped to the limits; gap = evaluator distance - proxy distance, the
evaluator being SelfCollision restricted to left-vs-right pairs of the fitted links):

    talos: 17 spheres per leg (thigh 4, shin 5, ankle 2, foot 6 = 3 x 2 grid), 287 pairs,
           standing min 1.8 mm. Closest-pair gap median 11 mm; per covered link pair median
           23 mm, min 0.4 mm. Two thigh sphere pairs (hip-pitch caps) overlap when standing
           and are dropped: in 6 of 30 configurations the caps are closer than every kept
           pair (by up to 20 mm), never touching unnoticed.
    g1:    13-14 spheres per leg (feet: the URDF's 4 sphere primitives each, copied),
           182 pairs, standing min 119 mm, nothing dropped. Closest-pair gap median 12 mm,
           min 3.9 mm; per covered link pair median 7 mm (min 0: the feet are exact).
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial import ConvexHull

from ocp_dance.robots import load_robot
from ocp_dance.robots.collision import SelfCollision
from ocp_dance.robots.proxies import LegProxies, _link_candidates, fit_leg_proxies, leg_geometry_ids, sphere_distances

ROBOTS = ("talos", "g1")
TOL = 1e-4          # [m] slack for coal's GJK distances
N_CONFIGS = 30
AMPLITUDE = 0.4     # [rad]


@pytest.fixture(scope="module", params=ROBOTS)
def fitted(request):
    robot = load_robot(request.param)
    return robot, fit_leg_proxies(robot)


@pytest.fixture(scope="module")
def checker(fitted):
    return SelfCollision(fitted[0])


def geometry_by_name(robot):
    return {go.name: go for go in robot.geometry_model.geometryObjects}


def random_leg_configurations(robot, n=N_CONFIGS, amplitude=AMPLITUDE, seed=0):
    m = robot.model
    q0 = robot.standing_q()
    iq = robot.leg_q.ravel()
    lo, hi = m.lowerPositionLimit[iq], m.upperPositionLimit[iq]
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = q0.copy()
        q[iq] = np.clip(q0[iq] + rng.uniform(-amplitude, amplitude, iq.size), lo, hi)
        out.append(q)
    return out


def link_pair_distances(proxies: LegProxies, d: np.ndarray) -> dict[tuple[str, str], float]:
    """Smallest kept-pair distance of each (left link, right link)."""
    out: dict[tuple[str, str], float] = {}
    for (i, j), dk in zip(proxies.pairs, d):
        key = (proxies.spheres[i].link, proxies.spheres[j].link)
        out[key] = min(out.get(key, np.inf), float(dk))
    return out


def partially_covered(proxies: LegProxies) -> set[tuple[str, str]]:
    """(left link, right link) pairs with at least one sphere pair dropped."""
    left = [k for k, s in enumerate(proxies.spheres) if s.side == "left"]
    right = [k for k, s in enumerate(proxies.spheres) if s.side == "right"]
    kept = {tuple(p) for p in proxies.pairs.tolist()}
    return {(proxies.spheres[i].link, proxies.spheres[j].link) for i in left for j in right if (i, j) not in kept}


def evaluator_leg_pairs(sc: SelfCollision, proxies: LegProxies):
    """Indices of the checker's active pairs between fitted links of opposite legs, as (left, right)."""
    side = {s.link: s.side for s in proxies.spheres}
    idx, names = [], []
    for k, (a, b) in enumerate(sc.pairs()):
        if a in side and b in side and side[a] != side[b]:
            idx.append(k)
            names.append((a, b) if side[a] == "left" else (b, a))
    return np.array(idx, dtype=int), names


# --------------------------------------------------------------------------------------------


def test_structure(fitted):
    robot, p = fitted
    print("\n" + robot.name + ": " + p.describe())
    ids = leg_geometry_ids(robot)
    names = {side: {robot.geometry_model.geometryObjects[k].name for k in ids[side]} for side in ids}
    assert {s.link for s in p.spheres} == names["left"] | names["right"]       # every leg link fitted
    for s in p.spheres:
        assert s.link in names[s.side] and s.radius > 0 and s.center.shape == (3,)
        go = geometry_by_name(robot)[s.link]
        assert robot.model.getJointId(s.joint) == go.parentJoint
        with pytest.raises(ValueError):
            s.center[0] = 1.0                                                  # read-only
    for side in ("left", "right"):
        assert sum(s.side == side for s in p.spheres) <= 20
    assert max(p.counts().values()) <= 6
    # pairs: left sphere vs right sphere only, no duplicates
    assert p.pairs.ndim == 2 and p.pairs.shape[1] == 2 and len(p.pairs) > 0
    assert all(p.spheres[i].side == "left" and p.spheres[j].side == "right" for i, j in p.pairs)
    assert len({tuple(x) for x in p.pairs.tolist()}) == len(p.pairs)
    n_left = sum(s.side == "left" for s in p.spheres)
    n_dropped_pairs = sum(note.startswith("pair ") for note in p.dropped)
    assert len(p.pairs) + n_dropped_pairs == n_left * (len(p.spheres) - n_left)


def test_vertices_inside_spheres(fitted):
    """Every mesh vertex, and points spread over each convex hull's faces, lie in a sphere of its link."""
    robot, p = fitted
    geoms = geometry_by_name(robot)
    rng = np.random.default_rng(1)
    for link in p.counts():
        mine = [s for s in p.spheres if s.link == link]
        c = np.array([s.center for s in mine])
        r = np.array([s.radius for s in mine])
        go = geoms[link]
        g = go.geometry
        if isinstance(g, coal.Sphere):           # a primitive sphere: kept as it is
            assert any(np.linalg.norm(go.placement.translation - ci) + g.radius <= ri + 1e-12
                       for ci, ri in zip(c, r))
            continue
        local = np.asarray(g.vertices(), dtype=float)
        v = local @ go.placement.rotation.T + go.placement.translation         # joint frame
        hull = ConvexHull(v)
        tri = hull.points[hull.simplices]
        w = rng.dirichlet(np.ones(3), (len(tri), 20))                             # 20 per face
        face_pts = np.einsum("fkj,fji->fki", w, tri).reshape(-1, 3)
        for pts in (v, face_pts):
            inside = (np.linalg.norm(pts[:, None, :] - c[None], axis=2) <= r).any(axis=1)
            assert inside.all(), f"{link}: {np.sum(~inside)} points outside"


def test_conservative_against_mesh_checker(fitted, checker):
    """Proxy distance <= evaluator distance (<= 0 when the meshes touch), per covered link pair.

    Link pairs with a sphere pair dropped (overlapping at standing) are not asserted per pair;
    over the sampled configurations they never hide a contact: whenever the meshes touch, some
    kept pair overlaps too.
    """
    robot, p = fitted
    idx, names = evaluator_leg_pairs(checker, p)
    assert len(idx) > 0
    partial = partially_covered(p)
    closest_gaps, pair_gaps, distance_misses = [], [], 0
    for q in random_leg_configurations(robot):
        d_mesh = checker.distances(q)[idx]
        d_prox = link_pair_distances(p, sphere_distances(robot, p, q))
        for (a, b), dm in zip(names, d_mesh):
            if (a, b) in partial:
                continue
            assert d_prox[(a, b)] <= max(dm, 0.0) + TOL, f"{a} - {b}: proxies {d_prox[(a, b)]:.4f} m, mesh {dm:.4f} m"
            if dm > 0:
                pair_gaps.append(dm - d_prox[(a, b)])
        k = int(np.argmin(d_mesh))
        prox_min = min(d_prox.values())
        if d_mesh[k] <= 0:
            assert prox_min <= 0, f"contact of {names[k]} missed: proxies {prox_min:.4f} m"
        elif prox_min > d_mesh[k] + TOL:
            distance_misses += 1
            assert names[k] in partial     # only a pair with a dropped sphere pair may be closer
        if d_mesh[k] > 0:
            closest_gaps.append(d_mesh[k] - prox_min)
    closest_gaps, pair_gaps = np.array(closest_gaps), np.array(pair_gaps)
    print(f"\n{robot.name}: {len(closest_gaps)}/{N_CONFIGS} configurations apart; closest mesh pair - closest "
          f"proxy pair: median {np.median(closest_gaps) * 1e3:.1f} mm, min {closest_gaps.min() * 1e3:.1f} mm, "
          f"max {closest_gaps.max() * 1e3:.1f} mm ({distance_misses} closer via {sorted(partial)}); per covered link "
          f"pair: median {np.median(pair_gaps) * 1e3:.1f} mm, min {pair_gaps.min() * 1e3:.2f} mm")
    assert len(closest_gaps) >= 5
    assert np.median(closest_gaps) < 0.04
    assert pair_gaps.min() >= -TOL


def test_standing_pairs_apart(fitted):
    robot, p = fitted
    q0 = robot.standing_q()
    d = sphere_distances(robot, p, q0)
    print(f"\n{robot.name}: standing min pair distance {d.min() * 1e3:.1f} mm over {len(d)} pairs")
    assert np.all(d > 0)
    # every dropped pair overlaps at standing
    every = np.array([(i, j) for i, si in enumerate(p.spheres) for j, sj in enumerate(p.spheres)
                      if si.side == "left" and sj.side == "right"])
    d_all = sphere_distances(robot, LegProxies(p.spheres, every, ()), q0)
    assert np.sum(d_all <= 0) == sum(note.startswith("pair ") for note in p.dropped)


def test_distances_match_geometry_placements(fitted):
    """sphere_distances against centres carried by the collision objects' world placements."""
    robot, p = fitted
    m, geom = robot.model, robot.geometry_model
    index = {go.name: k for k, go in enumerate(geom.geometryObjects)}
    data, gdata = m.createData(), geom.createData()
    for q in [robot.standing_q()] + random_leg_configurations(robot, n=3, seed=7):
        pin.updateGeometryPlacements(m, data, geom, gdata, q)
        world = []
        for s in p.spheres:
            k = index[s.link]
            local = geom.geometryObjects[k].placement.actInv(s.center)            # geometry frame
            world.append(gdata.oMg[k].act(local))
        world = np.array(world)
        ref = np.array([np.linalg.norm(world[i] - world[j]) - p.spheres[i].radius - p.spheres[j].radius
                        for i, j in p.pairs])
        np.testing.assert_allclose(sphere_distances(robot, p, q), ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("shape", ["box", "capsule", "cylinder"])
def test_primitives_enclosed(shape):
    """Points sampled inside box/capsule/cylinder primitives lie in every candidate fit."""
    rng = np.random.default_rng(2)
    r, hl = 0.05, 0.15
    if shape == "box":
        g, half = coal.Box(0.1, 0.2, 0.4), np.array([0.05, 0.1, 0.2])
        x = rng.uniform(-half, half, (5000, 3))
    else:
        g = coal.Capsule(r, 2 * hl) if shape == "capsule" else coal.Cylinder(r, 2 * hl)
        x = rng.uniform([-r, -r, -hl - r], [r, r, hl + r], (20000, 3))
        z = np.clip(x[:, 2], -hl, hl)
        if shape == "capsule":
            x = x[np.linalg.norm(x - np.c_[0 * z, 0 * z, z], axis=1) <= r]
        else:
            x = x[(np.linalg.norm(x[:, :2], axis=1) <= r) & (np.abs(x[:, 2]) <= hl)]
    placement = pin.SE3(pin.utils.rotate("x", 0.3) @ pin.utils.rotate("z", 0.5), np.array([0.1, -0.05, 0.2]))
    go = pin.GeometryObject("g", 0, placement, g)
    x = x @ placement.rotation.T + placement.translation                         # joint frame
    directions = np.vstack([np.eye(3), -np.eye(3), rng.normal(size=(60, 3))])
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    fits = _link_candidates(go, directions, np.array([0.0, 1.0, 0.0]), 6)
    assert sorted(fits) == [1, 2, 3, 4, 5, 6]
    for score, spheres in fits.values():
        c = np.array([s[0] for s in spheres])
        rad = np.array([s[1] for s in spheres])
        assert (np.linalg.norm(x[:, None] - c[None], axis=2) <= rad).any(axis=1).all()
