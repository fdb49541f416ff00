"""A user's own law named by a scenario (``kind = "custom"``, ``factory``): found beside the scenario
file, on ``sys.path`` or through an entry point, built once per agent with that agent's own context,
guarded at run time, and usable by every verb. The law files live in a temporary folder outside the
package, as a user's would."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest

from coopmanip.app.build import build_run
from coopmanip.app.scenario import parse_scenario
from coopmanip.app.tune_space import default_gains, parse_gain
from coopmanip.control.custom import ENTRY_POINT_GROUP, GuardedLaw, LawError
from coopmanip.errors import InputError

#: Two planar arms holding the cuboid still (as tests/cli/conftest.py).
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

LAW = '''
"""A user's law: the gravity-compensation baseline plus joint damping (N m s/rad)."""
import numpy as np

from coopmanip.control.base import ControlOutput
from coopmanip.control.gravity import GravityCompensation

SEEN = []  # (agent index, its grasp offset): what each call of the factory got


class DampedHold:
    def __init__(self, ctx, damping):
        self.inner, self.damping = GravityCompensation(ctx), float(damping)

    def initialize(self, t0, q0, dq0):
        self.inner.initialize(t0, q0, dq0)

    def __call__(self, t, q, dq):
        out = self.inner(t, q, dq)
        d = -self.damping * np.asarray(dq)
        return ControlOutput(out.tau + d, {"damping": d, "u": out.internals["u"]})


def make(ctx, damping=0.1):
    SEEN.append((ctx.index, tuple(ctx.grasp.p_EO_O)))
    return DampedHold(ctx, damping)


def answer(ctx):
    return 42


def raising(ctx):
    raise RuntimeError("no gains for this arm")


class Broken(DampedHold):
    def initialize(self, t0, q0, dq0):
        raise ValueError("cannot start")


def broken(ctx):
    return Broken(ctx, 0.0)


class Short(DampedHold):
    def __call__(self, t, q, dq):
        return ControlOutput(np.zeros(2))


def short(ctx):
    return Short(ctx, 0.0)


class Late(DampedHold):
    """Fails after the start: a NaN torque at t >= 0.02 s, or an exception (mode)."""

    def __init__(self, ctx, mode):
        super().__init__(ctx, 0.0)
        self.mode = mode

    def __call__(self, t, q, dq):
        out = super().__call__(t, q, dq)
        if t >= 0.02:
            if self.mode == "nan":
                return ControlOutput(np.full(len(q), np.nan), out.internals)
            raise KeyError("lost its table")
        return out


def late(ctx, mode="nan"):
    return Late(ctx, mode)
'''


def scenario(factory: str, params: str = "") -> str:
    table = f"factory = {json.dumps(factory)}\n" + (f"params = {{ {params} }}\n" if params else "")
    return BASE.replace('kind = "gravity_compensation"\n', 'kind = "custom"\n' + table)


@pytest.fixture
def law_dir(tmp_path):
    d = tmp_path / "lab"
    d.mkdir()
    (d / "my_law.py").write_text(textwrap.dedent(LAW))
    return d


def cli(*args, cwd, env=None, timeout=120):
    cmd = [sys.executable, "-m", "coopmanip.cli", *map(str, args)]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def test_a_law_file_beside_the_scenario_runs_and_logs_its_internals(law_dir, tmp_path):
    """The done-when case: a law file outside the package, named by factory, runs (with the compiled
    core installed or not): exit 0, its internals in results.h5, and metrics.json says which
    implementation ran and why. Run from another folder: the law is found beside the scenario."""
    (law_dir / "s.toml").write_text(scenario("my_law:make", "damping = 0.05"))
    p = cli("run", law_dir / "s.toml", "--out", tmp_path / "out", "--no-figures", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    with h5py.File(tmp_path / "out" / "results.h5") as f:
        for i in (0, 1):
            g = f[f"agents/{i}"]
            assert set(g["controller"]) == {"damping", "u"}
            dq, d = g["dq"][()], g["controller/damping"][()]
            np.testing.assert_allclose(d[1:], -0.05 * dq[1:], rtol=0, atol=1e-15)  # the law's own internal
            assert g.attrs["controller_law"] == "custom" and g.attrs["controller_factory"] == "my_law:make"
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["implementation"] == "python" and m["controller"] == "custom"
    assert m["implementation_reason"] == "no compiled twin for the user's law my_law:make"
    assert "implementation  " in p.stdout and "the user's law my_law:make" in p.stdout


def test_the_shipped_example_law_runs_from_anywhere(tmp_path):
    """examples/custom-law (docs/extending.md's route 1), as a user copies it: the law file beside
    its scenario, run from another folder. Its internal is the damping torque it added."""
    example = Path(__file__).resolve().parents[2] / "examples" / "custom-law"
    p = cli("run", example / "hold.toml", "--out", tmp_path / "out", "--no-figures", "--duration", "0.1", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    with h5py.File(tmp_path / "out" / "results.h5") as f:
        g = f["agents/1"]
        dq, d = g["dq"][()], g["controller/damping"][()]
        np.testing.assert_allclose(d[1:], -0.05 * dq[1:], rtol=0, atol=1e-15)  # params.damping = 0.05
        assert g.attrs["controller_factory"] == "damped_hold:make"
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["status"] == "completed"


def test_each_agent_gets_its_own_context(law_dir):
    """The factory is called once per agent, with that agent's own context (decentralized by construction)."""
    text = scenario("my_law:make")
    rs = build_run(parse_scenario(text), text, law_dir)
    assert all(isinstance(c, GuardedLaw) for c in rs.controllers)
    mod = sys.modules[type(rs.controllers[0].inner).__module__]
    assert mod.SEEN == [(0, tuple(rs.grasps[0].p_EO_O)), (1, tuple(rs.grasps[1].p_EO_O))]
    assert rs.decision.implementation == "python"


def test_a_module_on_sys_path_and_an_entry_point(law_dir, tmp_path):
    """Not beside the scenario: the module on sys.path (PYTHONPATH), or an installed package's entry
    point in the group coopmanip.controllers, named without a colon."""
    site = tmp_path / "site"
    (site / "lab_laws-1.0.dist-info").mkdir(parents=True)
    (site / "lab_laws.py").write_text(textwrap.dedent(LAW))
    (site / "lab_laws-1.0.dist-info" / "METADATA").write_text("Metadata-Version: 2.1\nName: lab-laws\nVersion: 1.0\n")
    (site / "lab_laws-1.0.dist-info" / "entry_points.txt").write_text(
        f"[{ENTRY_POINT_GROUP}]\ndamped = lab_laws:make\n"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]))
    for factory in ("lab_laws:make", "damped"):
        (tmp_path / "s.toml").write_text(scenario(factory))
        p = cli(
            "run",
            tmp_path / "s.toml",
            "--out",
            tmp_path / factory.replace(":", "_"),
            "--no-figures",
            cwd=tmp_path,
            env=env,
        )
        assert p.returncode == 0, p.stderr
    (tmp_path / "s.toml").write_text(scenario("no_such_law"))
    p = cli("check", tmp_path / "s.toml", cwd=tmp_path, env=env)
    assert p.returncode == 2 and "no law of that name is registered" in p.stderr and "damped" in p.stderr


@pytest.mark.parametrize(
    "factory, message",
    [
        ("nowhere:make", "no module 'nowhere' beside the scenario"),
        ("my_law:missing", "module 'my_law' has no function 'missing'"),
        ("my_law:answer", "returned int for agent 0; return an AgentController"),
        ("my_law:raising", "raised RuntimeError for agent 0: no gains for this arm"),
        ("my_law:broken", "agent 0: the law my_law:broken raised ValueError in initialize at t = 0.0000 s"),
        ("my_law:short", "returned tau of shape (2,)"),
        ("my_law:make, x", "give MODULE:FUNCTION"),
    ],
)
def test_errors_before_the_run_are_one_line_with_exit_2(law_dir, tmp_path, factory, message):
    (law_dir / "s.toml").write_text(scenario(factory))
    p = cli("run", law_dir / "s.toml", "--out", tmp_path / "out", cwd=tmp_path)
    err = [line for line in p.stderr.splitlines() if "warning" not in line]
    assert p.returncode == 2 and len(err) == 1 and message in err[0], p.stderr
    assert "Traceback" not in p.stderr and not (tmp_path / "out").exists()


def test_check_refuses_what_run_refuses_and_says_what_it_cannot_judge(law_dir, tmp_path):
    (law_dir / "s.toml").write_text(scenario("my_law:broken"))
    p = cli("check", law_dir / "s.toml", cwd=tmp_path)
    assert p.returncode == 2 and "raised ValueError in initialize" in p.stdout, (p.stdout, p.stderr)
    (law_dir / "s.toml").write_text(scenario("my_law:make"))
    p = cli("check", law_dir / "s.toml", cwd=tmp_path)
    assert p.returncode == 0 and "check cannot judge its stability" in p.stdout, p.stdout


def test_an_unknown_parameter_is_named(law_dir, tmp_path):
    (law_dir / "s.toml").write_text(scenario("my_law:make", "dampin = 0.1"))
    p = cli("run", law_dir / "s.toml", "--out", tmp_path / "out", cwd=tmp_path)
    assert p.returncode == 2 and "dampin" in p.stderr and "controller.params" in p.stderr


@pytest.mark.parametrize("mode, status, message", [("nan", 1, "non-finite torque command"), ("raise", 1, "KeyError")])
def test_faults_during_the_run_are_a_documented_stop(law_dir, tmp_path, mode, status, message):
    """At run time a bad command or an exception stops the run with its time (exit 1), results written."""
    (law_dir / "s.toml").write_text(scenario("my_law:late", f'mode = "{mode}"'))
    p = cli("run", law_dir / "s.toml", "--out", tmp_path / "out", "--no-figures", cwd=tmp_path)
    assert p.returncode == status and message in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    (stop,) = [e for e in m["events"] if e["kind"] == "controller_stop"]
    assert m["status"] == "stopped" and abs(stop["time"] - 0.02) < 1e-9


def test_the_guard_catches_a_changing_layout():
    class Shifty:
        n = 0

        def initialize(self, t0, q0, dq0):
            pass

        def __call__(self, t, q, dq):
            self.n += 1
            return (
                np.zeros(3) if self.n == 1 else __import__("coopmanip").control.ControlOutput(np.zeros(3), {"x": [1.0]})
            )

    g = GuardedLaw(Shifty(), "lab:shifty", 0, 3)
    g(0.0, np.zeros(3), np.zeros(3))
    with pytest.raises(LawError, match="changed its internals"):
        g(0.01, np.zeros(3), np.zeros(3))


def test_tune_and_sweep_reach_its_params(law_dir):
    """tune searches controller.params.* (named: a user's law declares no defaults), and a sweep's
    run finds the law beside the base scenario."""
    from coopmanip.app.sweep import SweepRun, run_one

    text = scenario("my_law:make", "damping = 0.05")
    data = parse_scenario(text).model_dump(mode="json")
    g = parse_gain("controller.params.damping", data)
    assert g.targets == ("controller.params.damping",) and g.bases == (0.05,)
    with pytest.raises(InputError, match="--gain controller.params.NAME"):
        default_gains(data)
    row = run_one(text, SweepRun(0, {"controller.params.damping": 0.2}), 0.02, law_folder=str(law_dir))
    assert row["status"] == "completed", row


@pytest.mark.slow
def test_plot_and_compare_of_a_custom_run(law_dir, tmp_path):
    """plot redraws a custom run from its results (the law need not be found again); compare runs
    it on both engines."""
    (law_dir / "s.toml").write_text(scenario("my_law:make"))
    assert cli("run", law_dir / "s.toml", "--out", tmp_path / "out", "--no-figures", cwd=tmp_path).returncode == 0
    moved = tmp_path / "elsewhere"
    moved.mkdir()
    p = cli("plot", tmp_path / "out" / "results.h5", cwd=moved)
    assert p.returncode == 0, p.stderr
    p = cli("compare", law_dir / "s.toml", "--out", tmp_path / "cmp", "--duration", "0.02", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
