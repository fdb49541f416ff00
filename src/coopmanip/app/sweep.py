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
``DIR/runs.parquet/run-NNNNN-KEY.parquet`` (written to a temporary name, then
renamed: a killed sweep leaves only whole rows). ``DIR/runs.parquet`` is one
Parquet dataset (``pandas.read_parquet`` reads it whole). A row is identified by
its ``key`` (:func:`variant_key`): a hash of the whole variant, i.e. the base
scenario's text, the values, the duration and coopmanip's version. Running a
sweep into the same folder again keeps the rows whose key is still planned and
runs the rest, so an interrupted sweep resumes without redoing or duplicating any,
and a changed sweep file reruns what changed (the rows of variants no longer
planned are removed: a row is never shown under values it did not run). The same
file and seed give the same table (up to ``wall_s``).

Before anything starts, the sweep file is refused in one line when two parameters
name the same path or one path lies inside another (``object`` and ``object.mass``),
when a path does not exist in the scenario (``arms.99.x``, a key the schema does
not know), or when it plans more than :data:`MAX_RUNS` runs. The folder follows
``run``'s rules (:func:`~coopmanip.io.outputs.claim_folder`): one writer at a time
(its lock), a folder holding anything but a sweep's files refused unless
``overwrite``, which starts over and removes only what coopmanip wrote.

Execution: a Dask ``distributed`` local cluster of ``workers`` processes on
loopback by default, or an existing scheduler at ``scheduler``
(``tcp://host:8786``; :mod:`coopmanip.app.cluster`); at most a few runs per worker
are submitted at a time, so a large sweep holds little memory and an interrupt
ends it at once.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import logging
import math
import os
import re
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from ..errors import InputError
from ..io.outputs import claim_folder, named_os_error
from ..sim.config import MAX_DURATION
from .cluster import dask_client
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
    "variant_key",
    "check_paths",
    "planned_count",
    "MAX_RUNS",
    "is_sweep_file",
]

log = logging.getLogger(__name__)

#: The folder of row files in a sweep's output folder (a Parquet dataset).
RUNS = "runs.parquet"
#: The most runs one sweep may plan: 1e5 runs of a few seconds are days on a few workers.
MAX_RUNS = 100_000
#: Runs in flight per worker: enough to keep it busy, few enough to hold little memory.
IN_FLIGHT = 2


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
    duration: float | None = Field(default=None, gt=0, le=MAX_DURATION)
    mode: Literal["grid", "random"] = "grid"
    seed: int = 0
    samples: int = Field(default=10, ge=1)
    parameters: list[ParameterSpec] = Field(min_length=1)
    summary: SummarySpec = SummarySpec()

    @field_validator("name")
    @classmethod
    def _printable(cls, v: str) -> str:
        from .scenario import printable_name

        return printable_name(v)

    @model_validator(mode="after")
    def _grid_values(self):
        if self.mode == "grid":
            bad = [p.path for p in self.parameters if p.values is None]
            if bad:
                raise ValueError(f'mode = "grid" needs values = [...] for {", ".join(bad)}; or use mode = "random"')
        return self

    @model_validator(mode="after")
    def _distinct_paths(self):
        """No path twice, none inside another: the later value would silently win."""
        parts = [tuple(p.path.split(".")) for p in self.parameters]
        for i, pa in enumerate(parts):
            for pb in parts[i + 1 :]:
                if pa == pb:
                    raise ValueError(
                        f"parameters: {'.'.join(pa)!r} is given twice; give each path once, with all its values"
                    )
                short, long = sorted((pa, pb), key=len)
                if long[: len(short)] == short:
                    raise ValueError(
                        f"parameters: {'.'.join(long)!r} lies inside {'.'.join(short)!r}; vary one or the other"
                    )
        return self

    @model_validator(mode="after")
    def _bounded(self):
        n = planned_count(self)
        if n > MAX_RUNS:
            what = " x ".join(str(len(p.values or [])) for p in self.parameters) if self.mode == "grid" else "samples"
            raise ValueError(
                f"the sweep plans {n:.3g} runs ({what}), more than the {MAX_RUNS} one sweep may run; "
                'use fewer values, or mode = "random" with fewer samples'
            )
        return self


@dataclass(frozen=True)
class SweepRun:
    """One planned run: its index and the parameter values (path -> value)."""

    run: int
    values: dict[str, Any]


def planned_count(spec: SweepSpec) -> int:
    """How many runs ``spec`` plans, counted without planning them (a grid's product of sizes)."""
    if spec.mode == "grid":
        return math.prod(len(p.values or []) for p in spec.parameters)
    return spec.samples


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


def variant_key(
    base_text: str,
    values: dict[str, Any],
    duration: float | None,
    margin: bool = False,
    law_folder: str | None = None,
) -> str:
    """The identity of one run (hex SHA-256): the base scenario's text, the values set (path ->
    value, as canonical JSON), the duration override, whether the sampled-data margin is asked
    (``margin``), coopmanip's version and, for a user's law (``kind = "custom"``), its source
    (:func:`~coopmanip.control.custom.law_source_digest`, looked up from ``law_folder`` first: an
    edited law file reruns its rows). Two rows with the same key ran the same variant."""
    from .. import __version__

    data = {
        "scenario": base_text,
        "values": sorted((k, json.dumps(v, sort_keys=True, default=str)) for k, v in values.items()),
        "duration": None if duration is None else float(duration),
        "margin": bool(margin),
        "coopmanip": __version__,
        "law": _law_digest(base_text, values, law_folder),
    }
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def _law_digest(base_text: str, values: dict[str, Any], law_folder: str | None) -> str | None:
    """The source digest of a variant's user law; None for a built-in law."""
    kind, factory = _base_law(base_text)
    kind = values.get("controller.kind", kind)
    factory = values.get("controller.factory", factory)
    if kind != "custom" or not isinstance(factory, str):
        return None
    return _source_digest(factory, law_folder)


@functools.lru_cache(maxsize=8)
def _base_law(base_text: str) -> tuple[Any, Any]:
    """``(controller.kind, controller.factory)`` of a base scenario (parsed once per sweep)."""
    controller = tomllib.loads(base_text).get("controller")
    if not isinstance(controller, dict):
        return None, None
    return controller.get("kind"), controller.get("factory")


def _source_digest(factory: str, law_folder: str | None) -> str:
    # not cached: a law file edited between two sweeps of one process must change the key
    from ..control.custom import law_source_digest

    return law_source_digest(factory, law_folder)


def _loc_path(path: str) -> str:
    """A dotted parameter path written as :func:`~coopmanip.app.scenario.validation_problems`
    names fields (``arms.0.x`` -> ``arms[0].x``)."""
    out = ""
    for part in path.split("."):
        out += f"[{part}]" if part.isdigit() else ("." if out else "") + part
    return out


def check_paths(spec: SweepSpec, base_text: str, source: str = "sweep file") -> None:
    """Refuse (one InputError) a parameter path that does not exist in the base scenario: a list
    index beyond the list, a table where a value is, or a key the schema does not know (the
    first value is set alone and the variant validated: a value the schema refuses is a row's
    error later, an unknown path is the sweep's)."""
    from pydantic import ValidationError

    from .scenario import Scenario, _loc

    for k, p in enumerate(spec.parameters):
        value = p.values[0] if p.values else (p.uniform[0] if p.uniform else None)
        where = f"{source}: parameters[{k}].path {p.path!r}"
        try:
            text = variant_text(base_text, {p.path: value}, spec.duration)
        except InputError as e:
            raise InputError(f"{where}: {e}; check the path against the scenario (coopmanip show)") from None
        try:
            Scenario.model_validate_json(text, strict=True)
        except ValidationError as e:
            want = _loc_path(p.path)
            for err in e.errors():
                loc = _loc(err["loc"])
                if err["type"] == "extra_forbidden" and (want == loc or want.startswith((loc + ".", loc + "["))):
                    raise InputError(
                        f"{where}: the scenario has no field {loc}; check the path against the scenario "
                        "(coopmanip show --json lists every field)"
                    ) from None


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

    key = variant_key(base_text, run.values, duration, margin, law_folder)
    row: dict[str, Any] = {"run": run.run, "key": key, **{f"param:{k}": v for k, v in run.values.items()}}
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


#: Row file names: ``run-NNNNN-KEY.parquet`` (KEY: the first 16 hex digits of the row's key).
_ROW = re.compile(r"^run-(\d+)(?:-([0-9a-f]{16}))?\.parquet$")


def row_name(run: int, key: str | None) -> str:
    return f"run-{int(run):05d}" + (f"-{key[:16]}" if key else "") + ".parquet"


def write_row(folder: Path, row: dict, replace_index: bool = True) -> Path:
    """``folder/run-NNNNN-KEY.parquet``, written to a temporary name and renamed (whole or absent);
    ``replace_index``: then remove any other row file of the same run index (an older variant's)."""
    import pandas as pd

    run = int(row["run"])
    path = folder / row_name(run, row.get("key"))
    tmp = folder / f".{path.name}.{os.getpid()}.tmp"
    try:
        pd.DataFrame([row]).to_parquet(tmp, index=False)
        os.replace(tmp, path)
    except OSError as e:  # pyarrow's carry the errno in their text only: name the file
        raise named_os_error(e, path) from None
    finally:
        tmp.unlink(missing_ok=True)
    if replace_index:
        for p in folder.glob(f"run-{run:05d}*.parquet"):
            m = _ROW.match(p.name)
            if p != path and m and int(m.group(1)) == run:
                p.unlink(missing_ok=True)
    return path


def is_sweep_file(rel: str) -> bool:
    """Whether a file (path relative to a sweep's folder) is one a sweep writes."""
    if rel in ("sweep.json", "summary.html"):
        return True
    folder, _, name = rel.partition("/")
    if folder == RUNS and "/" not in name:
        return _ROW.match(name) is not None or (name.startswith(".run-") and name.endswith(".tmp"))
    return folder == "results" and re.fullmatch(r"run-\d+\.h5", name) is not None


def _kept_rows(folder: Path, runs: Sequence[SweepRun], keys: Sequence[str]) -> tuple[set[int], int]:
    """Match the row files in ``folder`` to the planned ``runs`` (their ``keys``) by key: a row whose
    key is planned is kept (renamed to that run's index if the plan moved it), every other row
    file is removed (another variant's, or written before rows had keys). Returns the indices
    of the runs kept and how many files were removed."""
    import pandas as pd

    want = {k[:16]: r for r, k in zip(runs, keys)}
    kept: set[int] = set()
    removed = 0
    for p in sorted(folder.glob("run-*.parquet")):
        m = _ROW.match(p.name)
        r = want.get(m.group(2)) if m and m.group(2) else None
        if m is None or r is None or r.run in kept:
            p.unlink()
            removed += 1
            continue
        if int(m.group(1)) != r.run:  # the same variant at another index of the new plan
            row = pd.read_parquet(p).iloc[0].to_dict() | {"run": r.run}
            write_row(folder, row, replace_index=False)  # (names hold the key: no other row is hit)
            p.unlink()
        kept.add(r.run)
    return kept, removed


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
    """The run indices ``out/runs.parquet`` holds."""
    folder = Path(out) / RUNS
    if not folder.is_dir():
        return set()
    return {int(m.group(1)) for p in folder.glob("run-*.parquet") if (m := _ROW.match(p.name))}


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
    check_paths(spec, text, f"sweep file {path}")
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
    overwrite: bool = False,
    client: Any = None,
    law_folder: str | None = None,
) -> list[dict]:
    """Run every planned run whose row ``out`` does not hold yet (by key) on Dask; returns the
    rows written now. ``law_folder``: the base scenario's (where a user's law is looked up
    first; the workers read it).

    ``out`` is claimed first (:func:`~coopmanip.io.outputs.claim_folder`: its lock for the whole
    sweep, a folder of other files refused unless ``overwrite``, which starts over), then the
    cluster is started (bad ``workers`` or ``scheduler``: InputError, nothing written), then
    the rows it holds are matched to the plan (module docstring). ``progress(done, total)``
    after each row. A run's own failure is its row; an interrupt (Ctrl-C) ends the sweep with
    every finished row kept.
    """
    out = Path(out)
    check_paths(spec, base_text)
    runs = plan_runs(spec)
    claim = claim_folder(out, overwrite=overwrite, ours=is_sweep_file, kind="a sweep's")
    try:
        with dask_client(workers, scheduler, client) as c:
            return _run_sweep(spec, base_text, out, runs, c, keep_results, progress, law_folder)
    finally:
        claim.close()


def _run_sweep(
    spec: SweepSpec,
    base_text: str,
    out: Path,
    runs: list[SweepRun],
    client: Any,
    keep_results: bool,
    progress: Callable[[int, int], None] | None,
    law_folder: str | None,
) -> list[dict]:
    from distributed import as_completed

    folder = out / RUNS
    folder.mkdir(parents=True, exist_ok=True)
    for p in remove_stale_rows(folder):
        log.info("removed %s, a row a killed sweep was writing", p)
    (out / "sweep.json").write_text(json.dumps(spec.model_dump(mode="json"), indent=2) + "\n")
    keep = str(out / "results") if keep_results else None
    if keep is not None:
        Path(keep).mkdir(exist_ok=True)
    keys = [variant_key(base_text, r.values, spec.duration, law_folder=law_folder) for r in runs]
    have, removed = _kept_rows(folder, runs, keys)
    if removed:
        log.warning("%s: %d rows of variants no longer planned were removed", folder, removed)
    todo = iter([r for r in runs if r.run not in have])
    log.info("sweep %s: %d runs, %d kept, %d to run", spec.name, len(runs), len(have), len(runs) - len(have))
    written: list[dict] = []
    window = IN_FLIGHT * max(1, sum(client.nthreads().values()))
    pending = as_completed()
    for r in itertools.islice(todo, window):
        pending.add(client.submit(run_one, base_text, r, spec.duration, keep, False, law_folder, pure=False))
    for fut in pending:
        row = fut.result()
        write_row(folder, row)
        written.append(row)
        if progress is not None:
            progress(len(have) + len(written), len(runs))
        nxt = next(todo, None)
        if nxt is not None:
            pending.add(client.submit(run_one, base_text, nxt, spec.duration, keep, False, law_folder, pure=False))
    return written
