"""Shared fixtures: the packaged robot and its grids."""

from __future__ import annotations

import pytest

from host.grid import Grid
from protocol.robot import Robot, load_robot


@pytest.fixture(scope="session")
def robot() -> Robot:
    return load_robot()


@pytest.fixture(scope="session")
def grid_1deg(robot: Robot) -> Grid:
    return Grid.for_robot(robot, "1")
