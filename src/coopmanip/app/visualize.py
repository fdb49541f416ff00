"""Looking at a scenario or a run: the MuJoCo scene as MJCF (``export-mjcf``), rendered
animations of a results file (``animate``) and its figures redrawn (``plot``).

Both build the scene exactly as the MuJoCo backend does
(:func:`~coopmanip.sim.engines.mujoco_engine_scene`: the same
:func:`~coopmanip.sim.mujoco_scene.build_mujoco` call), with the visual shapes
added (no change to the dynamics, tested).
"""

from __future__ import annotations

import ctypes
import dataclasses
import logging
import os
import shutil
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from ..errors import InputError
from ..io.outputs import (
    BadInput,
    atomic_write,
    claim_file,
    commit_output,
    discard_output,
    inside,
    named_os_error,
    prepare_output,
    safe_name,
)
from ..io.results import SimulationResult
from ..sim.engines import mujoco_engine_scene
from ..sim.mujoco_scene import MujocoScene, set_state
from .build import RunSetup, build_run
from .scenario import Scenario, ScenarioError, parse_scenario

if TYPE_CHECKING:  # imported when called, as export-mjcf needs no renderer
    from ..viz.animate import AnimationOptions

__all__ = ["MjcfExport", "scene_of", "export_mjcf", "animate_result", "plot_result", "write_stl"]

log = logging.getLogger(__name__)

#: Name of the initial-state keyframe in an exported scene.
KEYFRAME = "initial"


def scene_of(setup: RunSetup, visual: bool = True) -> MujocoScene:
    """The MuJoCo backend's scene of a built run; the plant's limits become one-line input errors."""
    try:
        return mujoco_engine_scene(setup.plant, setup.config, visual=visual)
    except ValueError as e:  # Coulomb friction (no MuJoCo counterpart), an unsupported joint or mesh
        raise ScenarioError(f"{setup.scenario.name}: no MuJoCo scene: {e}") from None


@contextmanager
def _full_xml_precision() -> Iterator[None]:
    """MuJoCo's XML writer at 17 significant digits (its default, 6, changes inertias and the time
    step by up to 5e-7 relative). MuJoCo has no public switch: its own tests use the exported
    ``_mjPRIVATE__set_xml_precision`` (``src/xml/xml_numeric_format.h``, per thread); when a MuJoCo
    lacks it, the default precision is kept with a warning."""
    libs = sorted(Path(mujoco.__file__).parent.glob("libmujoco.so*")) + sorted(
        Path(mujoco.__file__).parent.glob("libmujoco*.dylib")
    )
    try:
        lib = ctypes.CDLL(str(libs[0]))
        get, put = lib._mjPRIVATE__get_xml_precision, lib._mjPRIVATE__set_xml_precision
    except (IndexError, OSError, AttributeError):
        log.warning("export-mjcf: MuJoCo's XML precision cannot be raised; numbers keep 6 significant digits")
        yield
        return
    get.restype, put.argtypes = ctypes.c_int, [ctypes.c_int]
    old = get()
    put(17)
    try:
        yield
    finally:
        put(old)


def write_stl(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """A binary STL file (triangles of ``vertices[faces]``, m, float32): MuJoCo reads it, and it
    is the one mesh format both MuJoCo and every mesh tool read (MuJoCo cannot read DAE)."""
    tri = np.asarray(vertices, dtype=np.float32)[np.asarray(faces, dtype=np.int64)]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    rec = np.zeros(len(tri), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec["n"], rec["v"] = n, tri
    with open(path, "wb") as f:
        f.write(b"coopmanip visual mesh".ljust(80, b"\0"))
        f.write(np.uint32(len(tri)).tobytes())
        f.write(rec.tobytes())


@dataclass(frozen=True)
class MjcfExport:
    """What :func:`export_mjcf` wrote: the XML, its mesh folder and the model's sizes."""

    xml: Path
    assets: Path
    meshes: int
    nq: int
    nv: int
    nbody: int
    ngeom: int


def _assets_dir(out: Path) -> Path:
    return out.with_name(f"{out.stem}_assets")


def _mesh_files(meshes) -> list[str]:
    """One STL file name per mesh, from its name made safe (:func:`~coopmanip.io.outputs.safe_name`:
    a URDF's mesh named ``../x`` stays in the mesh folder), unique."""
    names: list[str] = []
    for k, mesh in enumerate(meshes):
        stem = safe_name(mesh.name, f"mesh{k}", max_bytes=200)
        name, n = f"{stem}.stl", 1
        while name in names:
            n += 1
            name = f"{stem}-{n}.stl"
        names.append(name)
    return names


def _write_scene(spec, scene: MujocoScene, work: Path, xml_name: str, assets: str) -> mujoco.MjModel:
    """The scene's meshes as STL into ``work/assets/`` and its XML as ``work/xml_name``
    (``meshdir`` = ``assets``, relative to the XML's folder), loaded back from there and checked
    to be the same model."""
    meshes = list(spec.meshes)
    (work / assets).mkdir(parents=True)
    for mesh, fname in zip(meshes, _mesh_files(meshes)):
        V = np.asarray(mesh.uservert, dtype=float).reshape(-1, 3)
        F = np.asarray(mesh.userface, dtype=np.int64).reshape(-1, 3)
        write_stl(inside(work / assets, fname), V, F)
        mesh.file = fname
        mesh.uservert = np.zeros(0)
        mesh.userface = np.zeros(0, dtype=np.int32)
    spec.meshdir = assets
    spec.modelfiledir = str(work)
    spec.compile()
    with _full_xml_precision():
        (work / xml_name).write_text(spec.to_xml())
    model = mujoco.MjModel.from_xml_path(str(work / xml_name))
    if (model.nq, model.nv, model.nbody) != (scene.model.nq, scene.model.nv, scene.model.nbody):
        raise RuntimeError("export_mjcf: the written XML does not load back as the same model")
    return model


def export_mjcf(scn: Scenario, text: str, out: str | os.PathLike, overwrite: bool = False) -> MjcfExport:
    """Write the MuJoCo backend's scene of ``scn`` to ``out`` (``.xml``), meshes in ``OUT_assets/``.

    The scene is the one :class:`~coopmanip.sim.engines.MujocoEngine` steps, plus its
    visual shapes; keyframe ``"initial"`` holds the scenario's initial state in MuJoCo's
    layout (:func:`~coopmanip.sim.mujoco_scene.set_state`: free joint ``[p_WO; quat
    w,x,y,z]``, arm angles rad). The output rules are ``run``'s (:mod:`coopmanip.io.outputs`):
    ``out`` is claimed and ``OUT_assets/`` staged before any work, an existing one is refused
    unless ``overwrite``, and then only the files coopmanip wrote there before (its manifest)
    are replaced: a file of yours in ``OUT_assets/`` is kept. The XML is loaded back with
    ``mujoco.MjModel.from_xml_path`` and checked before anything is moved in; a failure
    leaves nothing.
    """
    out = Path(out)
    assets = _assets_dir(out)
    with claim_file(out, overwrite=overwrite, suffixes=(".xml",)) as xml:
        staging = prepare_output(assets, overwrite=overwrite, option=f"-o {out}: its mesh folder")
        work = xml.parent / f".{xml.name}.partial-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        try:
            setup = build_run(scn, text, controllers=False)
            scene = scene_of(setup, visual=True)
            spec = scene.spec
            assert spec is not None
            data = scene.create_data()
            set_state(scene, data, setup.q0, setup.v0)
            spec.add_key(name=KEYFRAME, time=0.0, qpos=data.qpos.copy(), qvel=data.qvel.copy())
            model = _write_scene(spec, scene, work, xml.name, assets.name)
            for f in (work / assets.name).iterdir():
                os.replace(f, staging.path / f.name)
            with atomic_write(xml) as tmp:
                os.replace(work / xml.name, tmp)
                commit_output(staging)  # the meshes first: the XML that names them is renamed last
        except OSError as e:  # a write's error names no file: the export's
            discard_output(staging)
            raise (named_os_error(e, assets) if e.filename is None else e) from None
        except BaseException:
            discard_output(staging)
            raise
        finally:
            shutil.rmtree(work, ignore_errors=True)
    n = len(list(spec.meshes))
    log.info("export-mjcf: %s (%d meshes in %s)", out, n, assets)
    return MjcfExport(out, assets, n, model.nq, model.nv, model.nbody, model.ngeom)


def load_results(path: str | os.PathLike) -> SimulationResult:
    """A results file, or a one-line :class:`~coopmanip.io.outputs.BadInput`."""
    path = Path(path)
    if not path.is_file():
        raise BadInput(f"{path}: no such results file; give the path of a results.h5 written by coopmanip run")
    try:
        return SimulationResult.load(path)
    except (OSError, KeyError) as e:
        raise BadInput(
            f"{path}: not a coopmanip results file ({e}); give a results.h5 written by coopmanip run"
        ) from None


def animate_result(
    results: str | os.PathLike,
    out: str | os.PathLike,
    opts: AnimationOptions,
    overwrite: bool = False,
    progress: Callable[[float], None] | None = None,
    stage: Callable[[str], None] | None = None,
) -> tuple[Path, int]:
    """Render ``results`` (a results.h5) into ``out`` (.mp4 or .gif) with ``opts``; returns the
    path and the number of frames written (a held stop included).

    The scene is rebuilt from the scenario text stored in the file (the same
    arms, grasps and object as the run), whatever engine ran it. ``out`` is claimed first
    (:func:`~coopmanip.io.outputs.claim_file`: a folder, a missing or unwritable folder, an
    existing file without ``overwrite`` are refused before anything is rendered). ``stage`` is
    called with one line per stage once the input is accepted (the scene, then rendering and
    encoding); ``progress`` with the fraction of frames rendered.
    """
    from ..viz.animate import frame_times, render_frames, write_animation

    say = stage or (lambda line: None)
    with claim_file(out, overwrite=overwrite, suffixes=(".mp4", ".gif")) as path:
        opts.validate(path.suffix.lower())
        res = load_results(results)
        n = len(frame_times(res, opts))  # (refuses a --t0 / --t1 outside the run before any work)
        scn, setup = _scenario_of(res, results)
        say(f"read {results}: {scn.name}, {res.time[-1]:.3g} s logged; building its MuJoCo scene")
        # Rendering needs the geometry only: joint friction MuJoCo cannot model (Coulomb, stick-slip)
        # is dropped here instead of refusing the result (the logged states are the run's own).
        plant = dataclasses.replace(setup.plant, coulomb=np.zeros_like(setup.plant.coulomb), static_friction=None)
        scene = mujoco_engine_scene(plant, setup.config, visual=True)
        log.info("animate: %d frames of %s", n, results)
        w, h = opts.size
        say(f"rendering {n} frames ({w}x{h}, offscreen MUJOCO_GL={os.environ.get('MUJOCO_GL', '')}) into {out}")
        _, n = write_animation(render_frames(scene, setup.plant, res, opts, progress), path, opts.fps)
    return Path(out), n


def _scenario_of(res: SimulationResult, results: str | os.PathLike) -> tuple[Scenario, RunSetup]:
    """The scenario stored in a results file, built (the same arms, grasps and object as the run)."""
    if not res.scenario:
        raise BadInput(f"{results}: the file holds no scenario text; run the scenario again with coopmanip run")
    scn = parse_scenario(res.scenario, f"{results} (scenario)")
    setup = build_run(scn, res.scenario, controllers=False)
    if len(res.agents) != setup.plant.n_agents:
        raise BadInput(f"{results}: {len(res.agents)} agents logged but the scenario has {setup.plant.n_agents}")
    return scn, setup


def plot_result(res: SimulationResult, outdir: str | os.PathLike, results: str | os.PathLike = "results") -> list[Path]:
    """Redraw a run's own figure set from its results file into ``outdir``: the figures ``coopmanip
    run`` drew (the scenario's ``outputs.figures`` family, named ``<scenario>_<figure>``, the true
    parameters of adaptive runs), from the scenario stored in the file. A file without a scenario
    text (or one that no longer builds) gets the generic set, named ``result_<figure>``, with a
    warning in the log. Returns the paths written."""
    from ..viz import generic_figures, scenario_figures

    try:
        scn, setup = _scenario_of(res, results)
    except InputError as e:
        log.warning("%s: drawing the generic figures (%s)", results, e.problems[0])
        return generic_figures(res, outdir, "result")
    return scenario_figures(
        res,
        outdir,
        name=scn.name,
        family=scn.outputs.figures,
        controller=scn.controller.kind,
        true_params=setup.true_params,
    )
