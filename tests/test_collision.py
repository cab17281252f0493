"""SelfCollision: filtered collision pairs and signed distances (Talos, G1)."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

from ocp_dance.robots import load_robot
from ocp_dance.robots.collision import SelfCollision
from ocp_dance.robots.stance import joint_axis

ROBOTS = ("talos", "g1")


@pytest.fixture(scope="module", params=ROBOTS)
def checker(request):
    return SelfCollision(load_robot(request.param))


def crossed_legs_q(robot):
    """Standing posture with the left hip roll driven 0.5 rad toward the right leg.

    The hip roll joint is the one of the first three left-leg joints whose axis is closest to
    the world x axis; the sign moves the left foot toward -y (under/past the right leg).
    """
    m = robot.model
    q = robot.standing_q()
    ids = [m.getJointId(j) for j in robot.leg_joints["left"][:3]]
    axes = [joint_axis(m, j, q, world=True) for j in ids]
    k = int(np.argmax([abs(a[0]) for a in axes]))
    iq = m.joints[ids[k]].idx_q
    q[iq] -= np.sign(axes[k][0]) * 0.5
    assert m.lowerPositionLimit[iq] <= q[iq] <= m.upperPositionLimit[iq]
    return q


def leg_pair_mask(sc):
    """Pairs with one geometry on each leg chain (left-leg joint subtree vs right-leg subtree)."""
    r = sc.robot
    m = r.model
    sides = []
    for side in ("left", "right"):
        root = m.getJointId(r.leg_joints[side][0])
        sides.append({j for j in range(m.njoints) if root in m.supports[j]})
    out = []
    for cp in sc.geom.collisionPairs:
        ja = sc.geom.geometryObjects[cp.first].parentJoint
        jb = sc.geom.geometryObjects[cp.second].parentJoint
        out.append((ja in sides[0] and jb in sides[1]) or (ja in sides[1] and jb in sides[0]))
    return np.array(out)


def test_counts_consistent(checker):
    c = checker.counts
    g = checker.geom
    same_joint = sum(g.geometryObjects[i].parentJoint == g.geometryObjects[j].parentJoint
                     for i in range(g.ngeoms) for j in range(i))
    assert c.total == g.ngeoms * (g.ngeoms - 1) // 2 - same_joint  # addAllCollisionPairs skips those
    assert c.active == c.total - c.srdf_removed - c.adjacent_removed - c.standing_removed
    assert c.active == len(checker.pairs()) == len(checker.geom.collisionPairs) > 0
    assert len(checker.standing_touching) == c.standing_removed
    text = checker.describe()
    assert f"{c.total} pairs" in text and f"active {c.active}" in text
    print("\n" + text)


def test_no_adjacent_pairs(checker):
    m = checker.robot.model
    for cp in checker.geom.collisionPairs:
        ja = checker.geom.geometryObjects[cp.first].parentJoint
        jb = checker.geom.geometryObjects[cp.second].parentJoint
        assert ja != jb and m.parents[ja] != jb and m.parents[jb] != ja


def _urdf_bodies(urdf_path):
    """From the URDF's XML alone: each link's rigid body (links joined by fixed joints are one
    body, named by its top link), each body's parent body, and the bodies with a <collision>."""
    import xml.etree.ElementTree as ET

    root = ET.parse(urdf_path).getroot()
    parent, fixed = {}, {}
    for j in root.findall("joint"):
        c, p = j.find("child").get("link"), j.find("parent").get("link")
        parent[c], fixed[c] = p, j.get("type") == "fixed"

    def body(link):
        while fixed.get(link, False):
            link = parent[link]
        return link

    shaped = {body(link.get("name")) for link in root.findall("link") if link.find("collision") is not None}
    bparent = {body(c): body(p) for c, p in parent.items() if not fixed[c]}
    return body, bparent, shaped


@pytest.mark.parametrize("name", ["talos", "g1", "icub"])
def test_links_joined_through_shapeless_links_are_adjacent(name):
    """A pair is checked only if a link with a shape lies between its two links (or they are on
    different branches); links joined through shapeless links only (iCub's upper arm and forearm
    across the elbow's link) are adjacent. Checked against the URDF's own link tree."""
    r = load_robot(name)
    sc = SelfCollision(r, use_srdf=False)
    body, bparent, shaped = _urdf_bodies(r.urdf_path)

    def chain_up(b):
        out = [b]
        while out[-1] in bparent:
            out.append(bparent[out[-1]])
        return out

    def adjacent(a, b):
        for lo, hi in ((a, b), (b, a)):
            up = chain_up(lo)
            if hi in up:
                return not any(x in shaped for x in up[1:up.index(hi)])
        return False

    m, g = r.model, r.geometry_model
    link = {go.name: body(m.frames[go.parentFrame].name) for go in g.geometryObjects}
    active = {frozenset(p) for p in sc.pairs()}
    touching = {frozenset((a, b)) for a, b, _ in sc.standing_touching}
    n_adj = 0
    for i in range(g.ngeoms):
        for k in range(i):
            pair = frozenset((g.geometryObjects[i].name, g.geometryObjects[k].name))
            la, lb = link[g.geometryObjects[i].name], link[g.geometryObjects[k].name]
            if la == lb or adjacent(la, lb):
                n_adj += 1
                assert pair not in active, sorted(pair)
            else:  # checked, unless it touches at standing
                assert (pair in active) != (pair in touching), sorted(pair)
    same_joint = g.ngeoms * (g.ngeoms - 1) // 2 - sc.counts.total
    assert n_adj == same_joint + sc.counts.adjacent_removed
    if name == "icub":
        assert adjacent(link["l_upper_arm_0"], link["l_forearm_0"])


def test_standing_min_distance_positive(checker):
    d, pair = checker.min_distance(checker.robot.standing_q())
    print(f"\n{checker.robot.name}: standing min distance {d * 1e3:.2f} mm between {pair}")
    assert d > 0
    assert pair in checker.pairs()
    assert np.isclose(d, checker.distances(checker.robot.standing_q()).min())


def test_crossed_legs_collide(checker):
    r = checker.robot
    mask = leg_pair_mask(checker)
    assert mask.any()
    d_stand = checker.distances(r.standing_q())[mask].min()
    q = crossed_legs_q(r)
    d_cross = checker.distances(q)[mask].min()
    d_min, pair = checker.min_distance(q)
    print(f"\n{r.name}: left-right leg distance standing {d_stand * 1e3:.2f} mm, crossed {d_cross * 1e3:.2f} mm; "
          f"min {d_min * 1e3:.2f} mm {pair}")
    assert d_stand > 0
    assert d_cross <= 0
    assert d_min <= 0


def test_srdf_reduces_talos_pairs():
    robot = load_robot("talos")
    assert robot.srdf_path is not None
    with_srdf = SelfCollision(robot)
    without = SelfCollision(robot, use_srdf=False)
    assert with_srdf.counts.srdf_removed > 0
    assert without.counts.srdf_removed == 0
    assert with_srdf.counts.total == without.counts.total
    assert with_srdf.counts.active < without.counts.active
    assert set(with_srdf.pairs()) < set(without.pairs())
    # the robot's own geometry model is left untouched
    assert len(robot.geometry_model.collisionPairs) == 0


def test_g1_has_no_srdf():
    sc = SelfCollision(load_robot("g1"))
    assert sc.robot.srdf_path is None and sc.counts.srdf_removed == 0


@pytest.mark.parametrize("crossed", [False, True])
def test_distance_matches_direct_coal(checker, crossed):
    """Closest pair's distance against coal.distance on placements from forward kinematics."""
    r = checker.robot
    q = crossed_legs_q(r) if crossed else r.standing_q()
    d_all = checker.distances(q)
    mask = leg_pair_mask(checker) if crossed else np.ones(len(d_all), bool)
    # the closest pair that is still apart (coal reports 0 for overlapping meshes)
    cand = np.where(mask & (d_all > 0))[0]
    k = int(cand[np.argmin(d_all[cand])])
    cp = checker.geom.collisionPairs[k]
    data = r.model.createData()
    pin.forwardKinematics(r.model, data, q)
    ref = []
    for i in (cp.first, cp.second):
        go = checker.geom.geometryObjects[i]
        M = data.oMi[go.parentJoint] * go.placement
        ref.append((go.geometry, coal.Transform3s(M.rotation, M.translation)))
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    d_ref = coal.distance(ref[0][0], ref[0][1], ref[1][0], ref[1][1], req, res)
    print(f"\n{r.name}: {checker.pairs()[k]} SelfCollision {d_all[k] * 1e3:.4f} mm, coal {d_ref * 1e3:.4f} mm")
    assert d_ref > 0
    assert abs(d_all[k] - d_ref) < 1e-6
