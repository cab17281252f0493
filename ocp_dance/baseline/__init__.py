"""Baseline reproduction of the paper's task generation (Nakaoka et al. 2007, §5.3-5.5).

* :func:`task_trajectories` - task processors (eqs. 5-10) sampled on a time grid.
* :func:`swing_profile` - one STEP's swing foot on Sigma_s (eqs. 6-9).
  (Both live in :mod:`ocp_dance.tasks.processors`, shared with the OCP; re-exported here.)
* :func:`desired_zmp` - the STAND processor's desired ZMP (eqs. 11-14).
"""

from .desired_zmp import desired_zmp, stand_knots
from ..tasks.processors import (
    SupportPhase,
    SwingProfile,
    TaskTrajectories,
    compose,
    relative,
    support_phases,
    swing_profile,
    task_trajectories,
    waist_height,
)

__all__ = [
    "SupportPhase", "SwingProfile", "TaskTrajectories", "compose", "desired_zmp", "relative",
    "stand_knots", "support_phases", "swing_profile", "task_trajectories", "waist_height",
]
