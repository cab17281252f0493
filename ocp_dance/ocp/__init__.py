"""Whole-body optimal-control problem: CasADi twin of the Pinocchio model, transcription, solve."""

from .twin import CasadiTwin, UnsupportedJoint

__all__ = ["CasadiTwin", "UnsupportedJoint"]
