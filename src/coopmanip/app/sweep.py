"""Parameter sweeps on Dask (``coopmanip sweep``): one scenario, many variants, one table.

A sweep file (TOML, validated like a scenario) names a base scenario and the
parameters to vary, each by its dotted path in the scenario file (list entries
by index, e.g. ``arms.0.truth.link_mass_scale``)::

    name = "payload"
    scenario = "paper-sim-adaptive"   # built-in name or TOML path (relative to the sweep file)
    duration = 5.0                    # optional: override the simulated duration (s)
    mode = "grid"                     # "grid": every combination; "random": `samples` seeded draws
    seed = 1
    samples = 20
    [[parameters]]
    path = "object.mass"
    values = [1.0, 2.0, 3.0]          # grid values, or a random choice among them
    [[parameters]]
    path = "simulation.sensor.noise_q_std"
    uniform = [0.0, 1e-4]             # random mode: uniform in [lo, hi]
    [summary]                         # optional: the summary page's thresholds (SummarySpec)
    steady_position_error_m = 0.005

Each run is built from the base scenario's TOML with the values set, validated
as any scenario (a value it refuses makes that run an ``error`` row, not the
sweep's end), run without figures, and reduced to one row: its index ``run``,
the parameter values, ``status`` (``completed``, ``stopped``, ``diverged`` or
``error``), ``error`` (the reason, or empty), ``wall_s`` and the scalar metrics
of :func:`~coopmanip.app.metrics.compute_metrics`.

Rows are written as they complete, each as its own Parquet file
``DIR/runs.parquet/run-NNNNN.parquet`` (written to a temporary name, then
renamed: a killed sweep leaves only whole rows). ``DIR/runs.parquet`` is one
Parquet dataset (``pandas.read_parquet`` reads it whole). Running the same
sweep into the same folder again skips the runs it holds, so an interrupted
sweep resumes without redoing or duplicating any. The same file and seed give
the same table (up to ``wall_s``).

Execution: a Dask ``distributed`` local cluster of ``workers`` processes by
default, or an existing scheduler at ``scheduler`` (``tcp://host:8786``; start
one with ``dask scheduler`` and workers with ``dask worker tcp://host:8786`` on
each machine that has coopmanip installed).
"""

from __future__ import annotations

import itertools
import json
import logging
import os
import time
import tomllib
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from ..errors import InputError
from .specs import _Spec

__all__ = [
    "SweepSpec",
    "ParameterSpec",
    "SummarySpec",
    "SweepRun",
    "dask_client",
    "plan_runs",
    "run_one",
    "sweep",
    "load_sweep",
    "read_runs",
    "write_row",
]

log = logging.getLogger(__name__)

#: The folder of row files in a sweep's output folder (a Parquet dataset).
RUNS = "runs.parquet"


class ParameterSpec(_Spec):
    """One varied parameter: its dotted ``path`` in the scenario file and its ``values``
    (grid; a random choice among them in random mode) or ``uniform = [lo, hi]`` (random mode)."""

    path: str = Field(min_length=1)
    values: list[Any] | None = None
    uniform: tuple[float, float] | None = None

    @model_validator(mode="after")
    def _one_kind(self):
        if (self.values is None) == (self.uniform is None):
            raise ValueError(f"parameter {self.path!r}: give exactly one of values = [...] or uniform = [lo, hi]")
        if self.values is not None and not self.values:
            raise ValueError(f"parameter {self.path!r}: values is empty")
        if self.uniform is not None and not self.uniform[0] <= self.uniform[1]:
            raise ValueError(f"parameter {self.path!r}: uniform = [lo, hi] needs lo <= hi")
        return self


#: The metrics a summary page shows when ``[summary] metrics`` is not given (those the table has).
DEFAULT_SUMMARY_METRICS = (
    "steady_position_error_m",
    "steady_orientation_error_rad",
    "max_position_error_m",
    "torque_ratio_max",
    "funnel_ratio_max",
    "velocity_funnel_ratio_max",
    "saturated_fraction",
    "sim_time_s",
)


class SummarySpec(_Spec):
    """The ``[summary]`` table: the thresholds of the summary page's success criteria
    (docs/sweeps.md) and the metrics it plots.

    A run keeps a steady error under threshold when both its steady errors are at most
    ``steady_position_error_m`` [m] and ``steady_orientation_error_rad`` [rad]; its torques
    are within limits when ``torque_ratio_max`` (max ``|tau_cmd| / limit``) is at most
    ``torque_ratio``. ``confidence``: of the rates' Wilson intervals (0 < c < 1).
    ``metrics``: metric columns for the distributions and sensitivity plots (None: the
    default set, :data:`DEFAULT_SUMMARY_METRICS`, those the table has).
    """

    steady_position_error_m: float = Field(default=0.005, ge=0)
    steady_orientation_error_rad: float = Field(default=0.05, ge=0)
    torque_ratio: float = Field(default=1.0, gt=0)
    confidence: float = Field(default=0.95, gt=0, lt=1)
    metrics: list[str] | None = None

    @field_validator("metrics")
    @classmethod
    def _known_metrics(cls, v: list[str] | None) -> list[str] | None:
        from .metrics import SCALAR_METRICS

        if v is None:
            return v
        bad = [m for m in v if m not in SCALAR_METRICS]
        if bad:
            raise ValueError(f"unknown metric {', '.join(map(repr, bad))}; use some of {', '.join(SCALAR_METRICS)}")
        if not v:
            raise ValueError("empty; name at least one metric, or leave metrics out for the default set")
        return list(dict.fromkeys(v))


class SweepSpec(_Spec):
    """A sweep file (module docstring)."""

    name: str = Field(min_length=1)
    scenario: str = Field(min_length=1)
    duration: float | None = Field(default=None, gt=0)
    mode: Literal["grid", "random"] = "grid"
    seed: int = 0
    samples: int = Field(default=10, ge=1)
    parameters: list[ParameterSpec] = Field(min_length=1)
    summary: SummarySpec = SummarySpec()

    @model_validator(mode="after")
    def _grid_values(self):
        if self.mode == "grid":
            bad = [p.path for p in self.parameters if p.values is None]
            if bad:
                raise ValueError(f'mode = "grid" needs values = [...] for {", ".join(bad)}; or use mode = "random"')
        return self


@dataclass(frozen=True)
class SweepRun:
    """One planned run: its index and the parameter values (path -> value)."""

    run: int
    values: dict[str, Any]


def plan_runs(spec: SweepSpec) -> list[SweepRun]:
    """Every run of the sweep, in order: the grid's combinations (the first parameter slowest),
    or ``samples`` draws from ``numpy.random.default_rng(seed)``, parameters in file order."""
    paths = [p.path for p in spec.parameters]
    if spec.mode == "grid":
        combos = itertools.product(*[p.values or [] for p in spec.parameters])
        return [SweepRun(k, dict(zip(paths, c))) for k, c in enumerate(combos)]
    rng = np.random.default_rng(spec.seed)
    runs = []
    for k in range(spec.samples):
        vals: dict[str, Any] = {}
        for p in spec.parameters:
            if p.uniform is not None:
                vals[p.path] = float(rng.uniform(*p.uniform))
            else:
                assert p.values is not None
                vals[p.path] = p.values[int(rng.integers(len(p.values)))]
        runs.append(SweepRun(k, vals))
    return runs


def _set(data: dict, path: str, value: Any) -> None:
    """Set ``data[path]`` for a dotted path (integer segments index lists), creating tables."""
    keys = path.split(".")
    node: Any = data
    for i, key in enumerate(keys):
        last = i == len(keys) - 1
        if isinstance(node, list):
            if not key.isdigit() or int(key) >= len(node):
                raise InputError(f"{path}: {key!r} is not an index of a list of {len(node)}")
            if last:
                node[int(key)] = value
            else:
                node = node[int(key)]
            continue
        if last:
            node[key] = value
        else:
            node = node.setdefault(key, {})
            if not isinstance(node, (dict, list)):
                raise InputError(f"{path}: {key!r} is a value, not a table")


def variant_text(base_text: str, values: dict[str, Any], duration: float | None) -> str:
    """The base scenario's TOML with ``values`` set, as JSON text (what parse_scenario validates)."""
    data = tomllib.loads(base_text)
    for path, v in values.items():
        _set(data, path, v)
    if duration is not None:
        _set(data, "simulation.duration", float(duration))
    return json.dumps(data)


def run_one(
    base_text: str,
    run: SweepRun,
    duration: float | None,
    keep: str | None = None,
    margin: bool = False,
    law_folder: str | None = None,
) -> dict:
    """One run of the sweep, reduced to its row (never raises for a bad variant or a failed run).

    ``margin``: also the PPC's sampled-data estimate along the desired trajectory
    (:func:`~coopmanip.app.sampled_data.sampled_data_estimate`, as ``coopmanip check``):
    ``sampled_margin_max`` (the largest ``T lambda_max(M~^-1 K)``, unstable from 2) and
    ``sampled_min_rate_hz``; None for other controllers. ``law_folder``: the base scenario's (where a
    user's law is looked up first)."""
    from pydantic import ValidationError

    from ..sim.runner import simulate
    from .build import build_run
    from .metrics import compute_metrics
    from .scenario import Scenario, validation_problems

    row: dict[str, Any] = {"run": run.run, **{f"param:{k}": v for k, v in run.values.items()}}
    t0 = time.perf_counter()
    try:
        scn = Scenario.model_validate_json(variant_text(base_text, run.values, duration), strict=True)
        rs = build_run(scn, base_text, law_folder)
        if margin:
            from .sampled_data import sampled_data_estimate

            try:
                est = sampled_data_estimate(rs)  # before the run: it initializes the controllers
            except ValueError as e:  # IK failed along the trajectory: the run itself may still go
                log.warning("run %d: no sampled-data estimate (%s)", run.run, e)
                est = None
            row["sampled_margin_max"] = est.max_margin if est is not None else None
            row["sampled_min_rate_hz"] = est.min_control_rate if est is not None else None
        res = simulate(
            rs.plant, rs.controllers, rs.q0, rs.v0, rs.config, rs.disturbances, rs.trajectory, rs.distribution
        )
        if keep is not None:
            res.save(Path(keep) / f"run-{run.run:05d}.h5")
        m = compute_metrics(res, scn.name, scn.controller.kind)
        row |= {"status": res.status, "error": ""}
        row |= {k: v for k, v in m.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
    except ValidationError as e:  # a value the scenario schema refuses
        row |= {"status": "error", "error": f"invalid scenario: {validation_problems(e)[0]}"}
    except Exception as e:  # a failing build or run is a row, not the sweep's end
        row |= {"status": "error", "error": f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"}
    row["wall_s"] = time.perf_counter() - t0
    return row


def write_row(folder: Path, row: dict) -> Path:
    """``folder/run-NNNNN.parquet``, written to a temporary name and renamed (whole or absent)."""
    import pandas as pd

    path = folder / f"run-{int(row['run']):05d}.parquet"
    tmp = folder / f".{path.name}.{os.getpid()}.tmp"
    pd.DataFrame([row]).to_parquet(tmp, index=False)
    os.replace(tmp, path)
    return path


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_rows(folder: Path) -> list[Path]:
    """Remove the temporary row files of killed writers (``.run-NNNNN.parquet.PID.tmp``)."""
    gone = []
    for p in folder.glob(".run-*.tmp"):
        pid = p.name.split(".")[-2]
        if pid.isdigit() and not _alive(int(pid)):
            p.unlink(missing_ok=True)
            gone.append(p)
    return gone


def done_runs(out: str | os.PathLike) -> set[int]:
    """The run indices ``out/runs.parquet`` already holds."""
    folder = Path(out) / RUNS
    if not folder.is_dir():
        return set()
    return {int(p.stem.split("-")[1]) for p in folder.glob("run-*.parquet")}


def read_runs(out: str | os.PathLike):
    """The sweep's table (a ``pandas.DataFrame``), rows by run index."""
    import pandas as pd

    files = sorted((Path(out) / RUNS).glob("run-*.parquet"))
    if not files:
        return pd.DataFrame()
    return pd.concat([pd.read_parquet(f) for f in files], ignore_index=True).sort_values("run", ignore_index=True)


def load_sweep(path: str | os.PathLike) -> tuple[SweepSpec, str]:
    """``(spec, base scenario text)`` of a sweep file; InputError naming the field on bad input."""
    from pydantic import ValidationError

    from .scenario import load_scenario, validation_problems

    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except OSError as e:
        raise InputError(f"sweep file {path}: {e.strerror}; give an existing TOML file") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"sweep file {path}: malformed TOML ({e})") from None
    try:
        spec = SweepSpec.model_validate_json(json.dumps(data), strict=True)
    except ValidationError as e:
        raise InputError(f"sweep file {path}: {validation_problems(e)[0]}") from None
    _, text = load_scenario(base_scenario(spec, p))
    return spec, text


def base_scenario(spec: SweepSpec, path: str | os.PathLike) -> str:
    """The sweep's base scenario: a built-in name, or its file relative to the sweep file ``path``."""
    base = spec.scenario
    if base.endswith(".toml") and not Path(base).is_absolute():
        base = str(Path(path).parent / base)
    return base


def sweep(
    spec: SweepSpec,
    base_text: str,
    out: str | os.PathLike,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    keep_results: bool = False,
    progress: Callable[[int, int], None] | None = None,
    law_folder: str | None = None,
) -> list[dict]:
    """Run every planned run not yet in ``out`` on Dask; returns the rows written now.
    ``law_folder``: the base scenario's (where a user's law is looked up first; the workers read it).

    ``progress(done, total)`` after each row. A run's own failure is its row; an
    interrupt (Ctrl-C) ends the sweep with every finished row kept.
    """
    from distributed import as_completed

    out = Path(out)
    folder = out / RUNS
    folder.mkdir(parents=True, exist_ok=True)
    for p in remove_stale_rows(folder):
        log.info("removed %s, a row a killed sweep was writing", p)
    (out / "sweep.json").write_text(json.dumps(spec.model_dump(mode="json"), indent=2) + "\n")
    keep = str(out / "results") if keep_results else None
    if keep is not None:
        Path(keep).mkdir(exist_ok=True)
    runs = plan_runs(spec)
    have = done_runs(out)
    todo: Sequence[SweepRun] = [r for r in runs if r.run not in have]
    log.info("sweep %s: %d runs, %d done before, %d to run", spec.name, len(runs), len(have), len(todo))
    written: list[dict] = []
    if not todo:
        return written
    with dask_client(workers, scheduler) as client:
        futures = [
            client.submit(run_one, base_text, r, spec.duration, keep, False, law_folder, pure=False) for r in todo
        ]
        for fut in as_completed(futures):
            row = fut.result()
            write_row(folder, row)
            written.append(row)
            if progress is not None:
                progress(len(have) + len(written), len(runs))
    return written


def _local_cluster(workers: int):
    """A LocalCluster of single-threaded worker processes that ignore SIGINT.

    A terminal's Ctrl-C reaches the whole process group: the workers would each print a
    KeyboardInterrupt traceback while this process ends the sweep and keeps its rows. Their
    processes inherit an ignored SIGINT (Python installs its handler only over the default
    one), so SIGINT is ignored while they start (a Ctrl-C in those ~2 s is lost). Any free
    dashboard port: two sweeps at once must not fight over 8787.
    """
    import signal
    import threading

    from distributed import LocalCluster

    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0")
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)


@contextmanager
def dask_client(workers: int = 2, scheduler: str | None = None, client: Any = None) -> Iterator[Any]:
    """A Dask ``distributed.Client``: ``client`` itself when given (left open), else one on the
    scheduler at ``scheduler``, or on a local cluster of ``workers`` single-threaded processes
    (closed on exit)."""
    from distributed import Client

    if client is not None:
        yield client
        return

    cluster = None if scheduler else _local_cluster(workers)
    client = Client(scheduler or cluster)
    log.info("Dask dashboard: %s", client.dashboard_link)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
