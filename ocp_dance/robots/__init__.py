"""Robot registry: humanoids described by one TOML file each (``talos.toml``, ``g1.toml``).

>>> from ocp_dance.robots import load_robot
>>> robot = load_robot("talos")          # or load_robot("path/to/my_robot.toml")
>>> q = robot.standing_q()               # (nq,) standing posture, soles on z = 0
>>> robot.sole_placement(q, "left")      # pin.SE3 of the left sole centre in the world
"""

from .registry import (
    ANATOMICAL_ANGLES,
    ExecutionParams,
    JointDrive,
    Robot,
    RobotConfigError,
    anatomical_axis,
    build_collision_model,
    describe_robots,
    list_robots,
    load_robot,
)
from .soles import SoleMeasurement, measure_sole

__all__ = [
    "ANATOMICAL_ANGLES",
    "ExecutionParams",
    "JointDrive",
    "Robot",
    "RobotConfigError",
    "SoleMeasurement",
    "anatomical_axis",
    "build_collision_model",
    "describe_robots",
    "list_robots",
    "load_robot",
    "measure_sole",
]
