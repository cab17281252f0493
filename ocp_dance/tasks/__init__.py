"""Leg tasks: models, JSON contract and recognition from captures (paper §3-4)."""

from .model import FORMAT, MidPoint, Squat, Stand, Step, TaskSequence

__all__ = ["FORMAT", "MidPoint", "Squat", "Stand", "Step", "TaskSequence"]
