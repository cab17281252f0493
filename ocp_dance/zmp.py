"""Whole-body (multibody) ZMP of a configuration trajectory on the floor plane z = 0.

Derivation (world frame, z up, floor z = 0, gravity ``g_vec = model.gravity.linear``,
``(0, 0, -9.81)`` by default). Let ``c`` be the CoM, ``m`` the total mass, ``dP`` the rate of
the linear momentum and ``dL_G`` the rate of the angular momentum about the CoM (world
axes). Newton-Euler for the whole body with gravity and the floor contact wrench
``(f, n_p)`` reduced at a floor point ``p = (p_x, p_y, 0)``:

    f = dP - m g_vec                                  (total contact force)
    dL_G = n_p + (p - c) x f                          (moments about the CoM)

The ZMP is the floor point where the horizontal part of ``n_p`` vanishes. Taking the x and
y components with ``p_z = 0``:

    p_x = c_x - (c_z f_x + dL_Gy) / f_z
    p_y = c_y - (c_z f_y - dL_Gx) / f_z

which with the default gravity (``f = dP + m g e_z``, g = 9.81 m/s^2) is the textbook
``p_x = c_x - (c_z dP_x + dL_Gy) / (dP_z + m g)``, ``p_y = c_y - (c_z dP_y - dL_Gx) / (dP_z + m g)``.
For a rigid translation with no vertical acceleration it reduces to the cart-table
``p = c_xy - c_z / g * c̈_xy``; at rest it is the CoM ground projection.

Choice of the momentum rate: :func:`multibody_zmp` obtains ``(v, a)`` by finite differences
on the configuration manifold and then calls ``pin.computeCentroidalMomentumTimeVariation``,
which returns the exact centroidal momentum rate ``dh_G = A_G(q) a + dA_G(q, v) v`` for that
state in one recursive pass (the same dynamics as ``pin.rnea``). Differencing
``pin.computeCentroidalMomentum`` instead would add a second numerical derivative (a
third of the configuration) and its truncation error; ``pin.ccrba + pin.dccrba`` gives the
same quantity as the chosen call at higher cost.

:func:`zmp_from_accelerations` computes the ZMP of one state through a different route (the
free-flyer wrench of ``pin.rnea``, which is the total contact wrench) and serves to check the
above.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def finite_difference_derivatives(model: pin.Model, Q: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocities and accelerations of a sampled configuration trajectory, on the manifold.

    At sample k the tangent vectors ``d+ = pin.difference(q_k, q_{k+1})`` and
    ``d- = pin.difference(q_k, q_{k-1})`` (both in the tangent space at q_k, Pinocchio's
    convention: free-flyer velocity in the root frame) give the central, second-order
    ``v_k = (d+ - d-) / (2 dt)`` and ``a_k = (d+ + d-) / dt^2``. The end samples use one-sided
    formulas in the tangent space at the end sample: velocity ``(4 d1 - d2) / (2 dt)``
    (second order), acceleration ``(-5 d1 + 4 d2 - d3) / dt^2`` (second order, ``d_i``
    the difference to the i-th neighbour inwards; ``(d2 - 2 d1) / dt^2`` when N = 3).
    All formulas are exact for configurations cubic in time along a one-parameter subgroup
    (e.g. a polynomial translation).

    Args:
        model: Pinocchio model.
        Q: (N, nq) configurations sampled every ``dt``; N >= 3.
        dt: [s] sample period.

    Returns:
        V (N, nv) [m/s, rad/s], A (N, nv) [m/s^2, rad/s^2].
    """
    Q = np.asarray(Q, float)
    N = Q.shape[0]
    if Q.ndim != 2 or Q.shape[1] != model.nq:
        raise ValueError(f"Q must be (N, {model.nq}), got {Q.shape}")
    if N < 3:
        raise ValueError(f"need at least 3 samples, got {N}")
    V = np.empty((N, model.nv))
    A = np.empty((N, model.nv))
    for k in range(1, N - 1):
        dp = pin.difference(model, Q[k], Q[k + 1])
        dm = pin.difference(model, Q[k], Q[k - 1])
        V[k] = (dp - dm) / (2 * dt)
        A[k] = (dp + dm) / dt**2
    for k, s in ((0, 1), (N - 1, -1)):
        d1 = pin.difference(model, Q[k], Q[k + s])
        d2 = pin.difference(model, Q[k], Q[k + 2 * s])
        V[k] = s * (4 * d1 - d2) / (2 * dt)
        if N >= 4:
            d3 = pin.difference(model, Q[k], Q[k + 3 * s])
            A[k] = (-5 * d1 + 4 * d2 - d3) / dt**2
        else:
            A[k] = (d2 - 2 * d1) / dt**2
    return V, A


def zmp_from_momentum_rate(com: np.ndarray, dP: np.ndarray, dL_G: np.ndarray, mass: float,
                           gravity: np.ndarray = np.array([0.0, 0.0, -9.81])) -> np.ndarray:
    """(2,) [m] floor ZMP from the CoM (3,) [m], momentum rates dP (3,) [N], dL_G (3,) [N m].

    ``dL_G`` is about the CoM, world axes; ``gravity`` (3,) [m/s^2] the gravity vector.

    Raises:
        ValueError: the vertical contact force ``f_z`` is not positive (flight: no floor
            contact can produce the motion, the ZMP is undefined).
    """
    f = np.asarray(dP, float) - mass * np.asarray(gravity, float)
    if not f[2] > 0:
        raise ValueError(f"vertical contact force f_z = {f[2]:.6g} N <= 0: the ZMP is undefined")
    c = com
    return np.array([c[0] - (c[2] * f[0] + dL_G[1]) / f[2],
                     c[1] - (c[2] * f[1] - dL_G[0]) / f[2]])


def multibody_zmp(model: pin.Model, Q: np.ndarray, dt: float,
                  data: pin.Data | None = None, undefined: str = "raise") -> tuple[np.ndarray, np.ndarray]:
    """Whole-body ZMP on the floor z = 0 of a configuration trajectory.

    Args:
        model: Pinocchio model with a free-flyer root (z up; gravity from ``model.gravity``).
        Q: (N, nq) configurations sampled every ``dt`` (N >= 3).
        dt: [s] sample period.
        data: Pinocchio data to use (default: a fresh one).
        undefined: ``"raise"`` (default) or ``"nan"``: what a sample with a non-positive
            vertical contact force gives (the generators' filters use ``"nan"``).

    Returns:
        zmp: (N, 2) [m] world (x, y) of the ZMP; com: (N, 3) [m] world CoM.

    Raises:
        ValueError: bad shapes, or a sample where the vertical contact force is not positive.

    Velocities and accelerations come from :func:`finite_difference_derivatives` (central,
    second order in dt); the momentum rate from ``pin.computeCentroidalMomentumTimeVariation``.
    """
    data = model.createData() if data is None else data
    Q = np.asarray(Q, float)
    V, A = finite_difference_derivatives(model, Q, dt)
    g = np.asarray(model.gravity.linear, float)
    m = pin.computeTotalMass(model)
    zmp = np.empty((Q.shape[0], 2))
    com = np.empty((Q.shape[0], 3))
    for k in range(Q.shape[0]):
        dh = pin.computeCentroidalMomentumTimeVariation(model, data, Q[k], V[k], A[k])
        com[k] = data.com[0]
        try:
            zmp[k] = zmp_from_momentum_rate(com[k], dh.linear, dh.angular, m, g)
        except ValueError:
            if undefined != "nan":
                raise
            zmp[k] = np.nan
    return zmp, com


def zmp_from_accelerations(model: pin.Model, q: np.ndarray, v: np.ndarray, a: np.ndarray,
                           data: pin.Data | None = None) -> np.ndarray:
    """(2,) [m] floor ZMP of one state (q (nq,), v (nv,), a (nv,)) from inverse dynamics.

    ``pin.rnea`` with a free-flyer returns in ``tau[:6]`` the wrench that must act on the
    root, expressed in the root frame: with no actuation on the root it is the total
    external (contact) wrench. Mapped to world axes about the world origin ``(f, n_O)``, the
    ZMP on z = 0 is ``p_x = -n_Oy / f_z``, ``p_y = n_Ox / f_z``.

    Raises:
        ValueError: the vertical contact force is not positive.
    """
    data = model.createData() if data is None else data
    from .contact import contact_wrench

    f, n = contact_wrench(model, data, q, v, a)
    if not f[2] > 0:
        raise ValueError(f"vertical contact force f_z = {f[2]:.6g} N <= 0: the ZMP is undefined")
    return np.array([-n[1] / f[2], n[0] / f[2]])
