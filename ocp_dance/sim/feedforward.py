"""Feed-forward joint torques of a Motion: inverse dynamics with the contact forces distributed.

A position servo alone must lag its reference to produce any torque (``tau / kp``), and the
legs carry the whole robot: the support hip of Talos needs over 100 N m in single support,
which even a stiff servo only gives after a deflection that tilts the body by about a degree.
Real humanoid joint controllers add the reference's torque as a feed-forward. Any Motion (from
either method) gets the same one here, computed from the Motion alone:

1. ``v``, ``a`` by the evaluator's finite differences on the manifold
   (:func:`ocp_dance.zmp.finite_difference_derivatives`), ``tau_full = rnea(q, v, a)``;
2. at every sample, the forces ``f`` at the four corners of each sole in contact solve the QP
   ``min w |J_b^T f - tau_b|^2 + |tau_j / effort|^2 + eps |f|^2`` subject to the linearised
   friction cone (``|f_x|, |f_y| <= mu f_z / sqrt(2)``, ``f_z >= 0``), where ``J_b^T f = tau_b``
   (the root's six rows) is the Newton-Euler equation of the whole body (soft, so that a
   Motion whose ZMP leaves its support still gets the nearest forces) and
   ``tau_j = tau_full[6:] - J_j^T f`` are the joint torques;
3. the feed-forward is ``tau_j``.

A double support is statically indeterminate: the QP alone puts the weight where the joint
torques are least, which can jump at a touch-down (0.22 m g on a foot at the sample it lands)
and keep a leaving foot loaded up to its lift-off, where the plan moved the load gradually. A
Motion that carries its plan's normal forces (``motion.foot_force``: the OCP's) adds
``w_plan |f_z,i - f_z,i^plan|^2`` for each sole in a double support, so the execution moves the
weight as the plan does. Measured on four OCP motions (slip / spin, QP split -> planned split):
the default dance on Talos open loop 54.2 mm / 36.7 deg -> 17.9 mm / 2.5 deg, with the
stabilizer 2.8 / 0.99 -> 2.8 / 1.06; on G1 3.6 / 1.5 -> 4.7 / 1.8 and 15.1 / 4.6 -> 6.1 / 3.1;
mct_dance 34.3 / 4.9 -> 20.8 / 3.5 and 21.3 / 4.7 -> 20.2 / 2.6; the Charleston 5.4 / 2.1 ->
6.6 / 2.6 and 2.7 / 0.9 -> 2.4 / 1.0. Motions without planned forces (the baseline's) keep the
QP's own split.

The QP is solved as a non-negative least-squares problem in the coefficients of the cone's
edge rays (scipy's exact active-set NNLS). proxsuite's dense solver, tried first, reported
this always-feasible problem primal infeasible at about 0.1 % of the samples of a dance.
"""

from __future__ import annotations

import numpy as np

__all__ = ["feedforward_torques"]

#: weight of the Newton-Euler rows against the effort-normalised joint torques.
W_NEWTON_EULER = 1e5
#: regularisation of the corner forces [1/N^2].
EPS_FORCE = 1e-8
#: weight of a double support's planned per-sole normal force (in units of the weight), against
#: the effort-normalised joint torques (weight 1 each) and the Newton-Euler rows.
W_PLAN_SPLIT = 1e3


def _sole_corner_jacobians(robot, data, side: int) -> np.ndarray:
    """(12, nv) stacked world-frame Jacobians of the four bottom corners of sole ``side``."""
    L, W = (float(x) for x in robot.sole_size)
    return robot.sole_point_jacobians(data, side, [[sx * L / 2, sy * W / 2, 0.0] for sx in (-1, 1) for sy in (-1, 1)])[0]


def _rays(c: float, n: int) -> np.ndarray:
    """(3 n, 4 n) the four edge rays (+-c, +-c, 1) of the linearised friction cone of each of n
    corner forces: every force in the cone is a non-negative combination of them."""
    E = np.array([[sx * c, sy * c, 1.0] for sx in (-1, 1) for sy in (-1, 1)]).T
    return np.kron(np.eye(n), E)


def _distribute(Jb, Jj, tau_full, effort, c, scale, fz_plan=None) -> np.ndarray:
    """Corner forces [N] (3 n,) of one sample: the QP of the module docstring as a
    non-negative least-squares problem in the cone rays' coefficients (exact, active set);
    ``fz_plan`` (n_soles,) [N]: the planned normal force of each sole, or None."""
    from scipy.optimize import nnls

    n = Jb.shape[1] // 3
    G = _rays(c, n) * scale  # coefficients in units of the weight
    rows = np.vstack([np.sqrt(W_NEWTON_EULER) * Jb @ G / scale, (Jj @ G) / effort[:, None],
                      np.sqrt(EPS_FORCE) * scale * np.eye(G.shape[1])])
    rhs = np.concatenate([np.sqrt(W_NEWTON_EULER) * tau_full[:6] / scale, tau_full[6:] / effort, np.zeros(G.shape[1])])
    if fz_plan is not None:
        Z = np.zeros((len(fz_plan), G.shape[0]))  # each sole's normal force: its corners' z rows
        for j in range(len(fz_plan)):
            Z[j, 12 * j + 2:12 * j + 12:3] = 1.0
        rows = np.vstack([rows, np.sqrt(W_PLAN_SPLIT) * (Z @ G) / scale])
        rhs = np.concatenate([rhs, np.sqrt(W_PLAN_SPLIT) * np.asarray(fz_plan, float) / scale])
    lam, _ = nnls(rows, rhs, maxiter=50 * G.shape[1])
    return G @ lam


def feedforward_torques(motion, robot, mu: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Feed-forward torques of ``motion`` (see the module docstring); ``mu`` [-] of the cone,
    default the robot's contact model's (``robot.contact.mu``).

    Returns:
        tau: (N, nv - 6) [N m] joint torques in the model's velocity order (the actuated joints).
        residual: (N,) [N, N m] norm of the Newton-Euler residual ``J_b^T f - tau_b``: zero
            when the contacts can produce the Motion's centroidal dynamics.
    """
    import pinocchio as pin
    from ..zmp import finite_difference_derivatives

    model = robot.model
    data = model.createData()
    Q = np.asarray(motion.q, float)
    t = np.asarray(motion.t, float)
    dt = float(np.median(np.diff(t)))
    V, A = finite_difference_derivatives(model, Q, dt)
    C = np.asarray(motion.contact, bool)
    F_plan = None if motion.foot_force is None else np.asarray(motion.foot_force, float)
    nv = model.nv
    effort = np.maximum(np.asarray(model.effortLimit[6:], float), 1.0)
    c = (robot.contact.mu if mu is None else float(mu)) / np.sqrt(2.0)
    scale = float(sum(I.mass for I in model.inertias)) * 9.81  # forces in units of the weight
    tau = np.zeros((len(t), nv - 6))
    res = np.zeros(len(t))
    for k in range(len(t)):
        tau_full = pin.rnea(model, data, Q[k], V[k], A[k])
        sides = [i for i in range(2) if C[k, i]]
        if not sides:
            tau[k] = tau_full[6:]
            res[k] = float(np.linalg.norm(tau_full[:6]))
            continue
        pin.computeJointJacobians(model, data, Q[k])
        pin.updateFramePlacements(model, data)
        J = np.vstack([_sole_corner_jacobians(robot, data, i) for i in sides])  # (12 n, nv)
        Jb, Jj = J[:, :6].T, J[:, 6:].T  # the root's and the joints' generalized force of f: J^T f
        fz_plan = F_plan[k, sides] if F_plan is not None and len(sides) == 2 else None
        f = _distribute(Jb, Jj, tau_full, effort, c, scale, fz_plan)
        tau[k] = tau_full[6:] - Jj @ f
        res[k] = float(np.linalg.norm(Jb @ f - tau_full[:6]))
    return tau, res
