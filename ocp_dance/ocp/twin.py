"""CasADi SX twin of a loaded :class:`pinocchio.Model` (the ``pin`` wheel has no ``pinocchio.casadi``).

Pinocchio stays the single source of model truth: the twin reads, once, the joint tree
(``model.parents``), joint types and axes, joint placements (``model.jointPlacements``), body
inertias (``model.inertias``: mass, lever, rotational inertia about the body CoM) and frame
placements (``model.frames``), and builds symbolic expressions of

* forward kinematics: every joint's world placement ``oMi`` (like ``data.oMi``) and any frame's
  world placement (like ``data.oMf`` after ``pin.updateFramePlacements``);
* the centre of mass (like ``pin.centerOfMass``);
* the centroidal momentum ``h(q, v)`` (like ``pin.computeCentroidalMomentum`` -> ``data.hg``)
  and its time derivative ``hdot(q, v, a)`` (like ``pin.computeCentroidalMomentumTimeVariation``
  -> ``data.dhg``);
* the configuration integrator ``integrate(q, dq)`` (like ``pin.integrate``) and the
  position Jacobian of a frame with respect to a tangent perturbation.

Conventions (Pinocchio's, SI units):

* ``q`` (nq,): free-flyer ``[x y z qx qy qz qw]`` (base origin in world [m], unit quaternion
  world <- base), then the joints in model order [rad or m].
* ``v`` (nv,), ``a`` (nv,): free-flyer ``[v_lin, omega]`` *in the local base frame* [m/s, rad/s]
  (resp. [m/s^2, rad/s^2]), then joint rates. ``q_dot`` is *not* ``v``: the base translation
  rate is ``R_base @ v_lin`` and the quaternion rate is ``0.5 * quat (x) (omega, 0)``.
* Momentum ``h`` (6,) = ``[linear (kg m/s); angular about the CoM (kg m^2/s)]``, both in world
  axes; ``h[:3] = mass * com_dot``.

Every :class:`casadi.Function` here is an SX function built once (frame functions on first
request, then cached); use them symbolically inside an NLP or numerically with numpy arrays.
Supported joints: free-flyer, revolute about x/y/z or an unaligned axis, unbounded revolute
(``RUB*``, nq = 2 as ``[cos, sin]``), prismatic about x/y/z or an unaligned axis. Any other
joint raises :class:`UnsupportedJoint`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np
import pinocchio as pin

from ..robots.registry import reduced_model

__all__ = ["CasadiTwin", "UnsupportedJoint", "quat_to_rot", "skew"]


class UnsupportedJoint(ValueError):
    """A joint type the twin cannot express (only free-flyer, revolute and prismatic are)."""


_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}
# Below this squared angle [rad^2] the exponential-map coefficients use their Taylor series
# (4 terms: truncation error < 1e-15), avoiding 0/0 and keeping AD finite at zero.
_SMALL_THETA2 = 1e-2


@dataclass(frozen=True)
class _Joint:
    kind: str  # "freeflyer" | "revolute" | "revolute_unbounded" | "prismatic"
    axis: np.ndarray | None  # unit axis in the joint (child) frame, (3,)
    idx_q: int
    idx_v: int
    nq: int
    nv: int


def _parse_joint(model: pin.Model, jid: int) -> _Joint:
    j = model.joints[jid]
    name = j.shortname()
    ax = None
    if name == "JointModelFreeFlyer":
        kind = "freeflyer"
    elif name in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        kind, ax = "revolute", _AXES[name[-1]]
    elif name in ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ"):
        kind, ax = "revolute_unbounded", _AXES[name[-1]]
    elif name in ("JointModelPX", "JointModelPY", "JointModelPZ"):
        kind, ax = "prismatic", _AXES[name[-1]]
    elif name == "JointModelRevoluteUnaligned":
        kind, ax = "revolute", np.array(j.extract().axis, dtype=float)
    elif name == "JointModelPrismaticUnaligned":
        kind, ax = "prismatic", np.array(j.extract().axis, dtype=float)
    else:
        raise UnsupportedJoint(
            f"joint {model.names[jid]!r} (id {jid}) has type {name}; the CasADi twin supports "
            "JointModelFreeFlyer, JointModelR{X,Y,Z}, JointModelRUB{X,Y,Z}, JointModelRevoluteUnaligned, "
            "JointModelP{X,Y,Z} and JointModelPrismaticUnaligned")
    if ax is not None:
        ax = ax / np.linalg.norm(ax)
    return _Joint(kind, ax, j.idx_q, j.idx_v, j.nq, j.nv)


# --------------------------------------------------------------------------------------------
# Small symbolic helpers (work on SX / DM / numpy)
# --------------------------------------------------------------------------------------------

def skew(w) -> ca.SX:
    """The (3, 3) cross-product matrix ``[w]x`` of a 3-vector ``w`` (``[w]x @ u == w x u``)."""
    return ca.vertcat(ca.horzcat(0, -w[2], w[1]), ca.horzcat(w[2], 0, -w[0]), ca.horzcat(-w[1], w[0], 0))


def quat_to_rot(quat) -> ca.SX:
    """Rotation matrix (3, 3) of a unit quaternion ``[x, y, z, w]`` (Eigen's formula, as Pinocchio)."""
    x, y, z, w = quat[0], quat[1], quat[2], quat[3]
    tx, ty, tz = 2 * x, 2 * y, 2 * z
    twx, twy, twz = tx * w, ty * w, tz * w
    txx, txy, txz = tx * x, ty * x, tz * x
    tyy, tyz, tzz = ty * y, tz * y, tz * z
    return ca.vertcat(
        ca.horzcat(1 - (tyy + tzz), txy - twz, txz + twy),
        ca.horzcat(txy + twz, 1 - (txx + tzz), tyz - twx),
        ca.horzcat(txz - twy, tyz + twx, 1 - (txx + tyy)))


def _quat_mul(a, b) -> ca.SX:
    """Hamilton product ``a (x) b`` of quaternions stored ``[x, y, z, w]``."""
    av, aw = a[0:3], a[3]
    bv, bw = b[0:3], b[3]
    return ca.vertcat(aw * bv + bw * av + ca.cross(av, bv), aw * bw - ca.dot(av, bv))


def _rot_axis(axis: np.ndarray, c, s) -> ca.SX:
    """Rotation about a constant unit ``axis`` with cos ``c`` and sin ``s`` of the angle (Rodrigues)."""
    if np.array_equal(axis, _AXES["X"]):
        return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))
    if np.array_equal(axis, _AXES["Y"]):
        return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))
    if np.array_equal(axis, _AXES["Z"]):
        return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
    K = ca.DM(skew(ca.DM(axis)))
    K2 = ca.DM(np.outer(axis, axis) - np.eye(3))
    return ca.DM.eye(3) + s * K + (1 - c) * K2


def _exp_coeffs(theta2):
    """Coefficients of SO(3)/SE(3) exponentials as functions of theta^2 = |w|^2 [rad^2].

    Returns ``(sh, a, b)`` with ``sh = sin(theta/2)/theta``, ``a = (1 - cos theta)/theta^2``,
    ``b = (theta - sin theta)/theta^3``, each with a Taylor branch near 0 (AD-safe).
    """
    t = theta2
    small = t < _SMALL_THETA2
    ts = ca.if_else(small, 1.0, t)  # keeps sqrt/division away from 0 in the unused branch
    th = ca.sqrt(ts)
    sh_big = ca.sin(th / 2) / th
    a_big = 2 * ca.sin(th / 2) ** 2 / ts
    b_big = (th - ca.sin(th)) / (ts * th)
    sh_small = 0.5 - t / 48 + t ** 2 / 3840 - t ** 3 / 645120
    a_small = 0.5 - t / 24 + t ** 2 / 720 - t ** 3 / 40320
    b_small = 1.0 / 6 - t / 120 + t ** 2 / 5040 - t ** 3 / 362880
    return (ca.if_else(small, sh_small, sh_big), ca.if_else(small, a_small, a_big),
            ca.if_else(small, b_small, b_big))


def _se3_exp(nu, w):
    """SE(3) exponential of a local twist ``[nu; w]`` (6,): returns (quaternion [x y z w], p (3,))."""
    sh, a, b = _exp_coeffs(ca.dot(w, w))
    th2 = ca.dot(w, w)
    ch = ca.if_else(th2 < _SMALL_THETA2, 1 - th2 / 8 + th2 ** 2 / 384 - th2 ** 3 / 46080,
                    ca.cos(ca.sqrt(ca.if_else(th2 < _SMALL_THETA2, 1.0, th2)) / 2))
    quat = ca.vertcat(sh * w, ch)
    W = skew(w)
    p = nu + a * ca.mtimes(W, nu) + b * ca.mtimes(W, ca.mtimes(W, nu))
    return quat, p


# --------------------------------------------------------------------------------------------
# The twin
# --------------------------------------------------------------------------------------------

class CasadiTwin:
    """CasADi SX expressions of a Pinocchio model's kinematics and centroidal momentum.

    Parameters
    ----------
    model : pinocchio.Model
        Any tree of supported joints (typically a free-flyer root, as the robot registry loads).
        Read once at construction; later changes to ``model`` are not seen.

    Attributes
    ----------
    nq, nv : int
        Configuration and tangent sizes (as ``model.nq``, ``model.nv``).
    mass : float
        Total mass [kg] (sum of ``model.inertias`` masses).
    com_fn : casadi.Function
        ``q (nq,) -> com (3,)`` world CoM [m].
    h_fn : casadi.Function
        ``(q, v) -> h (6,)`` centroidal momentum [kg m/s; kg m^2/s], world axes, angular about
        the CoM; equals Pinocchio's ``data.hg``.
    hdot_fn : casadi.Function
        ``(q, v, a) -> hdot (6,)`` its time derivative [N; N m]; equals ``data.dhg``. Built by the
        same recursion as ``h`` with body accelerations (smaller than AD of ``h``).
    integrate_fn : casadi.Function
        ``(q, dq (nv,)) -> q (+) dq (nq,)``, equals ``pin.integrate``.
    qdot_fn : casadi.Function
        ``(q, v) -> dq/dt (nq,)`` configuration rate of a tangent velocity.
    """

    def __init__(self, model: pin.Model):
        self.model = model
        self.nq, self.nv = int(model.nq), int(model.nv)
        self._joints: list[_Joint | None] = [None] + [_parse_joint(model, j) for j in range(1, model.njoints)]
        self.mass = float(sum(model.inertias[j].mass for j in range(1, model.njoints)))
        q = ca.SX.sym("q", self.nq)
        v = ca.SX.sym("v", self.nv)
        a = ca.SX.sym("a", self.nv)
        dq = ca.SX.sym("dq", self.nv)
        self._q, self._v, self._a, self._dq = q, v, a, dq

        self._oRi, self._opi = self._forward_kinematics(q)
        com, h, hdot = self._momentum(q, v, a)
        qdot = self._qdot(q, v)
        self._com, self._h, self._hdot = com, h, hdot

        self.com_fn = ca.Function("com", [q], [com], ["q"], ["com"])
        self.h_fn = ca.Function("h", [q, v], [h], ["q", "v"], ["h"])
        self.hdot_fn = ca.Function("hdot", [q, v, a], [hdot], ["q", "v", "a"], ["hdot"])
        self.com_h_hdot_fn = ca.Function("com_h_hdot", [q, v, a], [com, h, hdot],
                                         ["q", "v", "a"], ["com", "h", "hdot"])
        self.qdot_fn = ca.Function("qdot", [q, v], [qdot], ["q", "v"], ["qdot"])
        self.integrate_fn = ca.Function("integrate", [q, dq], [self._integrate(q, dq)], ["q", "dq"], ["q_next"])
        self._frame_cache: dict[int, ca.Function] = {}
        self._frame_jac_cache: dict[int, ca.Function] = {}

    # ---------------------------------------------------------------- reduced models
    @classmethod
    def reduced(cls, model: pin.Model, joints_free: Sequence[str], q_ref: np.ndarray
                ) -> tuple["CasadiTwin", np.ndarray, np.ndarray]:
        """A twin of the sub-model where only ``joints_free`` (and the root) move.

        The other joints are frozen at their values in ``q_ref`` (nq,) of ``model`` via
        ``pin.buildReducedModel`` (so Pinocchio still defines the geometry). Returns
        ``(twin, q_idx, v_idx)``: indices into the full ``q`` / ``v`` of the reduced twin's
        ``q`` / ``v`` entries (``q_full[q_idx]`` is the reduced configuration). Frame ids
        differ in the reduced model: ask the twin by frame *name*.
        """
        free = set(joints_free)
        unknown = [j for j in free if not model.existJointName(j)]
        if unknown:
            raise ValueError(f"joints_free: not joints of the model: {', '.join(sorted(unknown))}")
        root_names = {model.names[j] for j in range(1, model.njoints) if model.parents[j] == 0}
        lock = [j for j in range(1, model.njoints) if model.names[j] not in free | root_names]
        red = reduced_model(model, lock, q_ref)
        q_idx, v_idx = [], []
        for j in range(1, red.njoints):
            fj = model.joints[model.getJointId(red.names[j])]
            q_idx += range(fj.idx_q, fj.idx_q + fj.nq)
            v_idx += range(fj.idx_v, fj.idx_v + fj.nv)
        return cls(red), np.array(q_idx, dtype=int), np.array(v_idx, dtype=int)

    # ---------------------------------------------------------------- building blocks
    def _joint_motion(self, jt: _Joint, q):
        """Joint placement ``(R (3,3), p (3,))`` parent-joint-frame -> child, of its q slice."""
        qj = q[jt.idx_q: jt.idx_q + jt.nq]
        if jt.kind == "freeflyer":
            return quat_to_rot(qj[3:7]), qj[0:3]
        if jt.kind == "revolute":
            return _rot_axis(jt.axis, ca.cos(qj[0]), ca.sin(qj[0])), ca.DM.zeros(3)
        if jt.kind == "revolute_unbounded":
            return _rot_axis(jt.axis, qj[0], qj[1]), ca.DM.zeros(3)
        return ca.DM.eye(3), ca.DM(jt.axis) * qj[0]  # prismatic

    def _forward_kinematics(self, q):
        model = self.model
        oR: list = [ca.DM.eye(3)]
        op: list = [ca.DM.zeros(3)]
        for j in range(1, model.njoints):
            jt = self._joints[j]
            M = model.jointPlacements[j]
            Rl, pl = ca.DM(M.rotation), ca.DM(M.translation)
            Rp, pp = oR[model.parents[j]], op[model.parents[j]]
            R0 = ca.mtimes(Rp, Rl)
            p0 = pp + ca.mtimes(Rp, pl)
            RJ, pJ = self._joint_motion(jt, q)
            oR.append(ca.mtimes(R0, RJ))
            op.append(p0 + ca.mtimes(R0, pJ))
        return oR, op

    def _joint_torques(self, q, v, a, gravity=(0.0, 0.0, -9.81)):
        """(nv - 6,) joint torques of Pinocchio's ``rnea(q, v, a)[6:]`` (the root's wrench is
        supplied from outside: no contact force here), by a backward pass over the same world
        recursion as :meth:`_momentum`: the subtree of joint j needs the wrench
        ``sum_i (m_i (c_i'' - g), Ic_i dw_i + w_i x Ic_i w_i)`` about its origin, and the
        torque is its moment's component along the joint's world axis, plus the joint's
        armature (``model.armature``, reflected rotor inertia) times its acceleration, as
        Pinocchio's rnea adds it. Revolute joints only besides the root (the robots of the
        registry)."""
        model = self.model
        oR, op = self._forward_kinematics(q)
        w, dw, vo, ao = self._body_motion(oR, op, v, a)
        g = ca.DM(list(gravity))
        nj = model.njoints
        F = [ca.DM.zeros(3) for _ in range(nj)]   # subtree force, world
        N = [ca.DM.zeros(3) for _ in range(nj)]   # subtree moment about the world origin
        for j in range(1, nj):
            Y = model.inertias[j]
            m = float(Y.mass)
            if m == 0.0:
                continue
            Rj = oR[j]
            rc = ca.mtimes(Rj, ca.DM(Y.lever))
            c = op[j] + rc
            cddot = ao[j] + ca.cross(dw[j], rc) + ca.cross(w[j], ca.cross(w[j], rc))
            f = m * (cddot - g)
            Iloc = ca.DM(Y.inertia)
            Iw = ca.mtimes(Rj, ca.mtimes(Iloc, ca.mtimes(Rj.T, w[j])))
            n = ca.mtimes(Rj, ca.mtimes(Iloc, ca.mtimes(Rj.T, dw[j]))) + ca.cross(w[j], Iw)
            F[j] = F[j] + f
            N[j] = N[j] + n + ca.cross(c, f)
        for j in range(nj - 1, 1, -1):  # children after parents: accumulate upwards
            par = model.parents[j]
            F[par] = F[par] + F[j]
            N[par] = N[par] + N[j]
        tau = []
        for j in range(2, nj):
            jt = self._joints[j]
            if jt.kind != "revolute":
                raise ValueError(f"joint torques: joint {model.names[j]} is {jt.kind}, only revolute joints are supported")
            zj = ca.mtimes(oR[j], ca.DM(jt.axis))
            t = ca.dot(zj, N[j] - ca.cross(op[j], F[j]))
            arm = float(model.armature[jt.idx_v])
            tau.append(t + arm * a[jt.idx_v] if arm != 0.0 else t)  # the rotor's, as rnea's
        return ca.vertcat(*tau)

    def joint_torques_fn(self) -> ca.Function:
        """``tau(q, v, a)`` (nv - 6,) [N m]: :meth:`_joint_torques` as a Function (built once)."""
        if getattr(self, "_tau_fn", None) is None:
            q, v, a = self._q, self._v, self._a
            self._tau_fn = ca.Function("joint_torques", [q, v, a], [self._joint_torques(q, v, a)],
                                       ["q", "v", "a"], ["tau"])
        return self._tau_fn

    def _body_motion(self, oR, op, v, a):
        """World angular velocity and acceleration of every body and velocity and acceleration
        of its frame origin (lists over the joints, index 0 the universe)."""
        model = self.model
        z3 = ca.DM.zeros(3)
        w, dw, vo, ao = [z3], [z3], [z3], [z3]
        for j in range(1, model.njoints):
            jt = self._joints[j]
            par = model.parents[j]
            Rj, pj = oR[j], op[j]
            vj = v[jt.idx_v: jt.idx_v + jt.nv]
            aj = a[jt.idx_v: jt.idx_v + jt.nv]
            wj, dwj = w[par], dw[par]
            if par > 0:
                r = pj - op[par]
                wxr = ca.cross(w[par], r)
                voj = vo[par] + wxr
                aoj = ao[par] + ca.cross(dw[par], r) + ca.cross(w[par], wxr)
            else:
                voj, aoj = vo[par], ao[par]
            if jt.kind == "freeflyer":
                vl = ca.mtimes(Rj, vj[0:3])
                wj = wj + ca.mtimes(Rj, vj[3:6])
                dwj = dwj + ca.mtimes(Rj, aj[3:6])
                aoj = aoj + ca.mtimes(Rj, aj[0:3]) + ca.cross(wj, vl)
                voj = voj + vl
            elif jt.kind in ("revolute", "revolute_unbounded"):
                zj = ca.mtimes(Rj, ca.DM(jt.axis))
                wj = wj + zj * vj[0]
                dwj = dwj + zj * aj[0] + ca.cross(w[par], zj) * vj[0]
            else:
                zj = ca.mtimes(Rj, ca.DM(jt.axis))
                vz = zj * vj[0]
                aoj = aoj + zj * aj[0] + 2 * ca.cross(w[par], vz)
                voj = voj + vz
            w.append(wj)
            dw.append(dwj)
            vo.append(voj)
            ao.append(aoj)
        return w, dw, vo, ao

    def _momentum(self, q, v, a):
        """World CoM (3,), centroidal momentum (6,) and its time derivative (6,).

        World-frame recursion over the tree (parents before children): body angular velocity
        ``w`` and acceleration ``dw``, velocity ``vo`` and acceleration ``ao`` of the body-frame
        origin, all in world axes. With ``c_i`` the body CoM and ``Ic_i = R I R^T`` its world
        inertia::

            h_lin = sum m c_i',   h_O = sum m c_i x c_i' + Ic_i w_i,   h_ang = h_O - com x h_lin
            hdot_lin = sum m c_i'',  hdot_O = sum m c_i x c_i'' + Ic_i dw_i + w_i x Ic_i w_i,
            hdot_ang = hdot_O - com x hdot_lin     (com' x h_lin = 0 since h_lin = M com').
        """
        model = self.model
        oR, op = self._oRi, self._opi
        z3 = ca.DM.zeros(3)
        w, dw, vo, ao = self._body_motion(oR, op, v, a)
        mc, hl, ha, dhl, dha = z3, z3, z3, z3, z3
        for j in range(1, model.njoints):
            Rj, pj = oR[j], op[j]
            wj, dwj, voj, aoj = w[j], dw[j], vo[j], ao[j]
            Y = model.inertias[j]
            m = float(Y.mass)
            if m == 0.0:
                continue
            rc = ca.mtimes(Rj, ca.DM(Y.lever))  # body CoM offset, world axes
            c = pj + rc
            wxrc = ca.cross(wj, rc)
            cdot = voj + wxrc
            cddot = aoj + ca.cross(dwj, rc) + ca.cross(wj, wxrc)
            mc = mc + m * c
            hl = hl + m * cdot
            dhl = dhl + m * cddot
            Iloc = ca.DM(Y.inertia)
            Iw = ca.mtimes(Rj, ca.mtimes(Iloc, ca.mtimes(Rj.T, wj)))
            Idw = ca.mtimes(Rj, ca.mtimes(Iloc, ca.mtimes(Rj.T, dwj)))
            mcj = m * c
            ha = ha + ca.cross(mcj, cdot) + Iw
            dha = dha + ca.cross(mcj, cddot) + Idw + ca.cross(wj, Iw)
        com = mc / self.mass
        return com, ca.vertcat(hl, ha - ca.cross(com, hl)), ca.vertcat(dhl, dha - ca.cross(com, dhl))

    def _qdot(self, q, v):
        """Configuration rate dq/dt (nq,) of tangent velocity v (Pinocchio's local convention)."""
        out = [None] * self.nq
        for jt in self._joints[1:]:
            qj = q[jt.idx_q: jt.idx_q + jt.nq]
            vj = v[jt.idx_v: jt.idx_v + jt.nv]
            if jt.kind == "freeflyer":
                rate = ca.vertcat(ca.mtimes(quat_to_rot(qj[3:7]), vj[0:3]),
                                  0.5 * _quat_mul(qj[3:7], ca.vertcat(vj[3:6], 0)))
            elif jt.kind == "revolute_unbounded":
                rate = ca.vertcat(-qj[1] * vj[0], qj[0] * vj[0])
            else:
                rate = vj
            for k in range(jt.nq):
                out[jt.idx_q + k] = rate[k]
        return ca.vertcat(*out)

    def _integrate(self, q, dq):
        out = [None] * self.nq
        for jt in self._joints[1:]:
            qj = q[jt.idx_q: jt.idx_q + jt.nq]
            dj = dq[jt.idx_v: jt.idx_v + jt.nv]
            if jt.kind == "freeflyer":
                dquat, dp = _se3_exp(dj[0:3], dj[3:6])
                # Same rotation, Pinocchio's sign: the result stays in quat's hemisphere
                # (dot(quat, quat (x) dquat) = |quat|^2 * dquat_w), also for angles above pi.
                dquat = ca.if_else(dquat[3] < 0, -dquat, dquat)
                quat = qj[3:7]
                res = ca.vertcat(qj[0:3] + ca.mtimes(quat_to_rot(quat), dp), _quat_mul(quat, dquat))
            elif jt.kind == "revolute_unbounded":
                c, s = ca.cos(dj[0]), ca.sin(dj[0])
                res = ca.vertcat(qj[0] * c - qj[1] * s, qj[1] * c + qj[0] * s)
            else:
                res = qj + dj
            for k in range(jt.nq):
                out[jt.idx_q + k] = res[k]
        return ca.vertcat(*out)

    # ---------------------------------------------------------------- public API
    def _frame_id(self, frame: int | str) -> int:
        if isinstance(frame, str):
            if not self.model.existFrame(frame):
                raise KeyError(f"frame {frame!r} not in the model")
            return int(self.model.getFrameId(frame))
        if not 0 <= frame < self.model.nframes:
            raise KeyError(f"frame id {frame} out of range [0, {self.model.nframes})")
        return int(frame)

    def joint_placement_expr(self, joint_id: int, q=None):
        """World placement ``(R (3,3), p (3,) [m])`` of joint ``joint_id`` (like ``data.oMi``).

        With ``q`` (SX/MX/DM, nq) the expression is substituted into it; otherwise it is in the
        twin's own symbol ``q``.
        """
        R, p = self._oRi[joint_id], self._opi[joint_id]
        if q is None:
            return R, p
        f = ca.Function("oMi", [self._q], [R, p])
        return f(q)

    def frame_placement(self, frame: int | str) -> ca.Function:
        """``q (nq,) -> (p (3,) [m], R (3,3))``: world placement of a frame (like ``data.oMf``)."""
        fid = self._frame_id(frame)
        if fid not in self._frame_cache:
            fr = self.model.frames[fid]
            # Pinocchio 3+: parentJoint; older: parent
            jid = int(fr.parentJoint if hasattr(fr, "parentJoint") else fr.parent)
            R, p = self._oRi[jid], self._opi[jid]
            Rf = ca.mtimes(R, ca.DM(fr.placement.rotation))
            pf = p + ca.mtimes(R, ca.DM(fr.placement.translation))
            self._frame_cache[fid] = ca.Function(f"oMf_{fr.name}", [self._q], [pf, Rf], ["q"], ["p", "R"])
        return self._frame_cache[fid]

    def frame_position(self, frame: int | str, offset: Sequence[float] | None = None) -> ca.Function:
        """``q (nq,) -> p (3,) [m]``: world position of a frame's origin, or of the point
        ``offset`` (3,) [m] given in that frame (e.g. a sole centre)."""
        f = self.frame_placement(frame)
        p, R = f(self._q)
        if offset is not None:
            p = p + ca.mtimes(R, ca.DM(np.asarray(offset, dtype=float)))
        return ca.Function(f"pos_{self.model.frames[self._frame_id(frame)].name}", [self._q], [p], ["q"], ["p"])

    def frame_position_jacobian(self, frame: int | str) -> ca.Function:
        """``q (nq,) -> J (3, nv)``: d p_frame(q (+) dq) / d dq at dq = 0 (world axes, [m per
        tangent unit]); equals the linear rows of Pinocchio's LOCAL_WORLD_ALIGNED frame Jacobian."""
        fid = self._frame_id(frame)
        if fid not in self._frame_jac_cache:
            pos = self.frame_position(fid)
            p_dq = pos(self.integrate_fn(self._q, self._dq))
            J = ca.jacobian(p_dq, self._dq)
            J = ca.substitute(J, self._dq, ca.DM.zeros(self.nv))
            self._frame_jac_cache[fid] = ca.Function(f"Jpos_{self.model.frames[fid].name}", [self._q], [J],
                                                     ["q"], ["J"])
        return self._frame_jac_cache[fid]

    def com(self, q):
        """World centre of mass (3,) [m] of ``q`` (nq,); numeric in -> numpy out."""
        return _out(self.com_fn(q))

    def h(self, q, v):
        """Centroidal momentum (6,) [kg m/s; kg m^2/s] (linear; angular about the CoM, world axes)."""
        return _out(self.h_fn(q, v))

    def hdot(self, q, v, a):
        """Time derivative of the centroidal momentum (6,) [N; N m]."""
        return _out(self.hdot_fn(q, v, a))

    def integrate(self, q, dq):
        """``q (+) dq`` (nq,): Pinocchio's ``integrate`` (base: ``M * exp6(dq[0:6])``, local twist)."""
        return _out(self.integrate_fn(q, dq))

    def symbols(self):
        """The twin's own SX symbols ``(q (nq,), v (nv,), a (nv,))``."""
        return self._q, self._v, self._a


def _out(x):
    """numpy for numeric (DM) results, the expression itself for symbolic ones."""
    if isinstance(x, ca.DM):
        return np.array(x.full()).reshape(-1) if x.shape[1] == 1 else np.array(x.full())
    return x
