"""The synthetic dancer's body: example-robot-data's ``human`` model, its markers and leg IK.

The URDF is Y-up in its own frame (x forward, y up, z to the right). The free-flyer base
(``middle_pelvis``) is rotated by Rx(+90 deg) to stand in the z-up world (x forward, y left,
z up). All offsets below are in the *link* frames of the model (model coordinates: x
forward, y up, z right, so "left" is -z), in metres.

Sole frame (one per foot, rigid on the ``*_foot`` link): origin on the sole plane
(y = -0.077 m below the ankle joint, the lowest point of the foot mesh) right below the
horizontal midpoint of the HEE and TOE markers; axes x forward, y left, z up when the foot is
flat. With the sole frame at z = 0, roll = pitch = 0, the foot stands flat on the floor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..resources import erd_path

HUMAN_URDF = "human_description/robots/human.urdf"

#: Sole plane below the ankle joint [m] (foot mesh minimum, model y).
SOLE_Y = -0.077
#: Heel (back of the heel, 3.5 cm up) and toe (2nd metatarsal head, 2.5 cm up) markers, x [m].
HEEL_X, HEEL_UP = -0.075, 0.035
TOE_X, TOE_UP = 0.145, 0.025
#: Sole-frame origin in the foot link: below the HEE/TOE midpoint.
SOLE_X = 0.5 * (HEEL_X + TOE_X)
#: Foot outline in the foot link (heel back, toe tip), used to check floor clearance.
FOOT_HEEL_TIP = np.array([-0.064, SOLE_Y, 0.0])
FOOT_TOE_TIP = np.array([0.207, SOLE_Y, 0.0])

#: Rotation world <- model base (Rx(+90 deg)): model y (up) -> world z.
R_BASE = pin.utils.rotate("x", np.pi / 2)
#: Rotation foot link <- sole frame (Rx(-90 deg)).
R_FOOT_SOLE = pin.utils.rotate("x", -np.pi / 2)


def _lr(x: float, y: float, z_left: float) -> dict[str, tuple[float, float, float]]:
    """Left/right copies of an offset given for the left side (z_left < 0 = lateral)."""
    return {"L": (x, y, z_left), "R": (x, y, -z_left)}


def marker_table() -> list[tuple[str, str, np.ndarray]]:
    """Plug-in Gait markers as (name, link, offset in the link frame [m], model coords).

    Offsets put the marker centre ~7-10 mm outside the skin of the model's meshes.
    Upper arm, thigh and shank markers are placed asymmetrically (left/right at different
    heights), as Plug-in Gait recommends for automatic labelling.
    """
    rows: list[tuple[str, str, tuple[float, float, float]]] = []
    # head (middle_head frame at the cervical joint; skull from y = 0.02 to 0.26)
    rows += [("LFHD", "middle_head", (0.085, 0.175, -0.045)), ("RFHD", "middle_head", (0.085, 0.175, 0.045)),
             ("LBHD", "middle_head", (-0.085, 0.155, -0.05)), ("RBHD", "middle_head", (-0.085, 0.155, 0.05))]
    # trunk (middle_thorax frame, 0.223 m above the lumbar joint; neck at y = 0.25)
    rows += [("C7", "middle_thorax", (-0.065, 0.245, 0.0)), ("T10", "middle_thorax", (-0.125, 0.0, 0.0)),
             ("CLAV", "middle_thorax", (0.07, 0.215, 0.0)), ("STRN", "middle_thorax", (0.11, 0.03, 0.0)),
             ("RBAK", "middle_thorax", (-0.12, 0.12, 0.085))]
    for s, side in (("L", -1.0), ("R", 1.0)):
        lo = s.lower() + ("eft" if s == "L" else "ight")
        rows += [
            (f"{s}SHO", f"{lo}_clavicle", (0.0, -0.02, side * 0.205)),  # acromio-clavicular joint
            (f"{s}UPA", f"{lo}_upperarm", (-0.01, -0.11 if s == "L" else -0.17, side * 0.062)),
            (f"{s}ELB", f"{lo}_upperarm", (0.0, -0.276, side * 0.045)),  # lateral epicondyle
            (f"{s}FRM", f"{lo}_lowerarm", (0.0, -0.14, side * 0.05)),
            (f"{s}WRA", f"{lo}_lowerarm", (0.03, -0.28, side * 0.01)),  # radial styloid
            (f"{s}WRB", f"{lo}_lowerarm", (-0.03, -0.28, side * 0.01)),  # ulnar styloid
            (f"{s}FIN", f"{lo}_hand", (0.015, -0.08, side * 0.03)),  # 2nd metacarpal head
            (f"{s}ASI", "middle_pelvis", (0.095, -0.015, side * 0.12)),
            (f"{s}PSI", "middle_pelvis", (-0.11, 0.0, side * 0.045)),
            (f"{s}THI", f"{lo}_upperleg", (0.0, -0.27 if s == "L" else -0.20, side * 0.075)),
            (f"{s}KNE", f"{lo}_upperleg", (0.0, -0.43, side * 0.058)),  # lateral femoral epicondyle
            (f"{s}TIB", f"{lo}_lowerleg", (0.0, -0.22 if s == "L" else -0.28, side * 0.058)),
            (f"{s}ANK", f"{lo}_foot", (-0.005, 0.0, side * 0.042)),  # lateral malleolus
            (f"{s}HEE", f"{lo}_foot", (HEEL_X, SOLE_Y + HEEL_UP, 0.0)),
            (f"{s}TOE", f"{lo}_foot", (TOE_X, SOLE_Y + TOE_UP, 0.0)),
        ]
    order = ["LFHD", "RFHD", "LBHD", "RBHD", "C7", "T10", "CLAV", "STRN", "RBAK"]
    for s in "LR":
        order += [f"{s}{m}" for m in ("SHO", "UPA", "ELB", "FRM", "WRA", "WRB", "FIN")]
    order += ["LASI", "RASI", "LPSI", "RPSI"]
    for s in "LR":
        order += [f"{s}{m}" for m in ("THI", "KNE", "TIB", "ANK", "HEE", "TOE")]
    by = {n: (n, link, np.array(off, dtype=float)) for n, link, off in rows}
    return [by[n] for n in order]


PELVIS_MARKERS = ("LASI", "RASI", "LPSI", "RPSI")
LEG_JOINTS = ("hip_Z", "hip_X", "hip_Y", "knee_Z", "ankle_Z", "ankle_X")


@dataclass
class IKStats:
    """Leg IK summary over a whole motion."""

    max_pos_err: float  # [m] worst sole-frame position error
    max_rot_err: float  # [rad] worst sole-frame orientation error
    max_iters: int
    mean_iters: float


class HumanBody:
    """The ``human`` model with a free-flyer, sole frames, Plug-in Gait markers and leg IK."""

    def __init__(self) -> None:
        self.model = pin.buildModelFromUrdf(str(erd_path(HUMAN_URDF)), pin.JointModelFreeFlyer())
        self.data = self.model.createData()
        m = self.model
        self.foot_frame = {s: m.getFrameId(f"{s}_foot") for s in ("left", "right")}
        self.M_foot_sole = pin.SE3(R_FOOT_SOLE, np.array([SOLE_X, SOLE_Y, 0.0]))
        self.leg_idx_q = {s: np.array([m.joints[m.getJointId(f"{s}_{j}")].idx_q for j in LEG_JOINTS]) for s in ("left", "right")}
        self.leg_idx_v = {s: np.array([m.joints[m.getJointId(f"{s}_{j}")].idx_v for j in LEG_JOINTS]) for s in ("left", "right")}
        self.markers = marker_table()
        self.links = sorted({link for _, link, _ in self.markers})
        self.link_fid = [m.getFrameId(l) for l in self.links]
        self.marker_link = np.array([self.links.index(link) for _, link, _ in self.markers])
        self.marker_off = np.array([off for _, _, off in self.markers])
        self.marker_names = [n for n, _, _ in self.markers]
        # centroid of the four pelvis markers in the pelvis frame: the "waist" point
        self.waist_local = np.mean([off for n, _, off in self.markers if n in PELVIS_MARKERS], axis=0)

    # ------------------------------------------------------------------ joints
    def idx_q(self, joint: str) -> int:
        """Configuration index of a 1-DOF joint."""
        return int(self.model.joints[self.model.getJointId(joint)].idx_q)

    def neutral(self) -> np.ndarray:
        return pin.neutral(self.model)

    def base_q(self, waist_world: np.ndarray, R_pelvis: np.ndarray) -> np.ndarray:
        """Free-flyer q[0:7] putting the pelvis-marker centroid at ``waist_world`` [m].

        Args:
            waist_world: (3,) world position of the pelvis-marker centroid.
            R_pelvis: (3, 3) world rotation of the pelvis in z-up terms (x forward, y left);
                the model's Rx(+90 deg) is applied here.
        """
        R = R_pelvis @ R_BASE
        p = waist_world - R @ self.waist_local
        return np.concatenate([p, pin.Quaternion(R).coeffs()])

    # ------------------------------------------------------------------ IK
    def sole_placement(self, side: str) -> pin.SE3:
        """World placement of a sole frame from the current ``data`` (after kinematics)."""
        return self.data.oMf[self.foot_frame[side]] * self.M_foot_sole

    def solve_legs(self, q: np.ndarray, targets: dict[str, pin.SE3], tol: float = 1e-9, max_iter: int = 30) -> tuple[np.ndarray, int, float]:
        """Damped Newton on both sole frames (6 DOF each) with the base and upper body fixed.

        Args:
            q: (nq,) configuration; its leg joints are the warm start; modified copy returned.
            targets: ``{"left": SE3, "right": SE3}`` world sole placements.
        Returns:
            (q, iterations, final error norm of the 12-vector [m, rad]). ``self.data`` holds
            the kinematics of the returned q (frame placements updated).
        """
        m, d = self.model, self.data
        q = q.copy()
        err_n = np.inf
        it = 0
        for it in range(max_iter + 1):
            pin.computeJointJacobians(m, d, q)
            pin.updateFramePlacements(m, d)
            errs, Js = [], []
            for s in ("left", "right"):
                Mf = d.oMf[self.foot_frame[s]]
                Ms = Mf * self.M_foot_sole
                e = pin.log6(Ms.actInv(targets[s])).vector
                # Jacobian of the sole frame in its local frame
                Jf = pin.getFrameJacobian(m, d, self.foot_frame[s], pin.LOCAL)[:, self.leg_idx_v[s]]
                Js.append(self.M_foot_sole.inverse().toActionMatrix() @ Jf)
                errs.append(e)
            err_n = float(max(np.linalg.norm(errs[0]), np.linalg.norm(errs[1])))
            if err_n < tol or it == max_iter:
                break
            for s, e, J in zip(("left", "right"), errs, Js):
                lam = 1e-10 + 1e-4 * min(1.0, float(e @ e))
                dq = J.T @ np.linalg.solve(J @ J.T + lam * np.eye(6), e)
                nrm = np.linalg.norm(dq)
                if nrm > 0.3:
                    dq *= 0.3 / nrm
                q[self.leg_idx_q[s]] += dq
        return q, it, err_n

    def link_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """(L, 3, 3) rotations and (L, 3) translations of the marker links from ``data``."""
        d = self.data
        R = np.array([d.oMf[f].rotation for f in self.link_fid])
        p = np.array([d.oMf[f].translation for f in self.link_fid])
        return R, p

    def markers_from_links(self, R: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Marker positions [m] from link poses: R (N, L, 3, 3), p (N, L, 3) -> (N, M, 3)."""
        Rm = R[:, self.marker_link]
        return np.einsum("nmij,mj->nmi", Rm, self.marker_off) + p[:, self.marker_link]

    def foot_outline(self, side: str) -> np.ndarray:
        """(2, 3) world positions of the heel back and the toe tip on the sole, from ``data``."""
        M = self.data.oMf[self.foot_frame[side]]
        return np.array([M.act(FOOT_HEEL_TIP), M.act(FOOT_TOE_TIP)])

    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        return self.model.lowerPositionLimit.copy(), self.model.upperPositionLimit.copy()
