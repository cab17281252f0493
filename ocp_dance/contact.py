"""Contact mechanics shared by the generators and the evaluator (one implementation each).

* :func:`contact_wrench`: the total contact wrench of a state from inverse dynamics.
* :func:`equivalent_friction_radius`: the torsional friction radius of a rectangular sole.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin


def contact_wrench(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray,
                   a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Total floor-on-robot wrench ``(f (3,) [N], n_O (3,) [N m])`` in world axes, about the origin.

    ``pin.rnea`` with a free-flyer returns in ``tau[:6]`` the wrench that must act on the root,
    in the root frame; with no actuation on the root it is the total contact wrench. The root
    joint's world placement is its joint placement times ``q[:7]`` (no forward kinematics needed).
    """
    tau = pin.rnea(model, data, q, v, a)
    oMroot = model.jointPlacements[1] * pin.XYZQUATToSE3(np.asarray(q[:7]))
    w = oMroot.act(pin.Force(tau[:6]))
    return np.array(w.linear), np.array(w.angular)


def equivalent_friction_radius(length, width: float | None = None) -> float:
    """[m] Mean distance of a ``length`` x ``width`` rectangle's points from its centre.

    Accepts ``(length, width)`` or one ``sole_size`` pair. ``r_eq = (1/A) ∫ |r| dA``; with half
    sides ``a``, ``b`` and ``d = sqrt(a^2 + b^2)``:

        r_eq = [2 d + (a^2/b) ln((b + d)/a) + (b^2/a) ln((a + d)/b)] / 6

    Under a uniform pressure and Coulomb friction mu, a sole spinning about its centre
    transmits at most the yaw moment ``mu f_z r_eq``. Talos' 0.2043 x 0.1241 m sole gives
    0.0640 m, G1's 0.17 x 0.06 m sole 0.0470 m; a unit square (sqrt 2 + ln(1 + sqrt 2)) / 6.
    """
    if width is None:
        length, width = length
    a, b = 0.5 * float(length), 0.5 * float(width)
    if a <= 0 or b <= 0:
        raise ValueError(f"sole size must be positive, got {length} x {width}")
    d = math.hypot(a, b)
    return (2 * d + a * a / b * math.log((b + d) / a) + b * b / a * math.log((a + d) / b)) / 6.0
