"""Cross-engine comparison: one scenario on the exact Pinocchio plant and in MuJoCo (``coopmanip compare``).

Both runs use the same controllers, sensors, disturbances and logging
(:mod:`coopmanip.sim.engines`); only the physics differs: rigid welds with
projection against MuJoCo's soft welds (and its once-per-step forcing). Over
the rows both runs logged (the same time grid):

* object position difference ``|p_pin - p_mj|`` (m) and orientation difference,
  the angle of ``R_pin^T R_mj`` (rad): RMS and maximum;
* grasp wrench differences per agent, force (N) and moment (N m) at the grasp
  point: RMS and maximum over agents and rows;
* the MuJoCo welds' opening, its logged constraint residual (m or rad), against
  its ``drift_tolerance``;
* every numeric metric of both runs and their difference.

Continuous-time control is refused (MuJoCo cannot evaluate the controllers
inside its steps): compare a scenario's sampled variant (e.g.
``paper-sim-ppc-1khz``).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..conventions import quat_xyzw_from_wxyz
from ..errors import InputError
from ..io.outputs import commit_output, discard_output, prepare_output
from ..io.results import SimulationResult
from .run import RunOutcome, run, with_duration
from .scenario import Scenario, load_scenario, scenario_folder

__all__ = ["EngineComparison", "compare_results", "compare_engines", "ENGINES_COMPARED"]

log = logging.getLogger(__name__)

#: The two engines, in the order of every table.
ENGINES_COMPARED = ("pinocchio", "mujoco")


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def _max(x: np.ndarray) -> float:
    return float(np.max(x)) if x.size else float("nan")


@dataclass(frozen=True)
class EngineComparison:
    """The differences between the two engines' runs (module docstring; m, rad, N, N m, s).

    ``time`` (s) are the compared rows; ``position_diff`` (m), ``orientation_diff`` (rad),
    ``force_diff`` (N) and ``moment_diff`` (N m, both (T, N): per agent) and
    ``weld_opening`` (m or rad, MuJoCo's residual) are along them; ``metrics`` maps each
    numeric metric to ``{"pinocchio", "mujoco", "difference"}``.
    """

    scenario: str
    status: dict[str, str]
    time: np.ndarray
    position_diff: np.ndarray
    orientation_diff: np.ndarray
    force_diff: np.ndarray
    moment_diff: np.ndarray
    weld_opening: np.ndarray
    drift_tolerance: float
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)

    def summary(self) -> dict[str, float]:
        """RMS and maxima of the differences, the weld opening and its tolerance."""
        return {
            "compared_s": float(self.time[-1] - self.time[0]) if self.time.size else 0.0,
            "rows": int(self.time.size),
            "position_rms_m": _rms(self.position_diff),
            "position_max_m": _max(self.position_diff),
            "orientation_rms_rad": _rms(self.orientation_diff),
            "orientation_max_rad": _max(self.orientation_diff),
            "grasp_force_rms_N": _rms(self.force_diff),
            "grasp_force_max_N": _max(self.force_diff),
            "grasp_moment_rms_Nm": _rms(self.moment_diff),
            "grasp_moment_max_Nm": _max(self.moment_diff),
            "weld_opening_max": _max(self.weld_opening),
            "mujoco_drift_tolerance": self.drift_tolerance,
        }

    def to_dict(self) -> dict:
        """JSON-ready: the scenario, both statuses, the summary and the metrics' differences."""
        return {"scenario": self.scenario, "status": self.status, **self.summary(), "metrics": self.metrics}

    def table(self) -> list[tuple[str, str]]:
        """``(quantity, value)`` rows for the CLI and reports."""
        s = self.summary()
        return [
            ("status (Pinocchio / MuJoCo)", f"{self.status['pinocchio']} / {self.status['mujoco']}"),
            ("compared", f"{s['compared_s']:.4g} s, {s['rows']} rows"),
            ("object position rms / max", f"{s['position_rms_m']:.3g} / {s['position_max_m']:.3g} m"),
            ("object orientation rms / max", f"{s['orientation_rms_rad']:.3g} / {s['orientation_max_rad']:.3g} rad"),
            ("grasp force rms / max", f"{s['grasp_force_rms_N']:.3g} / {s['grasp_force_max_N']:.3g} N"),
            ("grasp moment rms / max", f"{s['grasp_moment_rms_Nm']:.3g} / {s['grasp_moment_max_Nm']:.3g} N m"),
            (
                "MuJoCo weld opening max",
                f"{s['weld_opening_max']:.3g} (m or rad; drift_tolerance {self.drift_tolerance:g})",
            ),
        ]


def _common_rows(a: SimulationResult, b: SimulationResult) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the rows both results logged at the same time (to 1e-9 s)."""
    ta, tb = np.round(a.time, 9), np.round(b.time, 9)
    common, ia, ib = np.intersect1d(ta, tb, return_indices=True)
    return ia, ib


def compare_results(
    pin_result: SimulationResult, mj_result: SimulationResult, metrics: dict | None = None, scenario: str = ""
) -> EngineComparison:
    """The :class:`EngineComparison` of two runs of one scenario (``metrics``: both runs'
    ``metrics.json`` by engine name, for the metric differences)."""
    ia, ib = _common_rows(pin_result, mj_result)
    if ia.size == 0:
        raise ValueError("compare_results: the two runs share no logged time")
    a, b = pin_result, mj_result
    pos = np.linalg.norm(a.object_position[ia] - b.object_position[ib], axis=1)
    # SciPy's magnitude is 2 atan2(|v|, |w|) of the relative quaternion: exact near zero, unlike arccos.
    Ra = Rotation.from_quat(quat_xyzw_from_wxyz(a.object_quat_wxyz[ia]))
    Rb = Rotation.from_quat(quat_xyzw_from_wxyz(b.object_quat_wxyz[ib]))
    ang = (Ra.inv() * Rb).magnitude()
    force = np.stack(
        [np.linalg.norm(x.wrench[ia, :3] - y.wrench[ib, :3], axis=1) for x, y in zip(a.agents, b.agents)], 1
    )
    moment = np.stack(
        [np.linalg.norm(x.wrench[ia, 3:] - y.wrench[ib, 3:], axis=1) for x, y in zip(a.agents, b.agents)], 1
    )
    diffs: dict[str, dict[str, float]] = {}
    if metrics is not None:
        mp, mm = metrics.get("pinocchio", {}), metrics.get("mujoco", {})
        for k, v in mp.items():
            w = mm.get(k)
            if isinstance(v, (int, float)) and isinstance(w, (int, float)) and not isinstance(v, bool):
                diffs[k] = {"pinocchio": float(v), "mujoco": float(w), "difference": float(w) - float(v)}
    return EngineComparison(
        scenario=scenario,
        status={"pinocchio": a.status, "mujoco": b.status},
        time=np.asarray(a.time[ia], dtype=float),
        position_diff=pos,
        orientation_diff=ang,
        force_diff=force,
        moment_diff=moment,
        weld_opening=np.asarray(b.constraint_residual[ib], dtype=float),
        drift_tolerance=float(b.attrs.get("drift_tolerance", float("nan"))),
        metrics=diffs,
    )


def _on(scn: Scenario, backend: str) -> Scenario:
    upd: dict = {"backend": backend}
    if backend == "mujoco":
        upd |= {"implementation": "python", "scheme": "rk4"}  # MuJoCo's RK4, Python loop
    return scn.model_copy(update={"simulation": scn.simulation.model_copy(update=upd)})


def compare_engines(
    scenario: Scenario | str,
    out: str | Path,
    *,
    text: str = "",
    duration: float | None = None,
    figures: bool = True,
    overwrite: bool = False,
    folder: str | Path | None = None,
) -> EngineComparison:
    """Run ``scenario`` on both engines into ``out`` and compare them.

    ``out`` receives ``pinocchio/`` and ``mujoco/`` (each ``results.h5`` and
    ``metrics.json``), ``comparison.json`` and ``figures/compare_engines.png``,
    all at once (staged), or nothing on an error. The Pinocchio run keeps the
    scenario's implementation and scheme; the MuJoCo run uses the Python loop
    and MuJoCo's RK4. Refuses continuous-time control and what MuJoCo does not
    model (Coulomb or static joint friction) with one line (:class:`InputError`).
    """
    if isinstance(scenario, str):
        folder = scenario_folder(scenario) if folder is None else folder
        scenario, text = load_scenario(scenario)
    scn = with_duration(scenario, duration)
    if scn.simulation.control != "sampled":
        raise InputError(
            f'compare: {scn.name} sets simulation.control = "{scn.simulation.control}", which MuJoCo cannot run; '
            'compare a sampled variant (e.g. paper-sim-ppc-1khz) or set control = "sampled"'
        )
    staging = prepare_output(out, overwrite=overwrite)
    try:
        outcomes: dict[str, RunOutcome] = {}
        for engine in ENGINES_COMPARED:
            log.info("compare: %s on %s", scn.name, engine)
            outcomes[engine] = run(
                _on(scn, engine),
                staging.path / engine,
                text=text,
                figures=False,
                keep_result=True,
                check=engine == ENGINES_COMPARED[0],  # one set-up: checked once
                folder=folder,
            )
        results = {e: o.result for e, o in outcomes.items()}
        assert all(r is not None for r in results.values())  # keep_result
        cmp = compare_results(
            results["pinocchio"],  # type: ignore[arg-type]
            results["mujoco"],  # type: ignore[arg-type]
            {e: o.metrics for e, o in outcomes.items()},
            scn.name,
        )
        (staging.path / "comparison.json").write_text(json.dumps(cmp.to_dict(), indent=2) + "\n")
        if figures:
            from ..viz.compare import compare_figure

            compare_figure(cmp, staging.path / "figures")
        commit_output(staging)
    except BaseException:
        discard_output(staging)
        raise
    return cmp
