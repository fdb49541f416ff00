"""``coopmanip export-mjcf`` and ``coopmanip animate``: the files they write and their bad input."""

from __future__ import annotations

import shutil

import imageio.v3 as iio
import mujoco
import numpy as np
import pytest
from PIL import Image

from coopmanip.app.build import build_run
from coopmanip.app.run import run
from coopmanip.app.scenario import load_scenario
from coopmanip.cli import main
from coopmanip.io.results import Event, SimulationResult
from coopmanip.sim.engines import MujocoEngine
from coopmanip.sim.mujoco_scene import set_state


def run_cli(capsys, *args):
    code = main(list(args))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _full_M(model, data) -> np.ndarray:
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    return M


# --- export-mjcf ----------------------------------------------------------------------


@pytest.mark.parametrize("name", ["paper-exp-adaptive", "paper-sim-adaptive"])
def test_exported_scene_is_the_backends_scene(name, tmp_path, capsys):
    out = tmp_path / "made" / "scene.xml"
    out.parent.mkdir()
    code, stdout, err = run_cli(capsys, "export-mjcf", name, "-o", str(out))
    assert code == 0, err
    assert "scene.xml" in stdout
    # moved elsewhere (the XML and its mesh folder together): it loads with no path back
    moved = tmp_path / "elsewhere"
    shutil.move(out.parent, moved)
    m = mujoco.MjModel.from_xml_path(str(moved / "scene.xml"))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "initial"))
    mujoco.mj_forward(m, d)

    scn, text = load_scenario(name)
    setup = build_run(scn, text)
    engine = MujocoEngine(setup.plant, setup.plant.create_data(), setup.config)
    sc = engine.scene
    d0 = sc.create_data()
    set_state(sc, d0, setup.q0, setup.v0)
    mujoco.mj_forward(sc.model, d0)
    assert (m.nq, m.nv, m.nbody, m.neq) == (sc.model.nq, sc.model.nv, sc.model.nbody, sc.model.neq)
    np.testing.assert_allclose(d.qpos, d0.qpos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(_full_M(m, d), _full_M(sc.model, d0), rtol=0, atol=1e-12)
    assert m.opt.timestep == sc.model.opt.timestep
    assert m.ngeom > sc.model.ngeom == 0  # the visuals
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
    if name == "paper-sim-adaptive":
        assert m.nmesh == 7 and len(list((moved / "scene_assets").glob("*.stl"))) == 7


def test_export_bad_input_is_one_line_exit_2_nothing_written(tmp_path, capsys):
    code, _, err = run_cli(capsys, "export-mjcf", "paper-exp-adaptive", "-o", str(tmp_path / "scene.txt"))
    assert code == 2 and err.count("\n") == 1 and ".xml" in err and "Traceback" not in err
    code, _, err = run_cli(capsys, "export-mjcf", "paper-sim-nothing", "-o", str(tmp_path / "s.xml"))
    assert code == 2 and err.count("\n") == 1
    # Coulomb joint friction has no MuJoCo counterpart: refused by name
    code, _, err = run_cli(capsys, "export-mjcf", "authors-exp-ppc", "-o", str(tmp_path / "s.xml"))
    assert code == 2 and err.count("\n") == 1 and "friction" in err, err
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "s.xml").write_text("mine")
    code, _, err = run_cli(capsys, "export-mjcf", "paper-exp-adaptive", "-o", str(tmp_path / "s.xml"))
    assert code == 2 and "--overwrite" in err
    assert (tmp_path / "s.xml").read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["s.xml"]


# --- animate --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """0.2 s of the planar experiment (fast), results.h5 only."""
    out = tmp_path_factory.mktemp("anim") / "run"
    scn, text = load_scenario("paper-exp-adaptive")
    run(scn, out, text=text, duration=0.2, figures=False)
    return out / "results.h5"


def _foreground(frame: np.ndarray) -> float:
    """Fraction of pixels (below the text lines) unlike the background: the sky is a vertical
    gradient, so each row's leftmost pixel is that row's background."""
    f = frame[frame.shape[0] // 8 :].astype(int)
    return float(np.mean(np.abs(f - f[:, :1]).sum(axis=2) > 40))


@pytest.mark.parametrize("fmt", ["mp4", "gif"])
def test_animation_shows_the_arms_moving(fmt, short_run, tmp_path, capsys):
    out = tmp_path / f"run.{fmt}"
    code, stdout, err = run_cli(
        capsys, "animate", str(short_run), "-o", str(out), "--size", "160x120", "--fps", "50", "--speed", "0.5"
    )
    assert code == 0, err
    frames = iio.imread(out)
    # 0.2 s shown at half speed, 50 frames per s of video: 0.2 / (0.5 / 50) + 1 = 21 frames
    assert frames.shape == (21, 120, 160, 3), frames.shape
    assert f"{len(frames)} frames" in stdout
    # off a terminal: one line per stage, then one per tenth of the frames rendered (no silence)
    stages = [l.split(" ", 2)[1] for l in err.splitlines() if l.startswith("animate: ")]
    assert stages == ["read", "rendering"], err
    assert "rendering 21 frames (160x120" in err
    tenths = [int(l.split(": ")[1].split(" %")[0]) for l in err.splitlines() if l.startswith(f"{out.name}: ")]
    assert tenths == list(range(10, 101, 10)), err
    for fr in (frames[0], frames[-1]):
        assert fr.std() > 10  # not blank
        assert 0.02 < _foreground(fr) < 0.6  # arms and object stand out from the sky
    # the arms move (the adaptive controller corrects the initial error)
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).max() > 60


def test_animate_bad_input_is_one_line_exit_2(short_run, tmp_path, capsys):
    cases = [
        (["-o", str(tmp_path / "a.mp4"), "--size", "161x120"], "even"),
        (["-o", str(tmp_path / "a.gif"), "--t0", "0.3", "--t1", "0.1"], "--t0"),
        (["-o", str(tmp_path / "a.avi")], ".mp4 or .gif"),
        (["-o", str(tmp_path / "a.gif"), "--fps", "0"], "--fps"),
    ]
    for extra, needle in cases:
        code, _, err = run_cli(capsys, "animate", str(short_run), *extra)
        assert code == 2 and err.count("\n") == 1 and needle in err and "Traceback" not in err, (extra, err)
    code, _, err = run_cli(capsys, "animate", str(tmp_path / "none.h5"), "-o", str(tmp_path / "a.gif"))
    assert code == 2 and "results" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("verb", ["export-mjcf", "animate"])
def test_help_has_an_example(verb, capsys):
    with pytest.raises(SystemExit) as e:
        main([verb, "--help"])
    assert e.value.code == 0
    example = capsys.readouterr().out.split("example:\n", 1)[1].splitlines()[0]
    assert example.strip().startswith(f"coopmanip {verb}")


def test_failure_is_highlighted(base_text, write, tmp_path, capsys):
    """An agent that goes limp turns orange from its failure time on."""
    text = base_text.replace(
        "duration = 0.05", 'duration = 0.06\nfailures = [{ agent = 1, time = 0.03, mode = "limp" }]'
    )
    out = tmp_path / "run"
    scn, t = load_scenario(str(write(text)))
    run(scn, out, text=t, duration=0.06, figures=False)
    gif = tmp_path / "f.gif"
    code, _, err = run_cli(
        capsys, "animate", str(out / "results.h5"), "-o", str(gif), "--size", "160x120", "--fps", "100"
    )
    assert code == 0, err
    frames = iio.imread(gif).astype(int)

    def orange(fr):  # FAILED_RGBA (1, 0.55, 0) under the light: red high, green middle, blue low
        r, g, b = fr[..., 0], fr[..., 1], fr[..., 2]
        return int(np.sum((r > 150) & (g > 60) & (g < 170) & (b < 60)))

    assert orange(frames[0]) == 0 and orange(frames[-1]) > 50


def test_stop_is_highlighted_and_held(short_run, tmp_path, capsys):
    """A stop (here written into a copy of the short run) shows from its time on: red border, and the
    last frame held for a second of video."""
    res = SimulationResult.load(short_run)
    res.events = [Event(0.1, "controller_stop", "agent 0: e_s[x] left its funnel", 0, 1.2, "e_s[x]")]
    res.status = "stopped"
    path = res.save(tmp_path / "stopped.h5")
    gif = tmp_path / "s.gif"
    code, _, err = run_cli(capsys, "animate", str(path), "-o", str(gif), "--size", "160x120", "--fps", "20")
    assert code == 0, err
    frames = iio.imread(gif).astype(int)
    # 0 to 0.2 s every 0.05 s, then 1 s held (Pillow merges the repeated frames into the last one)
    assert len(frames) == 5
    with Image.open(gif) as im:
        im.seek(4)
        assert im.info["duration"] == pytest.approx(1050, abs=20)

    def border_red(fr):
        edge = np.concatenate((fr[0], fr[-1], fr[:, 0], fr[:, -1]))
        return float(np.mean((edge[:, 0] > 180) & (edge[:, 1] < 80) & (edge[:, 2] < 80)))

    assert border_red(frames[0]) < 0.05 and border_red(frames[1]) < 0.05  # t = 0, 0.05 s
    assert border_red(frames[2]) > 0.9 and border_red(frames[-1]) > 0.9  # t = 0.1 s on


def test_import_defaults_mujoco_gl_to_egl_on_linux():
    """Without MUJOCO_GL, `import coopmanip` chooses EGL before any coopmanip module imports mujoco."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    code = "import os, coopmanip, mujoco; print(os.environ.get('MUJOCO_GL'), mujoco.GLContext.__module__)"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    if sys.platform.startswith("linux"):
        assert out.split() == ["egl", "mujoco.egl"], out


def test_animate_a_run_with_friction_mujoco_cannot_model(base_text, write, tmp_path, capsys):
    """Coulomb joint friction has no MuJoCo scene (export refuses it), but its run still renders."""
    text = base_text.replace(
        "grasp = { position = [-0.0675, 0.0, 0.0] }",
        "grasp = { position = [-0.0675, 0.0, 0.0] }\ntruth = { coulomb_friction = 0.02 }",
    )
    path = write(text)
    code, _, err = run_cli(capsys, "export-mjcf", str(path), "-o", str(tmp_path / "s.xml"))
    assert code == 2 and "friction" in err
    scn, t = load_scenario(str(path))
    run(scn, tmp_path / "run", text=t, duration=0.03, figures=False)
    code, _, err = run_cli(capsys, "animate", str(tmp_path / "run" / "results.h5"), "-o", str(tmp_path / "f.gif"))
    assert code == 0, err
    assert len(iio.imread(tmp_path / "f.gif")) >= 1
