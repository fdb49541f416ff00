"""Shared fixtures: arms and closed chains used across the test suite."""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip.models.arm import load_arm
from coopmanip.models.layouts import four_ur5_box, two_planar_widowx


@pytest.fixture(scope="session")
def ur5():
    return load_arm("ur5")


@pytest.fixture(scope="session")
def panda():
    return load_arm("panda")


@pytest.fixture(scope="session")
def planar():
    return load_arm("planar_widowx")


@pytest.fixture(scope="session")
def four_ur5():
    L = four_ur5_box()
    return L.arms, L.grasps, L.obj, L.X_WO


@pytest.fixture(scope="session")
def two_planar():
    L = two_planar_widowx()
    return L.arms, L.grasps, L.obj, L.X_WO


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)
