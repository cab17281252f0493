"""Symmetric double-support stances computed by inverse kinematics on the Pinocchio model.

A stance has the root (waist) upright with zero yaw at (x_r, 0, z_r) in the world, both sole
centres on the floor (z = 0) at (0, +y_f, 0) and (0, -y_f, 0), soles flat and parallel to
the world x axis, and the upper body at a given pose. The free quantities are the twelve
leg joints, x_r and z_r; they are fixed by the two sole placements (12 equations), a
sagittal rule (the whole-body CoM above the sole centres, or a given sole x in the root
frame) and either the root height z_r or a knee angle (the straighter knee's, when the legs
differ: :meth:`StanceSolver.knee_stance`).

Solved by Levenberg-Marquardt with a finite-difference Jacobian (14 unknowns), to a residual
below 1e-10 (m, rad).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.optimize import brentq

TOL = 1e-10  # [m, rad] residual norm accepted as exact


class StanceError(ValueError):
    """No stance satisfies the constraints (unreachable height, singular legs, ...)."""


@dataclass(frozen=True)
class StanceSpec:
    """What the stance solver needs from a robot.

    Attributes:
        model: Pinocchio model with a free-flyer root.
        sole_frame_ids: (left, right) frame ids.
        sole_offsets: (2, 3) [m] sole centre in each sole frame.
        leg_q_idx: (2, 6) configuration indices of the leg joints [left, right].
        knee_q_idx: (2,) configuration indices of the knees [left, right].
        q_base: (nq,) configuration giving the upper-body pose (legs and root are overwritten).
        foot_y: [m] lateral position of the left sole centre (the right one is at -foot_y).
        feet_x: [m] sole-centre x in the root frame, or None to put the CoM above the soles.
    """

    model: pin.Model
    sole_frame_ids: tuple[int, int]
    sole_offsets: np.ndarray
    leg_q_idx: np.ndarray
    knee_q_idx: np.ndarray
    q_base: np.ndarray
    foot_y: float
    feet_x: float | None


class StanceSolver:
    """Solve stances of one robot (keeps a Pinocchio Data)."""

    def __init__(self, spec: StanceSpec):
        self.spec = spec
        self.data = spec.model.createData()
        self.offsets = [pin.SE3(np.eye(3), np.asarray(o, float)) for o in spec.sole_offsets]
        self.targets = [
            pin.SE3(np.eye(3), np.array([0.0, spec.foot_y, 0.0])),
            pin.SE3(np.eye(3), np.array([0.0, -spec.foot_y, 0.0])),
        ]
        self.leg_idx = np.asarray(spec.leg_q_idx).reshape(-1)
        self.knee_cols = [2 + int(np.where(self.leg_idx == k)[0][0]) for k in spec.knee_q_idx]

    def configuration(self, x: np.ndarray) -> np.ndarray:
        """(nq,) configuration of the unknowns x = [x_r, z_r, q_left(6), q_right(6)]."""
        q = self.spec.q_base.copy()
        q[0:7] = [x[0], 0.0, x[1], 0.0, 0.0, 0.0, 1.0]
        q[self.leg_idx] = x[2:]
        return q

    def _residual(self, x: np.ndarray, height: float | None, knees: np.ndarray | None,
                  knee_side: int | None = None) -> np.ndarray:
        model, data = self.spec.model, self.data
        q = self.configuration(x)
        com = pin.centerOfMass(model, data, q)  # also runs forward kinematics
        r = []
        for fid, off, target in zip(self.spec.sole_frame_ids, self.offsets, self.targets):
            sole = pin.updateFramePlacement(model, data, fid) * off
            r.append(pin.log6(target.actInv(sole)).vector)
        if self.spec.feet_x is None:
            r.append([com[0]])  # CoM above the sole centres (x = 0)
        else:
            r.append([x[0] + self.spec.feet_x])  # sole x - root x = feet_x
        if height is not None:
            r.append([x[1] - height])
        if knees is not None:
            cols = self.knee_cols if knee_side is None else [self.knee_cols[knee_side]]
            r.append(x[cols] - (knees if knee_side is None else knees[[knee_side]]))
        return np.concatenate(r)

    def solve(
        self,
        x0: np.ndarray,
        height: float | None = None,
        knees: np.ndarray | None = None,
        max_iter: int = 100,
        knee_side: int | None = None,
    ) -> np.ndarray:
        """Levenberg-Marquardt on the stance equations.

        Args:
            x0: (14,) initial unknowns [x_r, z_r, q_left(6), q_right(6)] ([m], [rad]).
            height: [m] root height to impose, or None.
            knees: (2,) [rad] knee angles to impose, or None.
            knee_side: impose only ``knees[knee_side]`` (0 left, 1 right); None: both.

        Returns:
            (14,) solved unknowns.

        Raises:
            StanceError: no convergence to ``TOL``.
        """
        x = np.asarray(x0, float).copy()
        lam, eps = 1e-6, 1e-7
        r = self._residual(x, height, knees, knee_side)
        for _ in range(max_iter):
            if np.linalg.norm(r) < TOL:
                return x
            J = np.empty((len(r), len(x)))
            for i in range(len(x)):
                dx = np.zeros_like(x)
                dx[i] = eps
                J[:, i] = (self._residual(x + dx, height, knees, knee_side)
                           - self._residual(x - dx, height, knees, knee_side)) / (2 * eps)
            while True:
                step = np.linalg.solve(J.T @ J + lam * np.eye(len(x)), -J.T @ r)
                r_new = self._residual(x + step, height, knees, knee_side)
                if np.linalg.norm(r_new) < np.linalg.norm(r):
                    x, r, lam = x + step, r_new, max(lam / 10, 1e-12)
                    break
                lam *= 10
                if lam > 1e6:
                    raise StanceError(f"stance IK stalled at residual {np.linalg.norm(r):.2e}")
        if np.linalg.norm(r) < TOL:
            return x
        raise StanceError(f"stance IK did not converge (residual {np.linalg.norm(r):.2e})")

    def initial(self) -> np.ndarray:
        """Unknowns of the base configuration with the root lifted so the soles touch z = 0."""
        model, data = self.spec.model, self.data
        q = self.spec.q_base.copy()
        q[0:7] = [0, 0, 0, 0, 0, 0, 1]
        q[self.leg_idx] = 0.0
        pin.framesForwardKinematics(model, data, q)
        z = np.mean([(data.oMf[f] * o).translation[2] for f, o in zip(self.spec.sole_frame_ids, self.offsets)])
        return np.concatenate([[0.0, -z], np.zeros(len(self.leg_idx))])

    def knee_stance(self, knees: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """Stance with the knees at ``knees`` (2,) [rad]; the root height follows.

        Both knees imposed make one equation more than there are unknowns: they agree on a
        mirror-symmetric robot only. When they do not (legs that differ, even by 0.1 mm: iCub's),
        one knee is imposed at a time, from ``x0`` with both knees at their values, and the stance
        with the lower root is kept: there each knee is at least as bent as asked, the longer
        leg's a little more.
        """
        knees = np.asarray(knees, float)
        x0 = self.initial() if x0 is None else np.asarray(x0, float)
        try:
            return self.solve(x0, knees=knees)
        except StanceError as e:
            err = e
        start = x0.copy()
        start[self.knee_cols] = knees
        sols = []
        for side in (0, 1):
            try:
                sols.append(self.solve(start, knees=knees, knee_side=side))
            except StanceError:
                continue
        if not sols:
            raise err
        return min(sols, key=lambda v: v[1])

    def height_stance(
        self, height: float, knee_straight: np.ndarray, bend: float, max_bend: float = 2.0
    ) -> tuple[np.ndarray, float]:
        """Stance with the root at ``height`` [m], reached by bending the knees from straight.

        Continuation in the knee angle: knee = straight + bend * theta with theta from 0 up
        in 0.1 rad steps (warm started) until the root is below ``height``, then a bracketed
        root search and a final solve with the height imposed.

        Args:
            height: [m] root height.
            knee_straight: (2,) [rad] knee angles of the extended legs.
            bend: +1 or -1, the knee direction of flexion.
            max_bend: [rad] largest flexion tried.

        Returns:
            (unknowns (14,), extended-leg root height [m]).
        """
        x = self.knee_stance(knee_straight)
        z_ext = float(x[1])
        if height >= z_ext:
            raise StanceError(f"height {height:.4f} m is not below the extended-leg root height {z_ext:.4f} m")
        sols = {0.0: x}
        theta_lo, theta = 0.0, 0.0
        while True:
            theta = round(theta + 0.1, 10)
            if theta > max_bend:
                raise StanceError(f"height {height:.4f} m not reached with knees bent by {max_bend} rad")
            x = self.knee_stance(knee_straight + bend * theta, sols[theta_lo])
            sols[theta] = x
            if x[1] < height:
                break
            theta_lo = theta
        warm = sols[theta_lo]

        def f(t: float) -> float:
            return self.knee_stance(knee_straight + bend * t, warm)[1] - height

        t_star = brentq(f, theta_lo, theta, xtol=1e-9)
        x = self.knee_stance(knee_straight + bend * t_star, warm)
        return self.solve(x, height=height), z_ext


def knee_straight_angle(model: pin.Model, q_neutral: np.ndarray, hip_joint: int, knee_joint: int, ankle_joint: int) -> float:
    """Knee angle [rad] that extends the leg: hip-to-ankle distance is largest.

    The other joints stay at ``q_neutral``; the hip and ankle points are the origins of
    ``hip_joint`` and ``ankle_joint``. Closed form: in the plane normal to the knee axis, the
    ankle is turned to point away from the hip.
    """
    data = model.createData()
    q = q_neutral.copy()
    q[model.joints[knee_joint].idx_q] = 0.0
    pin.forwardKinematics(model, data, q)
    knee = data.oMi[knee_joint]
    a = joint_axis(model, knee_joint, q)
    u = knee.actInv(data.oMi[hip_joint].translation)  # hip in the knee frame
    w = knee.actInv(data.oMi[ankle_joint].translation)  # ankle in the knee frame
    u_p, w_p = u - a * (a @ u), w - a * (a @ w)
    return float(np.arctan2(a @ np.cross(w_p, -u_p), w_p @ -u_p))


def joint_axis(model: pin.Model, joint: int, q: np.ndarray, world: bool = False) -> np.ndarray:
    """Unit rotation axis (3,) of a one-dof revolute joint at configuration ``q``.

    Args:
        model: Pinocchio model.
        joint: joint id.
        q: (nq,) configuration.
        world: express the axis in the world frame instead of the joint's own frame.
    """
    data = model.createData()
    eps = 1e-6
    pin.forwardKinematics(model, data, q)
    r0 = data.oMi[joint].rotation.copy()
    dq = np.zeros(model.nv)
    dq[model.joints[joint].idx_v] = eps
    pin.forwardKinematics(model, data, pin.integrate(model, q, dq))
    a = pin.log3(r0.T @ data.oMi[joint].rotation) / eps
    a /= np.linalg.norm(a)
    return r0 @ a if world else a
