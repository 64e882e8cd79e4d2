"""Shared fixtures: the real G1 from example-robot-data and the default task file, loaded once."""

from __future__ import annotations

import pytest

from wbc_push.robot import RobotSpec, load_robot
from wbc_push.taskfile import TaskConfig, load_tasks


@pytest.fixture(scope="session")
def g1() -> RobotSpec:
    return load_robot("g1")


@pytest.fixture(scope="session")
def tasks() -> TaskConfig:
    return load_tasks("default")
