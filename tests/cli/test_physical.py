"""Physical sanity before and during a run (issue 23, item 1): ranges in the schema with their
reasons, the step and memory budget known before anything is allocated, the minimum of control
calls, grasps the chain cannot close refused by check and run, and drift or an internal wrench
beyond the arms' bound making a run ``unphysical`` instead of ``completed``."""

import dataclasses
import math
import random

import numpy as np
import pinocchio as pin
import pytest

from coopmanip.app.build import build_run
from coopmanip.app.scenario import load_scenario, parse_scenario
from coopmanip.cli import main
from coopmanip.errors import InputError
from coopmanip.io.results import AgentRecord, SimulationResult
from coopmanip.models.arm import CLOSURE_TOLERANCE, load_arm, off_task_error
from coopmanip.sim import budget
from coopmanip.sim.config import SimulationConfig
from coopmanip.sim.events import MIN_LEVER, UNPHYSICAL, WRENCH_MARGIN, internal_wrench_bound, qualify


def _base() -> str:
    """The CLI tests' tiny scenario (conftest.py here): two planar WidowX hold the cuboid, 0.05 s."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("cli_conftest", Path(__file__).with_name("conftest.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.BASE


BASE = _base()


def run_cli(capsys, *args):
    code = main(list(args))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


# --- ranges in the schema, each with its reason -----------------------------------------------

RANGES = {
    "mass 1e-300": (("mass = 0.062", "mass = 1e-300"), "object.mass", "round-off"),
    "mass 1e9": (("mass = 0.062", "mass = 1e9"), "object.mass", "100 t"),
    "size 440 m": (("size = [0.135, 0.044, 0.044]", "size = [0.135, 0.044, 440.0]"), "object.size", "[0.001, 10] m"),
    "inertia triangle": (
        ("size = [0.135, 0.044, 0.044]", "inertia = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 3.0]]"),
        "object",
        "triangle inequality",
    ),
    "inertia not definite": (
        ("size = [0.135, 0.044, 0.044]", "inertia = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]"),
        "object",
        "positive",
    ),
    "dt 1e-9": (("duration = 0.05", "duration = 0.5\ndt = 1e-9"), "simulation", "dt 1e-09 s"),
    "duration 1e9": (("duration = 0.05", "duration = 1e9"), "simulation", "one day"),
    "one control call": (("duration = 0.05", "duration = 0.5\ncontrol_rate = 0.1"), "simulation", "1 control call"),
    "drift tolerance 0": (("duration = 0.05", "duration = 0.05\ndrift_tolerance = 0.0"), "drift_tolerance", "positive"),
}


@pytest.mark.parametrize("case", list(RANGES))
def test_a_value_out_of_its_physical_range_is_one_line_naming_the_field_and_why(case, tmp_path, capsys):
    (old, new), field, why = RANGES[case]
    assert old in BASE
    path = tmp_path / "s.toml"
    path.write_text(BASE.replace(old, new))
    for verb in (["check", str(path)], ["run", str(path), "--out", str(tmp_path / "o")]):
        code, _, err = run_cli(capsys, *verb)
        lines = [line for line in err.splitlines() if line.startswith("coopmanip: error:")]
        assert code == 2 and len(lines) == 1 and field in lines[0] and why in lines[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_a_duration_override_meets_the_same_ranges(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(BASE)
    code, _, err = run_cli(capsys, "run", str(path), "--out", str(tmp_path / "o"), "--duration", "1e9")
    assert code == 2 and "--duration" in err and "a day" in err
    # 3 ms at 1 kHz: 3 control calls, fewer than the stated minimum of 5
    code, _, err = run_cli(capsys, "run", str(path), "--out", str(tmp_path / "o"), "--duration", "0.003")
    assert code == 2 and "3 control call(s)" in err and "fewer than the 5" in err
    assert not (tmp_path / "o").exists()


# --- the step and memory budget ---------------------------------------------------------------


def test_logged_rows_are_counted_without_a_loop_exactly_as_the_loop_logs():
    rng = random.Random(3)
    for _ in range(400):
        cfg = SimulationConfig(
            rng.choice([0.01, 0.05, 0.123, 0.3]),
            dt=rng.choice([1e-3, 1e-4, 1 / 960, 3e-3]),
            log_every=rng.randint(1, 30),
            log_dense_until=rng.choice([0.0, 0.001, 0.0333, 0.2, 5.0]),
        )
        assert cfg.logged_rows() == sum(1 for k in range(cfg.n_steps) if cfg.logged(k))


@pytest.fixture(scope="module")
def planar():
    return build_run(parse_scenario(BASE), BASE)


def test_the_budget_counts_rows_times_bytes_and_refuses_beyond_the_step_cap(planar):
    cfg = planar.config
    b = budget.run_budget(cfg, planar.plant)
    # the logged rows, and the last 50 control periods' steps kept for a stop (here all 50 steps)
    assert b.steps == cfg.n_steps == 50 and b.rows == cfg.logged_rows() + cfg.tail_steps() == 50 + 50
    # per row: time, pose (3 + 4), twist, the desired ones, residual, 6 N internal wrench; per
    # planar WidowX (nq = nv = 3): q, dq, tau_cmd, tau, its wrench and the internals' bound
    per_arm = 3 + 3 * 3 + 6 + budget.INTERNALS_PER_JOINT * 3 + budget.INTERNALS_BASE
    assert b.row_bytes == 8 * (28 + 12 + 2 * per_arm)
    # the compiled sampled loop also holds the desired trajectory at each control instant (t = 0 included)
    table = (round(cfg.duration / cfg.control_period) + 1) * budget.TRAJECTORY_SAMPLE_BYTES
    assert b.table_bytes == (table if cfg.implementation == "compiled" else 0)
    assert b.bytes == b.rows * b.row_bytes * budget.PEAK_COPIES + b.table_bytes
    py = budget.run_budget(dataclasses.replace(cfg, implementation="python"), planar.plant)
    assert py.table_bytes == 0 and py.bytes == b.rows * b.row_bytes * budget.PEAK_COPIES
    long = dataclasses.replace(cfg, duration=86400.0, dt=1e-3 / 2)  # 1.7e8 steps
    with pytest.raises(InputError, match=r"1\.73e\+08 steps, more than the 1e\+08"):
        budget.check_budget(long, planar.plant)


def test_a_slow_control_rate_on_a_fine_step_counts_its_tail(planar):
    """A stopped run logs every step of its last 50 control periods: at 1 Hz with dt = 1 us that is
    5e7 steps, kept whatever log_every is (the Python deque and the C++ tail buffer alike)."""
    cfg = dataclasses.replace(planar.config, duration=100.0, dt=1e-6, control_rate=1.0, log_every=10**6)
    assert cfg.tail_steps() == 50 * 10**6 and cfg.logged_rows() == 100
    assert budget.run_budget(cfg, planar.plant).rows == 100 + 50 * 10**6


def test_a_run_whose_logs_exceed_the_free_memory_is_refused_with_the_estimate(planar, monkeypatch):
    monkeypatch.setattr(budget, "available_memory", lambda: 10 * 2**20)  # 10 MiB free
    # 1e5 rows of 2080 bytes, 3 copies (the Python loop: no trajectory table)
    cfg = dataclasses.replace(planar.config, duration=100.0, implementation="python")
    with pytest.raises(InputError) as e:
        budget.check_budget(cfg, planar.plant)
    msg = str(e.value)
    assert "1e+05 logged rows of 2080 bytes" in msg and "0.581 GiB at the peak" in msg and "0.00977 GiB" in msg
    assert "log_every" in msg  # the fix
    budget.check_budget(dataclasses.replace(cfg, log_every=1000), planar.plant)  # 100 rows fit


# --- grasps the chain cannot close ---------------------------------------------------------------


def test_off_task_error_is_the_miss_outside_the_task_coordinates():
    arm = load_arm("planar_widowx")
    d = arm.create_data()
    q = np.array([0.1, 0.4, -0.3])
    from coopmanip.models.arm import ee_placement

    X = ee_placement(arm, d, q)
    assert off_task_error(arm, d, q, X).closes
    moved = pin.SE3(X.rotation, X.translation + np.array([0.02, 0.3, -0.01]))  # x and z are the task's
    miss = off_task_error(arm, d, q, moved)
    assert miss.position == pytest.approx(0.3, abs=1e-12) and miss.angle == 0 and miss.worst == "y"
    turned = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, 0.2) @ X.rotation, X.translation)  # a yaw: not the task's
    miss = off_task_error(arm, d, q, turned)
    assert miss.angle == pytest.approx(0.2, abs=1e-9) and miss.worst == "yaw" and not miss.closes
    ur5 = load_arm("ur5")  # a spatial arm has no coordinate outside its task
    du = ur5.create_data()
    assert off_task_error(ur5, du, ur5.home(), pin.SE3.Random()).closes
    assert CLOSURE_TOLERANCE == 1e-6


OFF_PLANE = BASE.replace("grasp = { position = [-0.0675, 0.0, 0.0] }", "grasp = { position = [-0.0675, 0.3, 0.0] }")
OFF_PLANE = OFF_PLANE.replace(
    "grasp = { position = [0.0675, 0.0, 0.0], rpy", "grasp = { position = [0.0675, -0.3, 0.0], rpy"
)
# in the plane at t = 0, then the desired motion leaves it (y is not a planar arm's coordinate)
LEAVING = BASE.replace(
    'kind = "constant"\nposition = [0.3, 0.0, 0.10]\nrpy = [0.0, 0.0, 0.0]',
    'kind = "sinusoid"\noffset = [0.3, 0.0, 0.1, 0.0, 0.0, 0.0]\namplitude = [0.0, 0.05, 0.0, 0.0, 0.0, 0.0]\n'
    "omega = [0.0, 10.0, 0.0, 0.0, 0.0, 0.0]",
)


@pytest.mark.parametrize(
    "text, words",
    [(OFF_PLANE, ["agent 0", "0.3 m off in y", "planar_xz_pitch"]), (LEAVING, ["arm 0", "t = 0.00 s", "off in y"])],
    ids=["grasp out of the plane", "trajectory out of the plane"],
)
def test_check_and_run_refuse_a_grasp_the_planar_chain_cannot_close(text, words, tmp_path, capsys):
    assert text != BASE
    path = tmp_path / "s.toml"
    path.write_text(text)
    code, out, err = run_cli(capsys, "check", str(path))
    assert code == 2 and "NOT feasible" in out and all(w in err for w in words), err
    code, _, err = run_cli(capsys, "run", str(path), "--out", str(tmp_path / "o"))
    assert code == 2 and all(w in err for w in words) and not (tmp_path / "o").exists()


def test_the_trajectory_check_finds_where_the_motion_leaves_the_plane(tmp_path):
    """Starting in the plane and leaving it later: refused at the first sample off it."""
    from coopmanip.app.check import check_scenario

    text = LEAVING.replace("offset = [0.3, 0.0, 0.1", "offset = [0.3, -0.05, 0.1").replace(
        "omega = [0.0, 10.0", "omega = [0.0, 0.0"
    )
    text = text.replace("amplitude = [0.0, 0.05", "amplitude = [0.0, 0.0")  # a constant y = -0.05: off at t = 0
    rep = check_scenario(parse_scenario(text), text)
    assert not rep.ok and "0.05 m off in y" in rep.problems[0]
    assert "0.05 m off in y" in str(pytest.raises(InputError, build_run, parse_scenario(text), text).value)


@pytest.mark.parametrize("name", ["paper-exp-adaptive", "paper-sim-adaptive"])
def test_the_built_in_grasps_close(name):
    """The paper's planar and spatial layouts: feasible, closure included (the check's own lines)."""
    from coopmanip.app.check import check_scenario

    scn, text = load_scenario(name)
    scn = scn.model_copy(update={"simulation": scn.simulation.model_copy(update={"duration": 2.0})})
    rep = check_scenario(scn, text, n_samples=20)
    assert rep.ok, rep.problems
    steps = round(2.0 / scn.simulation.dt)  # 2000 at 1 kHz, 1920 at 960 Hz
    assert any(line.startswith(f"budget: {steps:,} steps") for line in rep.info), rep.info


# --- drift and internal wrench: not a plain "completed" -------------------------------------------


def _result(residual, wrench, status="completed", tau=0.1, limit=1.0):
    T = len(residual)
    agent = AgentRecord(
        np.zeros((T, 3)),
        np.zeros((T, 3)),
        np.zeros((T, 3)),
        np.full((T, 3), tau),
        np.zeros((T, 6)),
        {},
        {"torque_limit": np.full(3, limit)},
    )
    z = lambda k: np.zeros((T, k))  # noqa: E731
    return SimulationResult(
        np.arange(T) * 1e-3,
        z(3),
        z(4),
        z(6),
        z(3),
        z(4),
        z(6),
        [agent, agent],
        np.asarray(wrench, float),
        np.asarray(residual, float),
        status,
    )


def test_qualify_turns_drift_and_an_internal_wrench_beyond_the_bound_into_events_and_the_status(planar):
    plant, cfg = planar.plant, planar.config
    T = 10
    # the bound: 10 x (two arms' joint capacity, 3 x 1 N m each, over a 1 cm lever + the weight)
    bound = WRENCH_MARGIN * (6 * 1.0 / MIN_LEVER + plant.obj.mass * 9.81)
    ok = _result(np.full(T, 1e-12), np.zeros((T, 12)))
    assert internal_wrench_bound(plant, ok) == pytest.approx(bound, rel=1e-12)
    assert qualify(ok, plant, cfg) is ok and ok.status == "completed"
    res = np.full(T, 1e-12)
    res[4:] = 0.3  # a grasp torn open at t = 4 ms
    drifted = qualify(_result(res, np.zeros((T, 12))), plant, cfg)
    (e,) = drifted.events
    assert drifted.status == UNPHYSICAL and e.kind == "constraint_drift" and e.time == pytest.approx(4e-3)
    assert e.value == pytest.approx(0.3) and "exceeds 1e-06" in e.message
    W = np.zeros((T, 12))
    W[7, 0] = 1.01 * bound
    strained = qualify(_result(np.full(T, 1e-12), W), plant, cfg)
    (e,) = strained.events
    assert strained.status == UNPHYSICAL and e.kind == "internal_wrench" and e.time == pytest.approx(7e-3)
    W[7, 0] = 0.99 * bound  # just within: nothing
    assert qualify(_result(np.full(T, 1e-12), W), plant, cfg).status == "completed"
    # an unsaturated run that commanded beyond its limits: its torques set the capacity
    assert internal_wrench_bound(plant, _result(np.zeros(T), W, tau=5.0)) == pytest.approx(
        WRENCH_MARGIN * (6 * 5.0 / MIN_LEVER + plant.obj.mass * 9.81)
    )
    # a stopped run keeps its status (the stop is the first word), with the event added
    stopped = qualify(_result(res, np.zeros((T, 12)), status="stopped"), plant, cfg)
    assert stopped.status == "stopped" and [e.kind for e in stopped.events] == ["constraint_drift"]


@pytest.mark.parametrize("implementation", ["python", "compiled"])
def test_a_run_whose_constraint_drifts_ends_unphysical_with_exit_1(implementation, tmp_path, capsys):
    """The plant's welds hold to ~1e-12 (m or rad): a 1e-15 tolerance makes them "drift" at once,
    in both implementations of the loop (the compiled one reports it from C++)."""
    text = BASE.replace(
        "duration = 0.05", f'duration = 0.05\ndrift_tolerance = 1e-15\nimplementation = "{implementation}"'
    )
    path = tmp_path / "s.toml"
    path.write_text(text)
    code, out, err = run_cli(capsys, "run", str(path), "--out", str(tmp_path / "o"), "--no-figures")
    assert code == 1 and "unphysical" in out, err
    import json

    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["status"] == UNPHYSICAL and m["steady_position_error_m"] is None
    (drift,) = [e for e in m["events"] if e["kind"] == "constraint_drift"]
    assert drift["value"] > 1e-15 and m["steady_reason"].startswith("run unphysical: constraint residual")
    assert math.isfinite(m["max_position_error_m"])
