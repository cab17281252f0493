"""Retargeting of the dancer's upper body onto a robot (Nakaoka et al. 2007, §6.3)."""

from .limits import limit_range, limit_velocity
from .upper_body import UpperBody, dancer_angles, retarget_upper_body

__all__ = ["UpperBody", "dancer_angles", "limit_range", "limit_velocity", "retarget_upper_body"]
