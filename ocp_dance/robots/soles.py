"""Sole rectangle measured from a foot's collision geometry.

The sole of a foot is the bottom face of the collision geometry attached to the foot link:
the points of that geometry that lie within a small band above its lowest point, expressed
in the sole frame (z axis normal to the sole, pointing up out of the floor). The rectangle
is their axis-aligned bounding box in the sole frame's (x, y) plane.

Supported coal geometries: triangle meshes (``BVHModel*``), convex hulls (``Convex``),
boxes, spheres, capsules and cylinders. Other shapes are ignored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

BOTTOM_BAND = 0.002  # [m] points within this height of the lowest one belong to the sole


@dataclass(frozen=True)
class SoleMeasurement:
    """Bottom-face rectangle of a foot, in its sole frame.

    Attributes:
        frame: sole frame name.
        centre: (3,) [m] rectangle centre in the sole frame (z = the lowest point's height).
        size: (2,) [m] rectangle [length along x, width along y].
        points: (n, 3) [m] the bottom-face points used, in the sole frame.
        geometries: names of the collision objects measured.
    """

    frame: str
    centre: np.ndarray
    size: np.ndarray
    points: np.ndarray
    geometries: tuple[str, ...]


def _circle(centre: np.ndarray, axis: np.ndarray, radius: float, n: int = 48) -> np.ndarray:
    """(n, 3) points on the circle of ``radius`` [m] around ``axis`` through ``centre``."""
    axis = axis / np.linalg.norm(axis)
    e1 = np.cross(axis, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.cross(axis, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return centre + radius * (np.outer(np.cos(a), e1) + np.outer(np.sin(a), e2))


def geometry_points(geometry: object, placement: pin.SE3) -> np.ndarray:
    """Candidate lowest points of one coal geometry, in the frame where ``placement`` puts it.

    Args:
        geometry: a coal collision geometry.
        placement: pose of the geometry in the target (sole) frame.

    Returns:
        (n, 3) [m] points in the target frame; (0, 3) for unsupported shapes. For round
        shapes the points are the lowest ones along the target frame's -z.
    """
    import coal

    R, p = placement.rotation, placement.translation
    down = np.array([0.0, 0.0, -1.0])
    if hasattr(geometry, "vertices") and hasattr(geometry, "num_vertices"):  # BVHModel*
        local = np.asarray(geometry.vertices(), dtype=float).reshape(-1, 3)
    elif isinstance(geometry, coal.ConvexBase):
        local = np.asarray(geometry.points(), dtype=float).reshape(-1, 3)
    elif isinstance(geometry, coal.Box):
        h = np.asarray(geometry.halfSide, dtype=float)
        local = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    elif isinstance(geometry, coal.Sphere):
        return (p + geometry.radius * down)[None, :]
    elif isinstance(geometry, (coal.Capsule, coal.Cylinder)):
        axis = R[:, 2]
        ends = [p + s * geometry.halfLength * axis for s in (-1.0, 1.0)]
        if isinstance(geometry, coal.Capsule):
            return np.array([e + geometry.radius * down for e in ends])
        return np.vstack([_circle(e, axis, geometry.radius) for e in ends])
    else:
        return np.zeros((0, 3))
    return local @ R.T + p


def measure_sole(
    model: pin.Model, geom_model: pin.GeometryModel, frame: str, band: float = BOTTOM_BAND
) -> SoleMeasurement:
    """Measure the bottom-face rectangle of the foot carrying ``frame``.

    The geometry measured is every collision object attached to the same joint as the sole
    frame (the foot link and anything rigidly fixed to it).

    Args:
        model: Pinocchio model.
        geom_model: its collision geometry model.
        frame: sole frame name (z axis normal to the sole, pointing up).
        band: [m] height band above the lowest point that counts as the bottom face.

    Returns:
        The rectangle centre (3,) and size (2,) [length, width] in the sole frame.

    Raises:
        ValueError: the frame is unknown or no supported geometry is attached to the foot.
    """
    if not model.existFrame(frame):
        raise ValueError(f"frame {frame!r} not in the model")
    f = model.frames[model.getFrameId(frame)]
    joint_to_sole = f.placement  # sole frame in its parent joint's frame
    chunks, names = [], []
    for go in geom_model.geometryObjects:
        if go.parentJoint != f.parentJoint:
            continue
        pts = geometry_points(go.geometry, joint_to_sole.actInv(go.placement))
        if len(pts):
            chunks.append(pts)
            names.append(go.name)
    if not chunks:
        raise ValueError(f"no supported collision geometry on the foot of frame {frame!r}")
    pts = np.vstack(chunks)
    zmin = float(pts[:, 2].min())
    bottom = pts[pts[:, 2] <= zmin + band]
    lo, hi = bottom[:, :2].min(axis=0), bottom[:, :2].max(axis=0)
    centre = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, zmin])
    return SoleMeasurement(frame, centre, hi - lo, bottom, tuple(names))
