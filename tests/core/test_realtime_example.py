"""The real-time example (core/examples/realtime_agent.cpp): one agent's law from an agent
bundle, stepped in C++ without Python, against the Python reference.

``paper-sim-adaptive`` (4 UR5) runs 0.5 s with the Python implementation while agent 0's
controller is wrapped in a recorder (its sensor readings at each control instant and its
commanded torques). Agent 0's bundle is exported from a second freshly built controller
(controllers hold state), the example replays the recorded readings with ``--no-pace`` and
its torques must equal the Python controller's; then it runs paced at 1 kHz for 0.2 s.

Tolerance against Python (RTOL = 1e-12, relative, normwise per step: max |C++ - Python| /
max |Python|), as in test_laws.py and for the same reasons: the C++ law repeats numpy's
expressions in the same order but not its dense kernels (OpenBLAS / LAPACK against
Eigen's products and partial-pivot LU; the fused Slotine-Li regressor sums the
polarization's sweeps in another order), a few ulps of the largest term amplified at most
by the task Jacobian's condition number (<= 12.7 along this trajectory), and the adaptive
estimates carry relative round-off only from step to step (~1e-14 measured over hundreds
of steps). The bundle itself adds nothing: the model travels as saveToString, every
number as repr (exact round trip), the readings and torques as %.17g. That is checked
directly: the example's torques are bit-identical to those of ``compile_controller``'s law
(the same C++ code, in-process) fed the same readings.
"""

from __future__ import annotations

import dataclasses
import re
import subprocess
import time

import numpy as np
import pinocchio  # noqa: F401  (libpinocchio_default.so before coopmanip_core)
import pytest

core = pytest.importorskip("coopmanip_core")
if not hasattr(core, "example_program"):
    pytest.skip("this coopmanip_core build has no example programs (rebuild: make core)", allow_module_level=True)

from coopmanip_core.bundle import read_agent_arrays  # noqa: E402

from coopmanip.app.build import build_run  # noqa: E402
from coopmanip.app.scenario import load_scenario  # noqa: E402
from coopmanip.sim.compiled.bundle import export_agent_bundle  # noqa: E402
from coopmanip.sim.compiled.laws import compile_controller  # noqa: E402
from coopmanip.sim.runner import simulate  # noqa: E402

RTOL = 1e-12
DURATION = 0.5  # s of closed loop recorded
PACED = 0.2  # s of the paced run
AGENT = 0


class RecordingController:
    """Wraps a controller: records the readings of every call and the commanded torques."""

    def __init__(self, inner):
        self.inner = inner
        self.init = None
        self.rows: list[np.ndarray] = []
        self.tau: list[np.ndarray] = []

    def initialize(self, t0, q0, dq0):
        self.init = np.concatenate([[t0], q0, dq0])
        self.inner.initialize(t0, q0, dq0)

    def __call__(self, t, q, dq):
        out = self.inner(t, q, dq)
        self.rows.append(np.concatenate([[t], q, dq]))
        self.tau.append(np.array(out.tau, dtype=float))
        return out

    def __getattr__(self, name):
        return getattr(self.inner, name)


def record_and_export(name, duration: float, d):
    """Run scenario ``name`` (or a ``(scenario, text)`` pair) for ``duration`` s (Python
    implementation) recording agent 0, and export agent 0's bundle from a second freshly built
    controller into ``d``."""
    scn, text = load_scenario(name) if isinstance(name, str) else name
    rs = build_run(scn, text)
    config = dataclasses.replace(rs.config, duration=duration, implementation="python")
    rec = RecordingController(rs.controllers[AGENT])
    controllers = list(rs.controllers)
    controllers[AGENT] = rec
    res = simulate(
        rs.plant, controllers, rs.q0, rs.v0, config, rs.disturbances, rs.trajectory, rs.distribution, scn.name
    )
    assert res.status == "completed", res.status
    rows, tau = np.array(rec.rows), np.array(rec.tau)
    assert len(rows) == -(-config.n_steps // config.control_every)
    np.testing.assert_array_equal(rec.init, rows[0])  # initialized with the first reading

    period = config.control_period
    t_end = max(config.n_steps - 1, 0) * config.dt  # the last control instant (as the compiled loop)
    fresh = build_run(scn, text).controllers[AGENT]  # a second, unstepped controller
    bundle = export_agent_bundle(fresh, d / "bundle", period, t_end)
    sensors = d / "sensors.txt"
    np.savetxt(sensors, rows, fmt="%.17g", header="t q dq of agent 0 at each control instant")
    return dict(rows=rows, tau=tau, period=period, t_end=t_end, bundle=bundle, sensors=sensors, dir=d, fresh=fresh)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    return record_and_export("paper-sim-adaptive", DURATION, tmp_path_factory.mktemp("realtime"))


def compare_to_python(got: np.ndarray, rows: np.ndarray, tau_py: np.ndarray) -> float:
    assert got.shape == (len(rows), 1 + tau_py.shape[1])
    np.testing.assert_array_equal(got[:, 0], rows[:, 0])
    worst = 0.0
    for k, (a, b) in enumerate(zip(got[:, 1:], tau_py)):
        e = float(np.abs(a - b).max() / np.abs(b).max())
        assert e <= RTOL, f"step {k} (t = {rows[k, 0]}): torques differ by {e:.3g} (relative)"
        worst = max(worst, e)
    return worst


def compiled_torques(fresh, rows: np.ndarray, period: float, t_end: float, nq: int) -> np.ndarray:
    """The same readings through compile_controller's law, in-process."""
    cc = compile_controller(fresh, period, t_end)
    cc.initialize(rows[0, 0], rows[0, 1 : 1 + nq], rows[0, 1 + nq :])
    return np.array([cc(r[0], r[1 : 1 + nq], r[1 + nq :]).tau for r in rows])


def run_example(*args, timeout=120):
    prog = core.example_program("realtime_agent")
    t0 = time.perf_counter()
    p = subprocess.run([prog, *map(str, args)], capture_output=True, text=True, timeout=timeout)
    return p, time.perf_counter() - t0


def timings(stdout: str) -> dict[str, float]:
    out = {}
    for key in ("median_step_us", "worst_step_us", "deadline_misses"):
        m = re.search(rf"^{key} (\S+)$", stdout, re.MULTILINE)
        assert m, f"no {key!r} line in the output:\n{stdout}"
        out[key] = float(m.group(1))
    assert 0 < out["median_step_us"] <= out["worst_step_us"], out
    assert out["deadline_misses"] == int(out["deadline_misses"]) >= 0, out
    return out


def load_torques(path) -> np.ndarray:
    return np.atleast_2d(np.loadtxt(path, comments="#"))


def test_bundle_fields(recorded):
    a = read_agent_arrays(recorded["bundle"])
    assert a["law"] == ["adaptive"] and a["bundle_format"][0, 0] == 2 and a["agent"][0, 0] == AGENT
    n = len(a["desired_t"])
    assert n == round(recorded["t_end"] / recorded["period"]) + 1
    assert a["desired_R"].shape == (n, 9) and a["epoch_B"].shape[1] == 36
    assert a["epoch_start"][0, 0] == -np.inf
    assert (recorded["bundle"] / "model.txt").read_text() == recorded["fresh"].ctx.arm.model.saveToString()


def test_example_matches_python(recorded):
    rows, tau_py = recorded["rows"], recorded["tau"]
    out = recorded["dir"] / "tau_nopace.txt"
    p, _ = run_example(recorded["bundle"], recorded["sensors"], out, "--no-pace")
    assert p.returncode == 0, p.stderr + p.stdout
    timings(p.stdout)
    print(f"\nrealtime_agent --no-pace: {p.stdout.strip()}")
    got = load_torques(out)
    worst = compare_to_python(got, rows, tau_py)
    print(f"worst relative torque difference C++ example vs Python over {len(rows)} steps: {worst:.2e}")

    # The bundle is lossless: the same law built in-process by compile_controller (from the
    # exported, still unstepped controller) gives the same bits.
    nq = recorded["fresh"].ctx.arm.nq
    tau_cc = compiled_torques(recorded["fresh"], rows, recorded["period"], recorded["t_end"], nq)
    np.testing.assert_array_equal(got[:, 1:], tau_cc)


def test_example_ppc_matches_python(tmp_path):
    """The PPC law through a bundle: paper-sim-ppc-1khz (4 UR5, sampled at 1 kHz), 0.5 s."""
    r = record_and_export("paper-sim-ppc-1khz", DURATION, tmp_path)
    a = read_agent_arrays(r["bundle"])
    assert a["law"] == ["ppc"] and a["funnels_s"].shape == (6, 3)
    out = tmp_path / "tau.txt"
    p, _ = run_example(r["bundle"], r["sensors"], out, "--no-pace")
    assert p.returncode == 0, p.stderr + p.stdout
    timings(p.stdout)
    got = load_torques(out)
    worst = compare_to_python(got, r["rows"], r["tau"])
    print(f"\nPPC: worst relative torque difference C++ example vs Python over {len(got)} steps: {worst:.2e}")
    nq = r["fresh"].ctx.arm.nq
    np.testing.assert_array_equal(got[:, 1:], compiled_torques(r["fresh"], r["rows"], r["period"], r["t_end"], nq))


@pytest.mark.parametrize(
    "kind, gains",
    [
        ("computed_torque", {"K_p": 50.0, "K_d": 10.0}),
        ("impedance", {"K": [80.0, 80.0, 80.0, 2.0, 2.0, 2.0], "D": [4.0, 4.0, 4.0, 0.1, 0.1, 0.1]}),
        ("gravity_compensation", {}),
    ],
)
def test_every_compiled_law_travels_in_a_bundle(tmp_path, kind, gains):
    """The bundle reader is written once for all laws (their declared parameters): the other laws
    on the planar experiment, through realtime_agent, give the bits of compile_controller's law."""
    from coopmanip.app.controllers import CONTROLLERS

    scn, text = load_scenario("paper-exp-adaptive")
    scn = scn.model_copy(update={"controller": CONTROLLERS[kind](kind=kind, **gains)})
    r = record_and_export((scn, text), 0.1, tmp_path)
    a = read_agent_arrays(r["bundle"])
    assert a["law"] == [kind] and all(name in a for name in gains)
    out = tmp_path / "tau.txt"
    p, _ = run_example(r["bundle"], r["sensors"], out, "--no-pace")
    assert p.returncode == 0, p.stderr + p.stdout
    got = load_torques(out)
    compare_to_python(got, r["rows"], r["tau"])
    nq = r["fresh"].ctx.arm.nq
    np.testing.assert_array_equal(got[:, 1:], compiled_torques(r["fresh"], r["rows"], r["period"], r["t_end"], nq))


def test_example_paced(recorded):
    out = recorded["dir"] / "tau_paced.txt"
    # --warmup: untimed steps on the first reading, then the law is initialized again (the
    # torques must not change: checked against the --no-pace run below).
    p, wall = run_example(recorded["bundle"], recorded["sensors"], out, "--duration", PACED, "--warmup", 20)
    assert p.returncode == 0, p.stderr + p.stdout
    print(f"\nrealtime_agent paced {PACED} s: {p.stdout.strip()} (wall {wall:.3f} s)")
    assert "paced" in p.stdout and "not paced" not in p.stdout
    tm = timings(p.stdout)
    assert re.search(r"^worst_wakeup_late_us \S+$", p.stdout, re.MULTILINE)
    n = int(round(PACED / recorded["period"])) + 1
    got = load_torques(out)
    assert got.shape[0] == n
    assert wall >= n * recorded["period"] * 0.95  # it did wait for the 1 kHz releases
    assert tm["deadline_misses"] <= n
    nopace = recorded["dir"] / "tau_nopace.txt"
    if nopace.exists():
        np.testing.assert_array_equal(got, load_torques(nopace)[:n])


def test_bad_bundle_names_file_and_field(recorded, tmp_path):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(recorded["bundle"], bad)
    orig = (bad / "agent.txt").read_text().splitlines()

    def expect(lines, message):
        (bad / "agent.txt").write_text("\n".join(lines) + "\n")
        p, _ = run_example(bad, recorded["sensors"], tmp_path / "tau.txt", "--no-pace")
        assert p.returncode == 1 and message in p.stderr, p.stderr

    k = next(i for i, s in enumerate(orig) if s.startswith("K_v "))
    expect([*orig[:k], "K_v 1 3 400 400 400", *orig[k + 1 :]], f"agent.txt:{k + 1}: field 'K_v': expected 6 values")
    expect([s for s in orig if not s.startswith("theta_i0 ")], "field 'theta_i0': missing")
    expect([*orig, "K_p 1 1 5"], f"agent.txt:{len(orig) + 1}: field 'K_p': unknown field")
    expect([*orig[:k], "K_v 1 6 400 400 x 400 400 400", *orig[k + 1 :]], "field 'K_v': value 3 'x' is not a number")
