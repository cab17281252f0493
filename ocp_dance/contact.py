"""Contact mechanics shared by the generators, the evaluator and the simulator (one each).

* :class:`ContactModel`: the one floor-sole contact model (the robot TOML's ``[contact]``
  table, overridable per problem): the plan's friction cone and yaw-friction limit, the
  baseline's yaw filter, the evaluator, the feed-forward and the MuJoCo floor all read it.
* :func:`contact_wrench`: the total contact wrench of a state from inverse dynamics.
* :func:`equivalent_friction_radius`: the torsional friction radius of a rectangular sole.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
import pinocchio as pin

from .errors import InputError

__all__ = ["CONE_TYPES", "ContactModel", "ContactMismatch", "YAW_MODELS", "contact_wrench",
           "equivalent_friction_radius"]

#: yaw-friction models: ``uniform_pressure`` (the largest torsional moment of the whole sole
#: under a uniform pressure, radius :func:`equivalent_friction_radius`) or ``radius`` (the
#: radius given as ``yaw_radius_m``).
YAW_MODELS = ("uniform_pressure", "radius")
#: MuJoCo friction cones: ``elliptic`` is Coulomb's cone; ``pyramidal`` MuJoCo's default.
CONE_TYPES = ("elliptic", "pyramidal")


class ContactMismatch(InputError):
    """Two parts were given different contact models (a Motion planned on one floor, executed on
    another without saying so)."""


@dataclass(frozen=True)
class ContactModel:
    """The floor-sole contact, one model for every consumer (plan, filters, evaluator, MuJoCo).

    Attributes:
        sole_size: (length, width) [m] of the sole rectangle (the robot's ``[feet].sole_size``
            unless ``[contact].sole_size`` overrides it).
        mu: [-] sliding Coulomb friction coefficient of sole on floor.
        yaw_model: one of :data:`YAW_MODELS`; the yaw (torsional) friction limit of a foot is
            ``mu f_z r_yaw``.
        yaw_radius_m: [m] ``r_yaw`` for ``yaw_model = "radius"`` (ignored otherwise).
        rolling_m: [m] MuJoCo's rolling friction (resistance to tilting the sole about an edge;
            a flat sole rolls only when the robot falls).
        solref: MuJoCo ``solref`` of the floor contact (time constant [s], damping ratio [-]).
        solimp: MuJoCo ``solimp`` (d0, dwidth, width [m], midpoint, power).
        cone: MuJoCo friction cone, one of :data:`CONE_TYPES`.

    MuJoCo represents the same floor: sliding friction ``mu``, torsional friction
    ``mu r_yaw`` [m] (its torsional moment is that times the normal force, the plan's limit).
    """

    sole_size: tuple[float, float]
    mu: float = 0.5
    yaw_model: str = "uniform_pressure"
    yaw_radius_m: float | None = None
    rolling_m: float = 0.001
    solref: tuple[float, float] = (0.02, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.9, 0.95, 0.001, 0.5, 2.0)
    cone: str = "elliptic"

    #: TOML keys of ``[contact]`` and what each must be.
    KEYS = {"sole_size": "[length, width] [m], both > 0", "mu": "a number in (0, 2]",
            "yaw_model": " or ".join(f'"{m}"' for m in YAW_MODELS), "yaw_radius_m": "a number > 0 [m]",
            "rolling_m": "a number >= 0 [m]", "solref": "[time constant > 0 [s], damping ratio > 0]",
            "solimp": "[d0, dwidth, width [m], midpoint, power] with 0 < d0 <= dwidth < 1",
            "cone": " or ".join(f'"{c}"' for c in CONE_TYPES)}

    def __post_init__(self):
        object.__setattr__(self, "sole_size", tuple(float(x) for x in self.sole_size))
        object.__setattr__(self, "solref", tuple(float(x) for x in self.solref))
        object.__setattr__(self, "solimp", tuple(float(x) for x in self.solimp))

    @property
    def r_yaw(self) -> float:
        """[m] radius of the yaw-friction limit ``mu f_z r_yaw``."""
        if self.yaw_model == "radius":
            return float(self.yaw_radius_m)
        return equivalent_friction_radius(self.sole_size)

    @property
    def torsional_m(self) -> float:
        """[m] MuJoCo's torsional friction coefficient of the same floor: ``mu r_yaw``."""
        return self.mu * self.r_yaw

    def yaw_limit(self, fz) -> np.ndarray:
        """[N m] largest yaw friction moment of a foot under normal force ``fz`` [N] (>= 0)."""
        return self.mu * self.r_yaw * np.maximum(np.asarray(fz, float), 0.0)

    def with_mu(self, mu: float) -> "ContactModel":
        """The same contact with another sliding friction (the yaw limit scales with it)."""
        return dataclasses.replace(self, mu=float(mu))

    def as_dict(self) -> dict[str, Any]:
        """JSON form (``[contact]`` keys, plus the derived ``r_yaw_m`` and ``torsional_m``)."""
        d = {"sole_size": list(self.sole_size), "mu": self.mu, "yaw_model": self.yaw_model,
             "yaw_radius_m": self.yaw_radius_m, "rolling_m": self.rolling_m, "solref": list(self.solref),
             "solimp": list(self.solimp), "cone": self.cone}
        d.update(r_yaw_m=self.r_yaw, torsional_m=self.torsional_m)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: object = "contact", where: str = "contact") -> "ContactModel":
        """Inverse of :meth:`as_dict` (derived keys ignored), checked like a TOML table."""
        d = {k: v for k, v in d.items() if k not in ("r_yaw_m", "torsional_m")}
        if d.get("yaw_radius_m") is None:
            d.pop("yaw_radius_m", None)
        return cls.from_table(d, source, where)

    @classmethod
    def from_table(cls, table: Mapping[str, Any], source: object, where: str = "contact",
                   base: "ContactModel | None" = None) -> "ContactModel":
        """Parse a ``[contact]`` table; with ``base`` (the robot's), its keys are overrides.

        Raises:
            InputError: unknown key or a bad value (one line: file, ``contact.KEY``, expected).
        """
        if not isinstance(table, Mapping):
            raise InputError(source, where, f"expected a table, got {table!r}")
        for k in table:
            if k not in cls.KEYS:
                raise InputError(source, f"{where}.{k}", f"unknown key; expected one of: {', '.join(sorted(cls.KEYS))}")

        def bad(k, v):
            return InputError(source, f"{where}.{k}", f"expected {cls.KEYS[k]}, got {v!r}")

        def num(v):
            return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

        kw = dict(vars(base)) if base is not None else {}
        for k, v in table.items():
            if k in ("sole_size", "solref", "solimp"):
                n = {"sole_size": 2, "solref": 2, "solimp": 5}[k]
                if not isinstance(v, (list, tuple)) or len(v) != n or not all(num(x) for x in v):
                    raise bad(k, v)
                v = tuple(float(x) for x in v)
                if k in ("sole_size", "solref") and min(v) <= 0:
                    raise bad(k, v)
                if k == "solimp" and not (0 < v[0] <= v[1] < 1 and v[2] > 0 and 0 < v[3] < 1 and v[4] >= 1):
                    raise bad(k, v)
            elif k in ("yaw_model", "cone"):
                if v not in (YAW_MODELS if k == "yaw_model" else CONE_TYPES):
                    raise bad(k, v)
            else:
                if not num(v) or (k == "mu" and not 0 < v <= 2) or (k == "yaw_radius_m" and v <= 0) \
                        or (k == "rolling_m" and v < 0):
                    raise bad(k, v)
                v = float(v)
            kw[k] = v
        if "sole_size" not in kw:
            raise InputError(source, f"{where}.sole_size", f"missing: {cls.KEYS['sole_size']}")
        if kw.get("yaw_model") == "radius" and kw.get("yaw_radius_m") is None:
            raise InputError(source, f"{where}.yaw_radius_m", 'missing: yaw_model = "radius" needs it (a number > 0 [m])')
        return cls(**kw)

    def check_same(self, other: "ContactModel", source: object, what: str) -> None:
        """Raise :class:`ContactMismatch` naming the first differing key, unless equal."""
        a, b = self.as_dict(), other.as_dict()
        for k in a:
            if a[k] != b[k]:
                raise ContactMismatch(source, f"contact.{k}",
                                      f"{what}: {b[k]!r}, but the motion was planned with {a[k]!r}")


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
