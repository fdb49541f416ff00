"""Shared fixtures: arms and closed chains used across the test suite, and headless Chromium."""

from __future__ import annotations

import os
import shutil
import subprocess

# MuJoCo picks its OpenGL backend when first imported, and a test module may import mujoco
# before coopmanip (whose import sets this default): offscreen EGL for the rendering tests.
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from coopmanip.models.arm import load_arm  # noqa: E402
from coopmanip.models.layouts import four_ur5_box, two_planar_widowx  # noqa: E402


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


#: Headless Chromium for the HTML pages (report, 3-D view, sweep summary): WebGL still runs
#: with --disable-gpu, on SwiftShader (CPU), allowed explicitly.
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
    "--virtual-time-budget=5000",
]


@pytest.fixture
def chromium(tmp_path):
    """``chromium(*args)``: run headless Chromium (profile and HOME in the test's tmp_path) and
    return the finished process; fail with the install hint when it is missing."""
    exe = shutil.which("chromium")
    if exe is None:
        pytest.fail(
            "chromium is not installed: run `make system-deps-test` (scripts/install-system-deps.sh test) "
            "to install Debian's chromium; CI installs it before the tests"
        )

    def run(*args):
        cmd = [exe, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}", *args]
        env = {**os.environ, "HOME": str(tmp_path)}
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=90, cwd=tmp_path, env=env)
        assert out.returncode == 0, out.stderr[-2000:]
        return out

    return run
