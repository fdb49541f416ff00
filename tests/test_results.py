"""HDF5 results: round trip, layout, and atomic writes."""

import os

import h5py
import numpy as np
import pytest

from coopmanip.control.base import AgentContext
from coopmanip.control.gravity import GravityCompensation
from coopmanip.io.results import COMPRESSION, SimulationResult
from coopmanip.models.grasp import LoadDistribution
from coopmanip.sim.config import AgentFailure, SimulationConfig
from coopmanip.sim.plant import build_plant, consistent_state
from coopmanip.sim.runner import simulate


@pytest.fixture(scope="module")
def result(two_planar):
    arms, grasps, obj, X_WO = two_planar
    offs = [g.p_EO_O for g in grasps]
    dist = LoadDistribution.create([1, 1], [0.75, 0.25], offs)
    plant = build_plant(arms, grasps, obj)
    q0, v0 = consistent_state(plant, X_WO)
    ctrls = [GravityCompensation(AgentContext(i, a, g, offs, dist, obj)) for i, (a, g) in enumerate(zip(arms, grasps))]
    return simulate(
        plant,
        ctrls,
        q0,
        v0,
        SimulationConfig(0.02, failures=[AgentFailure(1, 0.01)]),
        distribution=dist,
        scenario="name = 'test'\n",
    )


@pytest.mark.parametrize("compression", [COMPRESSION, None, ("lzf", None)])
def test_round_trip(result, tmp_path, compression):
    """Bit for bit, whatever the compression: the default, none (the files of earlier versions,
    which must keep loading) and lzf."""
    path = result.save(tmp_path / "out" / "results.h5", compression=compression)
    back = SimulationResult.load(path)
    for name in (
        "time",
        "object_position",
        "object_quat_wxyz",
        "object_twist",
        "desired_position",
        "desired_quat_wxyz",
        "desired_twist",
        "internal_wrench",
        "constraint_residual",
    ):
        assert np.array_equal(getattr(back, name), getattr(result, name), equal_nan=True), name
    for a, b in zip(result.agents, back.agents):
        for name in ("q", "dq", "tau_cmd", "tau", "wrench"):
            assert np.array_equal(getattr(a, name), getattr(b, name))
        assert a.controller.keys() == b.controller.keys()
        for k in a.controller:
            assert np.array_equal(a.controller[k], b.controller[k])
        for k, v in a.attrs.items():
            x = np.asarray(v)
            assert np.array_equal(x, np.asarray(b.attrs[k]), equal_nan=x.dtype.kind == "f"), k
    assert back.events == result.events and back.status == result.status
    assert back.scenario == result.scenario
    assert back.attrs["wall_time_s"] == result.attrs["wall_time_s"]


def test_layout_is_the_documented_one(result, tmp_path):
    path = result.save(tmp_path / "r.h5")
    with h5py.File(path) as f:
        for ds in (
            "time",
            "object/position",
            "object/quat_wxyz",
            "object/twist",
            "desired/position",
            "desired/quat_wxyz",
            "desired/twist",
            "internal_wrench",
            "constraint_residual",
            "agents/0/q",
            "agents/0/dq",
            "agents/0/tau_cmd",
            "agents/0/tau",
            "agents/0/wrench",
            "agents/1/controller/u",
        ):
            assert ds in f, ds
        T = f["time"].shape[0]
        assert f["object/quat_wxyz"].shape == (T, 4) and f["internal_wrench"].shape == (T, 12)
        for a in ("scenario", "coopmanip_version", "pin_version", "created"):
            assert a in f.attrs
        for a in ("robot", "ee_frame", "base_position", "base_quat_wxyz", "grasp_position", "grasp_quat_wxyz"):
            assert a in f["agents/0"].attrs
        assert f["agents/0"].attrs["robot"] == "planar_widowx"
        # every non-empty array compressed (gzip after the byte shuffle), one column per chunk
        for ds in ("time", "agents/0/q", "internal_wrench", "agents/1/controller/u"):
            d = f[ds]
            assert (d.compression, d.compression_opts, d.shuffle) == ("gzip", 1, True), ds
            assert d.chunks == (T,) + (1,) * (d.ndim - 1), ds


def test_interrupted_save_leaves_no_file(result, tmp_path, monkeypatch):
    target = tmp_path / "r.h5"

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        result.save(target)
    assert list(tmp_path.iterdir()) == []


def test_failed_write_leaves_no_file(result, tmp_path):
    bad = SimulationResult(**{**result.__dict__, "attrs": {"unstorable": object()}})
    with pytest.raises(TypeError):
        bad.save(tmp_path / "r.h5")
    assert list(tmp_path.iterdir()) == []
