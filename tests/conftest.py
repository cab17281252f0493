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


@pytest.fixture(scope="session")
def talos():
    """The registry's Talos (load_robot caches it; modules with their own fixture use theirs)."""
    from ocp_dance.robots import load_robot

    return load_robot("talos")


@pytest.fixture(scope="session")
def g1():
    from ocp_dance.robots import load_robot

    return load_robot("g1")
