"""A small valid scenario to run fast and to break one field at a time."""

import pytest

BASE = """
name = "tiny"
description = "two planar arms hold the cuboid"

[[arms]]
robot = "planar_widowx"
grasp = { position = [-0.0675, 0.0, 0.0] }

[[arms]]
robot = "planar_widowx"
base = { position = [0.603, 0.0, 0.0], rpy = [0.0, 0.0, 3.141592653589793] }
grasp = { position = [0.0675, 0.0, 0.0], rpy = [0.0, 0.0, 3.141592653589793] }

[object]
size = [0.135, 0.044, 0.044]
mass = 0.062

[distribution]
m_star = [1.0, 1.0]
J_star = [0.75, 0.25]

[trajectory]
kind = "constant"
position = [0.3, 0.0, 0.10]
rpy = [0.0, 0.0, 0.0]

[controller]
kind = "gravity_compensation"

[simulation]
duration = 0.05
"""


@pytest.fixture
def base_text():
    return BASE


@pytest.fixture
def write(tmp_path):
    def _write(text, name="s.toml"):
        p = tmp_path / name
        p.write_text(text)
        return p

    return _write
