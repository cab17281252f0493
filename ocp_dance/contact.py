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
        mujoco_grid: (nx, ny) point contacts per sole in MuJoCo, on a grid that spans the
            whole sole (its corners included, so the centre of pressure can reach its edges).
        solref: MuJoCo ``solref`` of the floor contact (time constant [s], damping ratio [-]):
            (0.01, 1.0). MuJoCo's default time constant, 0.02 s, is a generic soft contact; a
            rubber sole under a 30-100 kg robot (stiffness of order 1e6 N/m) has
            ``sqrt(m / k)`` of 5-10 ms. At 0.02 s a loaded sole rocked on its edges
            (cmu_walk's left sole: 15 point contacts down to 2 and back every 50-60 ms, each
            re-impact sliding it at up to 0.1 m/s) and the support slips were 1.5-2 times
            larger (``README.md``). It must be at least twice the simulator's time step
            (:meth:`check_timestep`: when a robot or a problem's overrides are loaded, and when
            the MuJoCo model is built).
        solimp: MuJoCo ``solimp`` (d0, dwidth, width [m], midpoint, power).
        cone: MuJoCo friction cone, one of :data:`CONE_TYPES`.

    MuJoCo represents the same floor: every point contact has the sliding friction ``mu`` and
    no torsional friction of its own, so the sole's yaw friction comes, as on a real sole,
    from the sliding friction of its points about the turning axis. A box (MuJoCo's four
    corner contacts) would resist yaw as ``mu f_z * 0.120 m`` on Talos' sole (elliptic cone),
    1.9 times the plan's uniform-pressure ``mu f_z r_yaw`` (0.064 m); the 5 x 3 grid with the
    pyramidal cone gives 0.073 m (1.13 times) and starts sliding at 1.05 mu (measured with a
    ramped push and twist, ``tests/test_contact.py``).
    """

    sole_size: tuple[float, float]
    mu: float = 0.5
    yaw_model: str = "uniform_pressure"
    yaw_radius_m: float | None = None
    mujoco_grid: tuple[int, int] = (5, 3)
    solref: tuple[float, float] = (0.01, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.9, 0.95, 0.001, 0.5, 2.0)
    cone: str = "pyramidal"

    #: TOML keys of ``[contact]`` and what each must be.
    KEYS = {"sole_size": "[length, width] [m], both > 0", "mu": "a number in (0, 2]",
            "yaw_model": " or ".join(f'"{m}"' for m in YAW_MODELS), "yaw_radius_m": "a number > 0 [m]",
            "mujoco_grid": "[nx, ny] integers >= 2", "solref": "[time constant > 0 [s], damping ratio > 0]",
            "solimp": "[d0, dwidth, width [m], midpoint, power] with 0 < d0 <= dwidth < 1",
            "cone": " or ".join(f'"{c}"' for c in CONE_TYPES)}

    def __post_init__(self):
        object.__setattr__(self, "sole_size", tuple(float(x) for x in self.sole_size))
        object.__setattr__(self, "solref", tuple(float(x) for x in self.solref))
        object.__setattr__(self, "solimp", tuple(float(x) for x in self.solimp))
        object.__setattr__(self, "mujoco_grid", tuple(int(x) for x in self.mujoco_grid))

    @property
    def r_yaw(self) -> float:
        """[m] radius of the yaw-friction limit ``mu f_z r_yaw``."""
        if self.yaw_model == "radius":
            return float(self.yaw_radius_m)
        return equivalent_friction_radius(self.sole_size)

    def sole_points(self) -> np.ndarray:
        """(nx * ny, 2) [m] the MuJoCo point contacts of a sole in its frame (centre at 0)."""
        L, W = self.sole_size
        nx, ny = self.mujoco_grid
        xs, ys = np.linspace(-L / 2, L / 2, nx), np.linspace(-W / 2, W / 2, ny)
        return np.array([[x, y] for x in xs for y in ys])

    def yaw_limit(self, fz) -> np.ndarray:
        """[N m] largest yaw friction moment of a foot under normal force ``fz`` [N] (>= 0)."""
        return self.mu * self.r_yaw * np.maximum(np.asarray(fz, float), 0.0)

    def with_mu(self, mu: float) -> "ContactModel":
        """The same contact with another sliding friction (the yaw limit scales with it)."""
        return dataclasses.replace(self, mu=float(mu))

    def as_dict(self) -> dict[str, Any]:
        """JSON form (``[contact]`` keys, plus the derived ``r_yaw_m``)."""
        d = {"sole_size": list(self.sole_size), "mu": self.mu, "yaw_model": self.yaw_model,
             "yaw_radius_m": self.yaw_radius_m, "mujoco_grid": list(self.mujoco_grid), "solref": list(self.solref),
             "solimp": list(self.solimp), "cone": self.cone}
        d.update(r_yaw_m=self.r_yaw)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: object = "contact", where: str = "contact") -> "ContactModel":
        """Inverse of :meth:`as_dict` (derived keys ignored), checked like a TOML table."""
        d = {k: v for k, v in d.items() if k != "r_yaw_m"}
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
            if k == "mujoco_grid":
                if not isinstance(v, (list, tuple)) or len(v) != 2 or not all(
                        isinstance(x, int) and not isinstance(x, bool) and x >= 2 for x in v):
                    raise bad(k, v)
                v = (int(v[0]), int(v[1]))
            elif k in ("sole_size", "solref", "solimp"):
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
                if not num(v) or (k == "mu" and not 0 < v <= 2) or (k == "yaw_radius_m" and v <= 0):
                    raise bad(k, v)
                v = float(v)
            kw[k] = v
        if "sole_size" not in kw:
            raise InputError(source, f"{where}.sole_size", f"missing: {cls.KEYS['sole_size']}")
        if kw.get("yaw_model") == "radius" and kw.get("yaw_radius_m") is None:
            raise InputError(source, f"{where}.yaw_radius_m", 'missing: yaw_model = "radius" needs it (a number > 0 [m])')
        return cls(**kw)

    def check_timestep(self, timestep_s: float, source: object) -> None:
        """Raise :class:`InputError` on ``contact.solref`` if its time constant is below twice
        the simulator's step ``timestep_s`` [s], where MuJoCo would silently clamp it (the floor
        would then not be this contact model)."""
        if self.solref[0] < 2.0 * float(timestep_s):
            raise InputError(source, "contact.solref",
                             f"time constant {self.solref[0]:g} s is below 2 x sim.timestep_s "
                             f"({2.0 * float(timestep_s):g} s), where MuJoCo clamps it")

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
