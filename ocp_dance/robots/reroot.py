"""A URDF re-rooted at another link, for robots whose legs do not start at the URDF's root link
(a trunk-rooted tree whose legs hang below a waist joint, a root link at the floor): the
robot TOML's ``root_link`` names the link the loader makes the root (the free-flyer's body).

>>> from ocp_dance.robots.reroot import reroot_urdf
>>> xml = reroot_urdf("t1.urdf", "Waist")   # the same robot, rooted at Waist

The tree is turned over along the path from the old root to ``link``: each joint on it becomes
its child's parent's child. A URDF joint's frame is its child link's frame and its axis passes
through that frame's origin, so a link that becomes a child across a reversed joint has its
frame moved (translated, not turned) to that joint's axis point, and everything given in that
link's frame (inertial, visual and collision origins, the origins of its other child joints) is
re-expressed there. A reversed revolute or prismatic joint keeps its limits and the meaning of
its value: its axis is ``-R a`` (``R`` the joint origin's rotation, ``a`` its axis), so every
joint angle of the re-rooted robot is the URDF's. Fixed joints are reversed the same way;
floating and planar joints on the path are refused. Relative mesh file names are made absolute
(the text is read from a string, not beside the file); ``package://`` names are kept.

The links of the re-rooted model are where the URDF's are (checked against Pinocchio on the
original URDF in ``tests/test_reroot.py``); :data:`URDF_ROOT_FRAME` names a frame added at the
URDF's own root link frame, for exports that replay on the unmodified URDF.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin

#: name of the massless link added at the URDF's own root link frame (fixed to that link)
URDF_ROOT_FRAME = "ocp_dance_urdf_root"


def _floats(text: str | None, n: int = 3) -> np.ndarray:
    if not text:
        return np.zeros(n)
    v = np.array([float(x) for x in text.split()], float)
    if v.shape != (n,):
        raise ValueError(f"expected {n} numbers, got {text!r}")
    return v


def _origin(el: ET.Element) -> tuple[np.ndarray, np.ndarray]:
    """(R, p) of an element's ``<origin>`` (identity when it has none)."""
    o = el.find("origin")
    if o is None:
        return np.eye(3), np.zeros(3)
    return pin.rpy.rpyToMatrix(*_floats(o.get("rpy"))), _floats(o.get("xyz"))


def _fmt(v: np.ndarray) -> str:
    return " ".join(f"{x:.17g}" for x in (np.where(np.abs(v) < 1e-15, 0.0, v)))


def _set_origin(el: ET.Element, R: np.ndarray, p: np.ndarray) -> None:
    o = el.find("origin")
    if o is None:
        o = ET.Element("origin")
        el.insert(0, o)
    o.set("xyz", _fmt(p))
    o.set("rpy", _fmt(pin.rpy.matrixToRpy(R)))


def _shift(el: ET.Element, s: np.ndarray) -> None:
    """Re-express ``el``'s origin in its link's frame moved by ``s`` (a pure translation)."""
    R, p = _origin(el)
    _set_origin(el, R, p - s)


def _absolute_meshes(root: ET.Element, here: Path) -> None:
    for m in root.iter("mesh"):
        f = m.get("filename", "")
        if f and "://" not in f and not Path(f).is_absolute():
            m.set("filename", str((here / f).resolve()))


def urdf_root_link(urdf: str | Path) -> str:
    """The name of the URDF's root link (the one link that is no joint's child)."""
    root = ET.parse(urdf).getroot()
    children = {j.find("child").get("link") for j in root.findall("joint")}
    roots = [link.get("name") for link in root.findall("link") if link.get("name") not in children]
    if len(roots) != 1:
        raise ValueError(f"{urdf}: {len(roots)} root links ({', '.join(roots[:5])}); a URDF is one tree")
    return roots[0]


def reroot_urdf(urdf: str | Path, link: str) -> str:
    """The URDF text of ``urdf`` re-rooted at ``link`` (module docstring), with the
    :data:`URDF_ROOT_FRAME` link fixed at the old root link's frame.

    Raises:
        ValueError: (one line) ``link`` is not a link of the URDF, or a floating or planar joint
            lies between it and the root.
    """
    urdf = Path(urdf)
    tree = ET.parse(urdf)
    root = tree.getroot()
    links = {el.get("name"): el for el in root.findall("link")}
    if link not in links:
        near = ", ".join(sorted(links)[:12])
        raise ValueError(f"{urdf}: root_link {link!r} is not a link of the URDF (links: {near}"
                         + (", ..." if len(links) > 12 else "") + ")")
    joints = root.findall("joint")
    parent_joint = {j.find("child").get("link"): j for j in joints}
    old_root = urdf_root_link(urdf)
    _absolute_meshes(root, urdf.parent)
    path = []  # the joints from `link` up to the old root
    cur = link
    while cur in parent_joint:
        j = parent_joint[cur]
        if j.get("type") in ("floating", "planar"):
            raise ValueError(f"{urdf}: root_link {link!r}: the {j.get('type')} joint {j.get('name')!r} lies between it "
                             f"and the root link {old_root!r}; only revolute, continuous, prismatic and fixed joints "
                             "can be turned over")
        path.append(j)
        cur = j.find("parent").get("link")
    # each link that becomes a child moves its frame to the axis point of the joint it hung from
    shift = {j.find("parent").get("link"): _origin(j)[1] for j in path}
    on_path = {id(j) for j in path}
    for name, s in shift.items():
        for el in links[name]:
            if el.tag in ("inertial", "visual", "collision"):
                _shift(el, s)
        for j in joints:
            if id(j) not in on_path and j.find("parent").get("link") == name:
                _shift(j, s)
    for j in path:
        c, p = j.find("child"), j.find("parent")
        child, parent = c.get("link"), p.get("link")
        R, _ = _origin(j)
        _set_origin(j, R.T, -shift.get(child, np.zeros(3)))
        c.set("link", parent)
        p.set("link", child)
        ax = j.find("axis")
        if j.get("type") != "fixed":
            a = _floats(ax.get("xyz")) if ax is not None else np.array([1.0, 0.0, 0.0])
            if ax is None:
                ax = ET.SubElement(j, "axis")
            ax.set("xyz", _fmt(-R @ a))
    # the URDF's own root link frame, for exports: fixed to the old root where its frame was
    ET.SubElement(root, "link", name=URDF_ROOT_FRAME)
    fj = ET.SubElement(root, "joint", name=URDF_ROOT_FRAME + "_joint", type="fixed")
    ET.SubElement(fj, "parent", link=old_root)
    ET.SubElement(fj, "child", link=URDF_ROOT_FRAME)
    ET.SubElement(fj, "origin", xyz=_fmt(-shift.get(old_root, np.zeros(3))), rpy="0 0 0")
    return ET.tostring(root, encoding="unicode")


__all__ = ["URDF_ROOT_FRAME", "reroot_urdf", "urdf_root_link"]
