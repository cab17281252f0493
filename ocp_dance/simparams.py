"""The ``[sim]`` table (robot TOML, overridable per problem): how MuJoCo executes a Motion
(:class:`SimParams`, ``robot.sim``; read by :mod:`ocp_dance.sim`).

::

    [sim]
    timestep_s = 0.001          # [s] MuJoCo step
    servo_kp_per_kg = 41.2      # [N m/rad per kg] servo stiffness per kilogram the joint carries
    servo_kd_inertia = 0.1      # [kg m^2] kd = 2 sqrt(kp * servo_kd_inertia) (critical on it)
    noslip_iterations = 20      # MuJoCo's no-slip post-processing iterations
    fall_height = 0.6           # [-] fallen: base below this fraction of its planned height
    load_fraction = 0.05        # [-] a sole carries load above this fraction of the weight
    stabilizer_k_zmp = 4.0      # [1/s] waist velocity per metre of measured ZMP error
    stabilizer_k_com = 5.5      # [1/s] waist velocity per metre of CoM error (> k_zmp)
    stabilizer_max_m = 0.03     # [m] largest waist offset
    stabilizer_filter_s = 0.05  # [s] low-pass time constant of the measured ZMP error

Every key is optional; unknown keys, wrong types and values out of range are one-line errors
naming ``sim.KEY``. The stabilizer is the paper's (§6.5) after Kajita et al. (2010): on the
linear inverted pendulum its error dynamics are stable for ``k_com > k_zmp > 0``, which is
checked.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

from .errors import InputError

__all__ = ["SimParams"]


@dataclass(frozen=True)
class SimParams:
    """Validated ``[sim]`` table (see the module docstring for the keys and units).

    The servo of a joint that carries the mass ``m`` (its subtree, plus the whole robot for a
    leg joint) has ``kp = servo_kp_per_kg * max(m, 0.5 kg)`` [N m/rad] and
    ``kd = 2 sqrt(kp * servo_kd_inertia)`` [N m s/rad].

    ``stabilizer_filter_s`` was 0.02 s: under the robustness suite's 30 ms actuation delay the
    measured ZMP lags the reference's fast moves across a double support by several centimetres,
    and the stabilizer answered those transients with the waist (the default dance's OCP motion
    fell at 27.8-28.0 s with the delay alone); at 0.05 s the centre-of-mass term carries them
    (combined perturbations, 6 trials: 3 -> 6 survived; the nominal execution 3.2 mm / 1.05 deg ->
    3.2 mm / 0.83 deg).
    """

    timestep_s: float = 0.001
    servo_kp_per_kg: float = 41.2
    servo_kd_inertia: float = 0.1
    noslip_iterations: int = 20
    fall_height: float = 0.6
    load_fraction: float = 0.05
    stabilizer_k_zmp: float = 4.0
    stabilizer_k_com: float = 5.5
    stabilizer_max_m: float = 0.03
    stabilizer_filter_s: float = 0.05

    #: (low, high) open ranges of the numeric keys
    RANGES = {"timestep_s": (0.0, 0.01), "servo_kp_per_kg": (0.0, math.inf), "servo_kd_inertia": (0.0, math.inf),
              "fall_height": (0.0, 1.0), "load_fraction": (0.0, 1.0), "stabilizer_k_zmp": (0.0, math.inf),
              "stabilizer_k_com": (0.0, math.inf), "stabilizer_max_m": (0.0, 1.0), "stabilizer_filter_s": (0.0, 10.0)}

    @classmethod
    def from_table(cls, table: Mapping[str, Any] | None, source: object, where: str = "sim",
                   base: "SimParams | None" = None) -> "SimParams":
        """Parse a ``[sim]`` table; with ``base``, its keys override it.

        Raises:
            InputError: unknown key, wrong type or out of range (one line naming ``sim.KEY``).
        """
        table = dict(table or {})
        names = {f.name for f in dataclasses.fields(cls)}
        for k in table:
            if k not in names:
                raise InputError(source, f"{where}.{k}", f"unknown key; expected one of: {', '.join(sorted(names))}")
        kw: dict[str, Any] = dict(vars(base)) if base is not None else {}
        for k, v in table.items():
            if k == "noslip_iterations":
                if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                    raise InputError(source, f"{where}.{k}", f"expected an integer >= 0, got {v!r}")
                kw[k] = v
                continue
            lo, hi = cls.RANGES[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo < v < hi:
                raise InputError(source, f"{where}.{k}", f"expected a number in ({lo:g}, {hi:g}), got {v!r}")
            kw[k] = float(v)
        out = cls(**kw)
        if out.stabilizer_k_com <= out.stabilizer_k_zmp:
            raise InputError(source, f"{where}.stabilizer_k_com",
                             f"must exceed stabilizer_k_zmp ({out.stabilizer_k_zmp:g}) for a stable stabilizer, "
                             f"got {out.stabilizer_k_com:g}")
        return out

    def servo_gains(self, carried_kg: float) -> tuple[float, float]:
        """(kp [N m/rad], kd [N m s/rad]) of a servo that carries ``carried_kg``."""
        kp = self.servo_kp_per_kg * max(float(carried_kg), 0.5)
        return kp, 2.0 * math.sqrt(kp * self.servo_kd_inertia)
