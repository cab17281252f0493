"""Shared fixtures: the real-capture folder (skipped with a reason when absent)."""

from __future__ import annotations

import pytest

from ocp_dance.resources import shared_mocap_dir


@pytest.fixture(scope="session")
def mocap_dir():
    d = shared_mocap_dir()
    if d is None:
        pytest.skip("real captures not found: set OCP_DANCE_DATA or place shared/mocap beside the repo")
    return d
