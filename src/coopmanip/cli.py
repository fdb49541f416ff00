"""Command-line interface ``coopmanip``: parses, calls the library, prints. Only this module prints.

Exit status: 0 done; 1 a run that a controller stopped (a funnel left),
that diverged or that ended unphysical (its results are still written, the
event is printed); 2 bad input (scenario, robot, grasp, funnel, output folder:
one line ``coopmanip: error: ...`` naming the field and the fix, nothing left
behind), or an environment fault (a full disk, a read-only folder, ...: one
line naming the path and the cause); 3 an internal error (a bug: one line without ``-v``, the traceback
with it); 130 interrupted (Ctrl-C or SIGTERM; ``run`` keeps what it
simulated, status "interrupted"). A closed stdout pipe ends quietly.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .errors import InputError
from .io.outputs import BadInput, clean_output, commit_output, discard_output, prepare_output, stale_partials

EXIT_RUN_STOPPED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130


def _err(msg: str) -> int:
    print(f"coopmanip: error: {msg}", file=sys.stderr)
    return EXIT_BAD_INPUT


# --- progress ------------------------------------------------------------------------


class Progress:
    """A progress bar with elapsed time and ETA on a terminal (stderr, ``rich``); off a terminal,
    with ``lines``, one line per tenth done (``LABEL: 30 % (elapsed 41 s)``), else silent.

    Called with the fraction done (0..1); :meth:`close` ends the bar
    (also when the run stops early or is interrupted).
    """

    def __init__(self, label: str, enabled: bool = True, lines: bool = False):
        self.label = label
        self.tty = enabled and sys.stderr.isatty()
        self.lines = enabled and lines and not self.tty
        self._bar: Any = None  # rich.progress.Progress, imported on the first call on a terminal
        self._task: Any = None
        self._tenths = 0
        self._start = time.monotonic()

    def __call__(self, frac: float) -> None:
        if self.lines:
            tenths = int(min(max(frac, 0.0), 1.0) * 10 + 1e-9)
            if tenths > self._tenths:
                self._tenths = tenths
                elapsed = time.monotonic() - self._start
                print(f"{self.label}: {10 * tenths} % (elapsed {elapsed:.0f} s)", file=sys.stderr, flush=True)
            return
        if not self.tty:
            return
        if self._bar is None:
            from rich.console import Console
            from rich.progress import BarColumn, TaskProgressColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn
            from rich.progress import Progress as Bar

            self._bar = Bar(
                TextColumn("{task.description}"),
                BarColumn(),
                TaskProgressColumn(),
                TextColumn("elapsed"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                console=Console(stderr=True),
            )
            self._bar.start()
            self._task = self._bar.add_task(self.label, total=1.0)
        self._bar.update(self._task, completed=min(max(frac, 0.0), 1.0))

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None


# --- commands ------------------------------------------------------------------------


def _load(name: str):
    from .app.scenario import load_scenario

    return load_scenario(name)


def cmd_list(args) -> int:
    from .app.scenario import builtin_scenarios

    for name in builtin_scenarios():
        scn, _ = _load(name)
        print(f"{name:<24} {scn.description}")
    return 0


def cmd_laws(args) -> int:
    from .app.law_docs import law_table, laws_markdown
    from .control.laws import LAWS

    if args.kind is None:
        print(laws_markdown())
        return 0
    if args.kind not in LAWS:
        return _err(f"laws {args.kind}: not a built-in law; use one of {', '.join(LAWS)} (or leave it out)")
    print(law_table(LAWS[args.kind].schema))
    return 0


def cmd_show(args) -> int:
    scn, text = _load(args.scenario)
    if args.json:
        print(json.dumps(scn.model_dump(mode="json"), indent=2))
    else:
        print(text.rstrip())
    return 0


def _print_check(rep) -> None:
    for line in rep.info:
        print(f"  ok    {line}")
    if rep.sampled_data is not None:
        print(f"  info  {rep.sampled_data.summary()}")
    for line in rep.warnings:
        print(f"  warn  {line}")
    for line in rep.problems:
        print(f"  FAIL  {line}")


def cmd_check(args) -> int:
    from .app.check import check_scenario
    from .app.scenario import scenario_folder

    scn, text = _load(args.scenario)
    rep = check_scenario(scn, text, folder=scenario_folder(args.scenario))
    print(f"check {scn.name}: {'feasible' if rep.ok else 'NOT feasible'}")
    _print_check(rep)
    if not rep.ok:
        print(f"coopmanip: error: {rep.problems[0]}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return 0


def _integrator(i: dict) -> str:
    """One line on a continuous-time run's integrator: method, tolerances, steps and step sizes."""
    return (
        f"{i.get('integrator', '?')} (rtol {_num(i.get('rtol'), digits=2)}, atol {_num(i.get('atol'), digits=2)}): "
        f"{i.get('steps', 0)} steps, {i.get('rejected', 0)} rejected, "
        f"h {_num(i.get('h_min'), digits=3)} to {_num(i.get('h_max'), digits=3)} s"
    )


def _num(x, unit: str = "", digits: int = 4) -> str:
    """``x`` to ``digits`` significant digits with its unit; ``-`` for a missing value."""
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    return f"{x:.{digits}g}" + (f" {unit}" if unit else "")


def _reason(m: dict, key: str) -> str | None:
    """Why metric ``key`` is missing (``KEY_reason``, ``PREFIX_reason`` or ``notes[KEY]``), or None."""
    stem = key.rsplit("_", 1)[0] if key.endswith(("_m", "_rad", "_s")) else key
    for k in (f"{key}_reason", f"{stem}_reason", f"{key.split('_', 1)[0]}_reason"):
        if isinstance(m.get(k), str) and m[k]:
            return m[k]
    notes = m.get("notes")
    if isinstance(notes, dict) and notes.get(key):
        return str(notes[key])
    return None


def _val(m: dict, key: str, unit: str = "", digits: int = 4) -> str:
    """Metric ``key`` rounded with its unit, or ``n/a (reason)`` when it is null."""
    x = m.get(key)
    if x is None:
        why = _reason(m, key)
        return f"n/a ({why})" if why else "-"
    return _num(x, unit, digits)


def _pair(m: dict, k1: str, k2: str, unit: str) -> str:
    """``a / b unit``; a null one as ``n/a (reason)``, after the other."""
    a, b = m.get(k1), m.get(k2)
    if a is not None and b is not None:
        return f"{_num(a, digits=4)} / {_num(b, unit, 4)}"
    return f"{_val(m, k1, unit)} / {_val(m, k2, unit)}"


def _summary(metrics: dict) -> str:
    """The lines ``run`` prints: rounded to 3-4 significant digits, with units; null metrics as n/a."""
    m = metrics
    rows = [
        ("status", str(m.get("status"))),
        ("simulated / wall time", f"{_num(m.get('sim_time_s'), digits=4)} s / {_num(m.get('wall_time_s'), 's', 3)}"),
        ("real-time factor", _num(m.get("realtime_factor"), digits=3)),
    ]
    if m.get("implementation"):
        why = m.get("implementation_reason")
        rows.append(("implementation", f"{m['implementation']} ({why})" if why else str(m["implementation"])))
    if "max_position_error_m" in m:
        no_funnel = f"no funnels ({m.get('controller')})" if m.get("funnel_ratio_max") is None else None
        funnels = (
            f"n/a ({no_funnel})"
            if no_funnel and m.get("velocity_funnel_ratio_max") is None
            else f"{_num(m.get('funnel_ratio_max'), digits=3)} / {_num(m.get('velocity_funnel_ratio_max'), digits=3)}"
        )
        peaks = m.get("torque_peak_Nm") or []
        sat = m.get("saturated_fraction")
        rows += [
            ("max / steady position error", _pair(m, "max_position_error_m", "steady_position_error_m", "m")),
            (
                "max / steady orientation error",
                _pair(m, "max_orientation_error_rad", "steady_orientation_error_rad", "rad"),
            ),
            ("funnel ratio max (pose / velocity)", funnels),
            (
                "torque / limit max (run / URDF)",
                f"{_num(m.get('torque_ratio_max'), digits=3)} / {_num(m.get('torque_ratio_urdf_max'), digits=3)}",
            ),
            ("torque peaks per agent", ", ".join(_num(p, digits=3) for p in peaks) + " N m" if peaks else "-"),
            ("saturated samples", "-" if sat is None else f"{_num(100 * sat, digits=3)} %"),
            *(
                [("xi clipped (PPC clip mode)", f"at {m['clipped_calls']} control calls (all agents)")]
                if m.get("clipped_calls")
                else []
            ),
            ("internal wrench rms", _val(m, "internal_wrench_rms", "(N and N m)", 3)),
            ("constraint residual max", _val(m, "constraint_residual_max", "(m or rad)", 3)),
            *([("control (continuous time)", _integrator(m["integrator"]))] if m.get("integrator") else []),
        ]
    failures = [e for e in m.get("events", []) if e.get("kind") == "agent_failure"]
    if failures:
        rows.append(("agent failures", "; ".join(str(e.get("message")) for e in failures)))
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{w}}  {v}" for k, v in rows)


def _print_stops(outcome) -> None:
    for e in outcome.stops:
        print(f"coopmanip: run {outcome.status}: {e.message}", file=sys.stderr)


def _warn_stale(out: Path, overwrite: bool) -> None:
    for p in stale_partials(out):
        if overwrite:
            print(f"coopmanip: warning: removing {p}, left by a killed coopmanip run", file=sys.stderr)
        else:
            print(
                f"coopmanip: warning: {p} was left by a killed coopmanip run (its process is gone); "
                f"`coopmanip clean {out}` or --overwrite removes it",
                file=sys.stderr,
            )


def _run_progress(scn, args):
    return Progress(scn.name, enabled=not args.verbose)  # -v prints log lines instead


def _finish_run(outcome, out) -> int:
    """Print a run's warnings, stops and summary; its exit status."""
    for w in outcome.warnings:
        print(f"coopmanip: warning: {w}", file=sys.stderr)
    _print_stops(outcome)
    print(f"{outcome.scenario} ({outcome.controller}) -> {out}")
    print(_summary(outcome.metrics))
    if outcome.status == "interrupted":
        print(
            f"coopmanip: interrupted at {_num(outcome.metrics.get('sim_time_s'), 's')} of "
            f"{_num(outcome.duration_s, 's')}; the partial result is in {out} "
            '(results.h5 and metrics.json with status "interrupted", no figures)',
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    return 0 if outcome.completed else EXIT_RUN_STOPPED


def _run_kwargs(args, scn, text, bar) -> dict:
    from .app.scenario import scenario_folder

    return dict(
        text=text,
        duration=args.duration,
        figures=not args.no_figures,
        progress=bar,
        overwrite=args.overwrite,
        view3d=not (args.no_view3d or args.no_figures),
        folder=scenario_folder(args.scenario),
    )


def cmd_run(args) -> int:
    from .app.run import run

    scn, text = _load(args.scenario)
    out = Path(args.out)
    _warn_stale(out, args.overwrite)
    bar = _run_progress(scn, args)
    try:
        outcome = run(scn, out, **_run_kwargs(args, scn, text, bar))
    finally:
        bar.close()
    return _finish_run(outcome, args.out)


def cmd_reproduce(args) -> int:
    from .app.reproduce import reproduce
    from .viz.report import verdict

    def done(outcome, wall: float) -> None:
        _print_stops(outcome)
        print(f"  {outcome.scenario:<24} {outcome.status:<10} {wall:7.1f} s wall", flush=True)

    out = Path(args.out)
    _warn_stale(out, args.overwrite)
    summary = reproduce(out, jobs=args.jobs, duration_scale=args.duration_scale, on_done=done, overwrite=args.overwrite)
    print(f"report: {summary.report}")
    for c in summary.claims:
        print(f"  [{verdict(c.holds)[0]:>13}] {c.claim}: {c.measured}")
        if c.holds is False:  # why, from the same numbers (a ratio below 1 of a run that stopped early)
            print(f"  {'':>15} because {c.note}")
    return 0


def _range(text: str, option: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise InputError(f"{option} {text}: give LO:HI, e.g. 0.1:10") from None
    return lo, hi


def cmd_tune(args) -> int:
    from .app.scenario import scenario_folder
    from .app.tune import evidence_dir, settings_for, tune_scenario

    scn, text = _load(args.scenario)
    _cluster_options(args)
    settings = settings_for(
        scn,
        gains=args.gain or (),
        factor_range=_range(args.factor_range, "--factor-range"),
        trials=args.trials,
        seed=args.seed,
        duration=args.duration,
        objective=args.objective,
        max_torque_ratio=args.max_torque_ratio,
        uncertainty=args.uncertainty,
        verify=not args.no_verify,
    )
    _quiet_dask(args)
    bar = Progress(f"tune {scn.name}", enabled=not args.verbose)
    evidence = evidence_dir(args.out)
    try:
        done = tune_scenario(
            scn,
            text,
            args.out,
            settings,
            workers=args.workers,
            scheduler=args.scheduler,
            overwrite=args.overwrite,
            progress=lambda k, n: bar(k / n),
            law_folder=str(f) if (f := scenario_folder(args.scenario)) is not None else None,
        )
    except KeyboardInterrupt:
        bar.close()
        print(
            f"coopmanip: interrupted; the finished runs are kept in {evidence}: the same command resumes",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    finally:
        bar.close()
    r = done.result
    if r.runs_reused:
        print(f"resumed: {r.runs_reused} runs of the interrupted tuning reused")
    s = r.settings
    print(
        f"{scn.name}: {s.trials} trials x {len(s.uncertainty)} sample(s) of {s.duration:g} s, "
        f"{int(r.trials['feasible'].sum())} feasible; evidence in {done.evidence}"
    )
    rows = r.table()
    w = [max(len(str(row[k])) for row in rows) for k in range(3)]
    print("\n".join(f"  {a:<{w[0]}}  {b:<{w[1]}}  {c}" for a, b, c in rows))
    if r.best is None:
        print(
            f"no candidate kept every command within {s.max_torque_ratio:g} of the limits and completed every "
            f"sample{' with a sampled-data margin below 2' if s.sampled_margin else ''}; {args.out} not written "
            f"(see {done.evidence}/trials.parquet)",
            file=sys.stderr,
        )
        return 1
    print(f"tuned scenario -> {done.tuned}")
    if r.verify is not None:
        v = r.verify
        verdict = "holds" if v.feasible else "FAILS"
        print(
            f"verified over {s.verify_duration:g} s: {verdict} ({v.completed}/{v.samples} completed, worst "
            f"{s.objective} {v.objective:.4g}, worst torque ratio {v.torque_ratio:.3g})"
        )
        if not v.feasible:
            return 1
    return 0


def cmd_compare(args) -> int:
    from .app.compare import compare_engines
    from .app.scenario import scenario_folder

    scn, text = _load(args.scenario)
    out = Path(args.out)
    _warn_stale(out, args.overwrite)
    cmp = compare_engines(
        scn, out, text=text, duration=args.duration, overwrite=args.overwrite, folder=scenario_folder(args.scenario)
    )
    print(f"{scn.name}: Pinocchio against MuJoCo -> {args.out}")
    rows = cmp.table()
    w = max(len(k) for k, _ in rows)
    print("\n".join(f"  {k:<{w}}  {v}" for k, v in rows))
    return 0


def _cluster_options(args) -> None:
    """Refuse bad --workers / --scheduler before any work; print the scheduler's security warning."""
    from .app.cluster import check_scheduler, check_workers, scheduler_warnings

    if args.scheduler is None:
        check_workers(args.workers)
        return
    for w in scheduler_warnings(args.scheduler):  # (a malformed address is refused here)
        print(f"coopmanip: warning: {w}", file=sys.stderr)
    check_scheduler(args.scheduler)


def _quiet_dask(args) -> None:
    """Without -v: Dask logs every cluster start and stop at INFO, Optuna every study."""
    if not args.verbose:
        os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "error")  # the worker processes read it
        logging.getLogger("distributed").setLevel(logging.ERROR)
        logging.getLogger("optuna").setLevel(logging.WARNING)


def cmd_sweep(args) -> int:
    from .app.scenario import scenario_folder
    from .app.sweep import base_scenario, done_runs, load_sweep, read_runs, sweep
    from .app.sweep_summary import QUICK_SUMMARY_ROWS, write_summary

    spec, text = load_sweep(args.sweep)
    law_folder = scenario_folder(base_scenario(spec, args.sweep))
    _cluster_options(args)
    _quiet_dask(args)
    bar = Progress(spec.name, enabled=not args.verbose)
    try:
        rows = sweep(
            spec,
            text,
            args.out,
            workers=args.workers,
            scheduler=args.scheduler,
            keep_results=args.keep_results,
            progress=lambda done, total: bar(done / total),
            law_folder=str(law_folder) if law_folder is not None else None,
            overwrite=args.overwrite,
        )
    except KeyboardInterrupt:
        bar.close()
        print(
            f"coopmanip: interrupted; the finished runs are kept in {args.out}/runs.parquet: the same command resumes",
            file=sys.stderr,
        )
        n = len(done_runs(args.out))
        if not args.no_summary and 0 < n <= QUICK_SUMMARY_ROWS:  # the runs so far, as a page
            print(f"summary of the runs so far: {write_summary(args.out)}", file=sys.stderr)
        elif not args.no_summary and n:  # (reading n row files takes ~2 ms each: no wait after a Ctrl-C)
            print(
                f"no summary of the {n} runs so far (it would take a while); it is written when the sweep ends",
                file=sys.stderr,
            )
        return EXIT_INTERRUPTED
    finally:
        bar.close()
    df = read_runs(args.out)
    counts = df["status"].value_counts().to_dict() if len(df) else {}
    print(
        f"{spec.name}: {len(rows)} runs now, {len(df)} in {args.out}/runs.parquet; "
        + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
    )
    for r in rows:
        if r.get("status") == "error":
            print(f"  run {r['run']}: {r['error']}", file=sys.stderr)
    if not args.no_summary:  # also after a rerun with nothing left to run: new thresholds, new page
        print(f"summary: {write_summary(args.out)}")
    return 0


def cmd_clean(args) -> int:
    removed = clean_output(Path(args.folder))
    for p in removed:
        print(f"removed {p}")
    if not removed:
        print(f"nothing to clean for {args.folder}")
    return 0


def cmd_plot(args) -> int:
    from .app.visualize import plot_result
    from .io.results import SimulationResult

    path = Path(args.results)
    if not path.is_file():
        raise BadInput(f"{path}: no such results file; give the path of a results.h5 written by coopmanip run")
    try:
        res = SimulationResult.load(path)
    except (OSError, KeyError) as e:
        raise BadInput(
            f"{path}: not a coopmanip results file ({e}); give a results.h5 written by coopmanip run"
        ) from None
    out = Path(args.out) if args.out else path.parent / "figures"
    # plot adds its figures to the folder: it replaces only the files it drew there before
    staging = prepare_output(out, overwrite=True)
    try:
        files = plot_result(res, staging.path, path)  # the run's own set, under its own names
        commit_output(staging)
    except BaseException:
        discard_output(staging)
        raise
    for f in files:
        print(out / Path(f).name)
    return 0


def cmd_export_mjcf(args) -> int:
    from .app.visualize import export_mjcf

    scn, text = _load(args.scenario)
    r = export_mjcf(scn, text, Path(args.output), overwrite=args.overwrite)
    print(f"{r.xml} (nq {r.nq}, nv {r.nv}, {r.nbody} bodies, {r.ngeom} geoms; {r.meshes} meshes in {r.assets})")
    return 0


def cmd_export_bundle(args) -> int:
    from .app.bundles import export_bundle
    from .app.scenario import scenario_folder

    scn, text = _load(args.scenario)
    b = export_bundle(
        scn,
        args.agent,
        Path(args.output),
        text=text,
        duration=args.duration,
        overwrite=args.overwrite,
        folder=scenario_folder(args.scenario),
    )
    print(
        f"{b.directory}: agent {b.agent}, {b.law} law, arm {b.arm} (joints {', '.join(b.joints)}); "
        f"control period {_num(b.control_period, 's')} ({b.control_every} x dt {b.dt:g} s) up to {_num(b.t_end, 's')}"
    )
    return 0


# --- ROS 2 ----------------------------------------------------------------------------


def cmd_ros2_agent(args) -> int:
    from .ros2.agent import run_agent

    def ready(bundle, ns: str) -> None:
        print(
            f"agent {bundle.agent} ({bundle.kind} law, {len(bundle.joints)} joints) on {ns}: "
            f"{ns}/joint_states -> {ns}/effort_controller/commands",
            file=sys.stderr,
            flush=True,
        )

    end = run_agent(args.bundle, args.ns, on_ready=ready)
    if end.error:
        return _err(end.error)
    if end.stop is not None:
        st = end.stop
        print(
            f"coopmanip: agent {st.agent} stopped at control tick {st.tick}: {st.message}; "
            "zero torque and a /diagnostics error were published",
            file=sys.stderr,
        )
        return EXIT_RUN_STOPPED
    return 0


def _plant_options(args):
    from .ros2.plant import PlantOptions

    ns = [n.strip() for n in args.ns.split(",")] if args.ns else None
    if args.timeout <= 0 or args.startup_timeout <= 0:
        raise BadInput("--timeout and --startup-timeout: give a positive number of seconds")
    return PlantOptions(namespaces=ns, timeout=args.timeout, startup_timeout=args.startup_timeout)


def cmd_ros2_sim(args) -> int:
    from .app.run import run
    from .ros2.interface import require
    from .ros2.plant import plant_simulator

    require()
    scn, text = _load(args.scenario)
    out = Path(args.out)
    _warn_stale(out, args.overwrite)
    opts = _plant_options(args)
    bar = _run_progress(scn, args)
    try:
        outcome = run(scn, out, simulator=plant_simulator(opts), **_run_kwargs(args, scn, text, bar))
    finally:
        bar.close()
    return _finish_run(outcome, args.out)


def cmd_ros2_run(args) -> int:
    from .ros2.launch import ros2_run

    scn, text = _load(args.scenario)
    out = Path(args.out)
    _warn_stale(out, args.overwrite)
    opts = _plant_options(args)
    bar = _run_progress(scn, args)
    try:
        r = ros2_run(scn, out, options=opts, domain_id=args.domain_id, **_run_kwargs(args, scn, text, bar))
    finally:
        bar.close()
    for agent, status, last in r.agents:
        how = "ended by the run" if status == 0 else f"exit status {status}" + (f": {last}" if last else "")
        print(f"coopmanip: agent {agent} process: {how}", file=sys.stderr)
    print(f"ROS 2 domain {r.domain_id}, {len(r.agents)} agent processes")
    return _finish_run(r.outcome, args.out)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give WIDTHxHEIGHT in pixels, e.g. 640x480") from None
    return w, h


def cmd_animate(args) -> int:
    # (MUJOCO_GL: `import coopmanip` defaults it to offscreen EGL on Linux, see coopmanip/__init__.py.)
    from .app.visualize import animate_result
    from .viz.animate import AnimationOptions

    opts = AnimationOptions(
        size=args.size,
        fps=args.fps,
        t0=args.t0,
        t1=args.t1,
        speed=args.speed,
        camera=args.camera,
        azimuth=args.azimuth,
        elevation=args.elevation,
        distance=args.distance,
    )
    bar = Progress(Path(args.output).name, enabled=not args.verbose, lines=True)

    def stage(line: str) -> None:
        print(f"animate: {line}", file=sys.stderr, flush=True)

    try:
        path, n = animate_result(args.results, args.output, opts, overwrite=args.overwrite, progress=bar, stage=stage)
    finally:
        bar.close()
    print(f"{path} ({n} frames at {_num(args.fps, digits=3)} fps, {path.stat().st_size / 1e6:.2f} MB)")
    return 0


def _demo(_: argparse.Namespace) -> int:
    import pinocchio as pin

    from .models import arm as A
    from .models.grasp import LoadDistribution, distribution_blocks, grasp_matrix
    from .models.layouts import four_ur5_box
    from .models.object import object_gravity

    np.set_printoptions(precision=4, suppress=True)
    ur5 = A.load_arm("ur5")
    d = ur5.create_data()
    q = ur5.home()
    print(f"coopmanip {__version__} on Pinocchio {pin.__version__}")
    print(
        f"UR5: {ur5.nq} joints, efforts {ur5.effort_limit} N m, X_WE(home) p = {A.ee_placement(ur5, d, q).translation}"
    )
    L = four_ur5_box()
    offsets = [g.p_EO_O for g in L.grasps]
    dist = LoadDistribution.create([1, 1, 1, 1], [0.6, 0.4, 0.75, 0.25], offsets)
    R = L.X_WO.rotation
    blocks = distribution_blocks(dist, R, offsets)
    G = grasp_matrix([R @ p for p in offsets])
    f_O = object_gravity(L.obj.parameters(), R)
    print(f"Erhart-Hirche distribution: max |G^T G_M^+ - I6| = {np.abs(G.T @ np.vstack(blocks) - np.eye(6)).max():.2e}")
    for i, B in enumerate(blocks):
        print(f"  agent {i}: u_{i} = J_M{i} f_O = {B @ f_O}")
    return 0


EXIT_CODES = """exit status:
  0    done
  1    a run stopped by a controller (a funnel left), diverged, or unphysical (a grasp drifted open,
       an internal wrench beyond the arms' bound); its results are written
  2    bad input (scenario, robot, grasp, output folder, ...): one line naming the field and the fix;
       also an environment fault (disk full, read-only or missing folder, no permission): one line
       naming the path and the cause, earlier results left intact
  3    internal error (a bug): one line; the traceback with -v
  130  interrupted (Ctrl-C or SIGTERM); run keeps what was simulated, status "interrupted"."""

#: verb -> (one-line description, example lines)
VERBS = {
    "list": ("list the built-in scenarios", ["coopmanip list"]),
    "laws": (
        "the control laws a scenario can name: gains (defaults, units, bounds), outputs, compiled twin",
        ["coopmanip laws", "coopmanip laws ppc"],
    ),
    "show": (
        "print a scenario (built-in name or TOML path)",
        ["coopmanip show paper-exp-adaptive > my.toml", "coopmanip show --json my.toml"],
    ),
    "check": (
        "feasibility check before running (exit 2 with the reasons)",
        ["coopmanip check my.toml"],
    ),
    "run": (
        "run a scenario: DIR/results.h5, DIR/metrics.json, DIR/figures/, DIR/view3d.html",
        [
            "coopmanip run paper-exp-adaptive --out out/exp --duration 10",
            "coopmanip run my.toml --out out/exp --overwrite   # replace an earlier run's files",
        ],
    ),
    "reproduce": (
        "run every built-in scenario, draw the paper's figures, write report.html",
        ["coopmanip reproduce --out out/paper --jobs 2"],
    ),
    "plot": ("figures of a results.h5", ["coopmanip plot out/exp/results.h5 --out out/exp/plots"]),
    "sweep": (
        "run a scenario over a grid or random set of parameters on Dask: DIR/runs.parquet, one row per run, "
        "and DIR/summary.html",
        [
            "coopmanip sweep examples/payload-sweep.toml --out out/sweep --workers 2",
            "coopmanip sweep examples/payload-sweep.toml --out out/sweep   # again: only rewrites summary.html",
        ],
    ),
    "tune": (
        "search controller gains (Optuna) that keep torques within the limits with margin and minimize the steady"
        " error, also over an uncertainty set: the tuned scenario and its evidence",
        [
            "coopmanip tune paper-exp-ppc --out tuned.toml --trials 40 --duration 5",
            "coopmanip tune paper-sim-adaptive --out t.toml --uncertainty examples/payload-sweep.toml"
            " --gain controller.K_v",
        ],
    ),
    "compare": (
        "run a scenario on both engines (Pinocchio, MuJoCo) and report their differences",
        ["coopmanip compare paper-sim-ppc-1khz --out out/cmp --duration 2"],
    ),
    "export-mjcf": (
        "write the MuJoCo backend's scene (with meshes and the initial state as keyframe) as MJCF",
        ["coopmanip export-mjcf paper-sim-adaptive -o scene.xml   # meshes in scene_assets/"],
    ),
    "animate": (
        "render a results.h5 as MP4 or GIF (offscreen MuJoCo; arms, object, desired pose, stops)",
        [
            "coopmanip animate out/exp/results.h5 -o out/exp/run.mp4",
            "coopmanip animate out/exp/results.h5 -o run.gif --size 320x240 --fps 15 --t1 5 --speed 2",
        ],
    ),
    "export-bundle": (
        "write one agent's compiled law as an agent bundle (for ros2 agent, realtime_agent, your own C++ loop)",
        ["coopmanip export-bundle paper-exp-adaptive --agent 0 -o bundles/agent0"],
    ),
    "ros2": (
        "run the agents as ROS 2 nodes, one process per arm (docs/ros2.md): agent, sim, run",
        [
            "coopmanip ros2 run paper-exp-adaptive --out out/ros2 --duration 0.5",
            "coopmanip ros2 sim paper-exp-adaptive --out out/sim & coopmanip ros2 agent bundles/agent0",
        ],
    ),
    "clean": (
        "remove the staging folders that killed runs left for an output folder",
        ["coopmanip clean out/exp"],
    ),
    "demo": ("print the UR5 model and a load distribution", ["coopmanip demo"]),
}

_OUT_HELP = (
    "output folder; written whole at the end (staged in a hidden .NAME.partial-* folder); "
    "refused if it already holds files, unless --overwrite"
)
_OVERWRITE_HELP = (
    "replace the files coopmanip wrote in --out before (its manifest lists them); other files there are kept"
)


def _add_run_verbs(verb) -> None:
    """list, laws, show, check, run, reproduce, plot."""
    verb("list", cmd_list)
    s = verb("laws", cmd_laws)
    s.add_argument("kind", nargs="?", help="one law (controller.kind); all when left out")
    s = verb("show", cmd_show)
    s.add_argument("scenario", help="built-in name or TOML path")
    s.add_argument("--json", action="store_true", help="the validated scenario with every default filled in")
    s = verb("check", cmd_check)
    s.add_argument("scenario", help="built-in name or TOML path")
    s = verb("run", cmd_run, exit_codes=True)
    s.add_argument("scenario", help="built-in name or TOML path")
    s.add_argument("--out", required=True, metavar="DIR", help=_OUT_HELP)
    s.add_argument("--overwrite", action="store_true", help=_OVERWRITE_HELP)
    s.add_argument("--duration", type=float, metavar="S", help="override the simulated duration (s)")
    s.add_argument(
        "--no-figures", action="store_true", help="write results.h5 and metrics.json only (no figures, no view3d.html)"
    )
    s.add_argument("--no-view3d", action="store_true", help="do not write view3d.html (the offline playable 3-D view)")
    s = verb("reproduce", cmd_reproduce, exit_codes=True)
    s.add_argument("--out", required=True, metavar="DIR", help=_OUT_HELP)
    s.add_argument("--overwrite", action="store_true", help=_OVERWRITE_HELP)
    s.add_argument("--jobs", type=int, default=2, help="parallel processes (default 2)")
    s.add_argument("--duration-scale", type=float, default=1.0, help=argparse.SUPPRESS)
    s = verb("plot", cmd_plot)
    s.add_argument("results", help="a results.h5 written by coopmanip run")
    s.add_argument(
        "--out", metavar="DIR", help="folder (default: figures/ beside the file); only the figures it drew are replaced"
    )


def _add_study_verbs(verb) -> None:
    """sweep and tune (Dask)."""
    s = verb("sweep", cmd_sweep)
    s.add_argument("sweep", help="a sweep TOML file (docs/sweeps.md)")
    s.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="output folder; a rerun into it keeps the rows whose variant is unchanged and runs the rest",
    )
    s.add_argument(
        "--overwrite",
        action="store_true",
        help="start over in a folder that holds other files (only what coopmanip wrote there is removed)",
    )
    s.add_argument("--workers", type=int, default=2, help="local Dask worker processes (default 2)")
    s.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler, tcp://host:8786 or tls://host:8786 (trusted machines only: docs/sweeps.md)",
    )
    s.add_argument("--keep-results", action="store_true", help="also keep each run's results.h5 in DIR/results/")
    s.add_argument(
        "--no-summary", action="store_true", help="do not write DIR/summary.html (success rates, distributions)"
    )
    s = verb("tune", cmd_tune)
    s.epilog = (s.epilog or "") + (
        "\n\nexit status:\n  0    tuned (and verified over the scenario's duration when the candidates ran shorter)\n"
        "  1    no feasible candidate (FILE not written; the evidence is), or the tuned gains failed the verification\n"
        "  2    bad input: one line naming the option and the fix"
    )
    s.add_argument("scenario", help="built-in name or TOML path")
    s.add_argument("--out", required=True, metavar="FILE.toml", help="the tuned scenario; evidence in FILE-evidence/")
    s.add_argument("--overwrite", action="store_true", help="replace an earlier tuning's FILE.toml and evidence")
    s.add_argument(
        "--gain",
        action="append",
        metavar="PATH[=LO:HI|=xLO:HI]",
        help="a gain to search (repeatable): a factor on its value, or absolute bounds (default: the controller's"
        " gains, docs/tuning.md)",
    )
    s.add_argument("--factor-range", default="0.1:10", metavar="LO:HI", help="factor range of a gain (default 0.1:10)")
    s.add_argument("--trials", type=int, default=40, help="candidates, the scenario's own gains first (default 40)")
    s.add_argument("--seed", type=int, default=0, help="the sampler's seed (default 0)")
    s.add_argument("--duration", type=float, metavar="S", help="each candidate's run (s; default the scenario's)")
    s.add_argument("--objective", default="steady_position_error_m", help="the metric to minimize, worst sample")
    s.add_argument(
        "--max-torque-ratio", type=float, default=0.9, metavar="R", help="allowed |tau_cmd| / limit (default 0.9)"
    )
    s.add_argument("--uncertainty", metavar="SWEEP.toml", help="a sweep file whose runs are the uncertainty samples")
    s.add_argument("--no-verify", action="store_true", help="do not re-run the tuned gains over the full duration")
    s.add_argument("--workers", type=int, default=2, help="local Dask worker processes (default 2)")
    s.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler, tcp://host:8786 or tls://host:8786 (trusted machines only: docs/sweeps.md)",
    )


def _add_scene_verbs(verb) -> None:
    """compare (both engines), export-mjcf and animate (MuJoCo)."""
    s = verb("compare", cmd_compare)
    s.add_argument("scenario", help="built-in name or TOML path (sampled control)")
    s.add_argument("--out", required=True, metavar="DIR", help=_OUT_HELP)
    s.add_argument("--overwrite", action="store_true", help=_OVERWRITE_HELP)
    s.add_argument("--duration", type=float, metavar="S", help="override the simulated duration (s)")
    s = verb("export-mjcf", cmd_export_mjcf)
    s.add_argument("scenario", help="built-in name or TOML path")
    s.add_argument("-o", "--output", required=True, metavar="FILE.xml", help="the MJCF file; meshes go to FILE_assets/")
    s.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing FILE.xml and the meshes coopmanip wrote in FILE_assets/ (your files there are kept)",
    )
    s = verb("animate", cmd_animate)
    s.add_argument("results", help="a results.h5 written by coopmanip run")
    s.add_argument("-o", "--output", required=True, metavar="FILE", help="FILE.mp4 (H.264) or FILE.gif")
    s.add_argument("--overwrite", action="store_true", help="replace an existing FILE")
    s.add_argument("--size", type=_size, default=(640, 480), metavar="WxH", help="frame size in pixels (640x480)")
    s.add_argument("--fps", type=float, default=30.0, help="frames per second of the file (30)")
    s.add_argument("--t0", type=float, metavar="S", help="first simulated time shown (s; default the start)")
    s.add_argument("--t1", type=float, metavar="S", help="last simulated time shown (s; default the end)")
    s.add_argument("--speed", type=float, default=1.0, help="simulated seconds per second of video (1)")
    s.add_argument(
        "--camera",
        default="auto",
        choices=["auto", "front", "side", "top", "iso"],
        help="camera preset looking at the object (auto: front for planar scenes, iso otherwise)",
    )
    s.add_argument("--azimuth", type=float, metavar="DEG", help="camera azimuth (deg), overrides the preset")
    s.add_argument("--elevation", type=float, metavar="DEG", help="camera elevation (deg), overrides the preset")
    s.add_argument("--distance", type=float, metavar="M", help="camera distance (m; default 1.5 x the scene's extent)")


AGENT_EXIT_CODES = """exit status:
  0    ended by SIGINT or SIGTERM (the normal end of a controller)
  1    the law stopped (a funnel left, a singular arm, a non-finite torque): a zero-torque command
       and a /diagnostics error were published
  2    bad input: the bundle, the joints (names, order, sizes) of a joint_states message, an option
  3    internal error (a bug)"""


def _add_plant_options(s, many: bool) -> None:
    s.add_argument("scenario", help="built-in name or TOML path (sampled control, the compiled core)")
    s.add_argument("--out", required=True, metavar="DIR", help=_OUT_HELP)
    s.add_argument("--overwrite", action="store_true", help=_OVERWRITE_HELP)
    s.add_argument("--duration", type=float, metavar="S", help="override the simulated duration (s)")
    s.add_argument("--no-figures", action="store_true", help="write results.h5 and metrics.json only")
    s.add_argument("--no-view3d", action="store_true", help="do not write view3d.html")
    s.add_argument("--ns", metavar="NS0,NS1,...", help="the agents' namespaces, in order (default /agent0,/agent1,...)")
    s.add_argument(
        "--timeout", type=float, default=10.0, metavar="S", help="seconds a tick waits for every command (default 10)"
    )
    s.add_argument(
        "--startup-timeout",
        type=float,
        default=60.0,
        metavar="S",
        help="seconds the first tick waits, the agents' discovery included (default 60)",
    )
    if many:
        s.add_argument(
            "--domain-id",
            type=int,
            metavar="N",
            help="ROS_DOMAIN_ID of the run (default: a free one, held for the run); discovery stays on localhost",
        )


def _add_ros2_verbs(verb) -> None:
    """export-bundle and ros2 (agent, sim, run)."""
    s = verb("export-bundle", cmd_export_bundle)
    s.add_argument("scenario", help="built-in name or TOML path")
    s.add_argument("--agent", type=int, required=True, metavar="I", help="the agent (arm) index, from 0")
    s.add_argument("-o", "--output", required=True, metavar="DIR", help="the bundle folder (model.txt, agent.txt)")
    s.add_argument("--overwrite", action="store_true", help="replace the files coopmanip wrote in DIR before")
    s.add_argument(
        "--duration", type=float, metavar="S", help="the desired table's duration (s; default the scenario's)"
    )
    r = verb("ros2", None)
    sub = r.add_subparsers(dest="ros2_command", required=True, metavar="NODE")

    def node(name: str, func, help: str, description: str, example: str, codes: str) -> argparse.ArgumentParser:
        s = sub.add_parser(
            name,
            help=help,
            description=description,
            epilog=f"example:\n  {example}\n\n{codes}",
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        s.set_defaults(func=func)
        return s

    a = node(
        "agent",
        cmd_ros2_agent,
        "one arm's controller node, its law from a bundle",
        "One arm's controller as an rclpy node: NS/joint_states in, NS/effort_controller/commands out "
        "(the bundle's compiled law; time counted in control ticks from the first message).",
        "coopmanip export-bundle paper-exp-adaptive --agent 0 -o b0 && coopmanip ros2 agent b0",
        AGENT_EXIT_CODES,
    )
    a.add_argument("bundle", metavar="BUNDLE_DIR", help="an agent bundle (coopmanip export-bundle)")
    a.add_argument("--ns", metavar="NS", help="the node's namespace (default /agent<i>, i the bundle's agent)")
    p = node(
        "sim",
        cmd_ros2_sim,
        "the exact plant as a node, in lockstep with agent nodes started elsewhere",
        "The compiled plant as a ROS 2 node: /clock, NS/joint_states per arm; it waits for every "
        "agent's command each tick (reliable QoS) and writes results.h5 and metrics.json as run does "
        '(transport = "ros2"). The ROS_DOMAIN_ID of the environment.',
        "coopmanip ros2 sim paper-exp-adaptive --out out/sim --duration 0.5",
        EXIT_CODES,
    )
    _add_plant_options(p, many=False)
    q = node(
        "run",
        cmd_ros2_run,
        "the plant and one agent process per arm on a domain of their own, cleaned up on exit",
        "The plant node and one `coopmanip ros2 agent` process per arm (bundles exported for the "
        "run), on a free ROS_DOMAIN_ID with discovery on localhost; every child is ended on exit, error, Ctrl-C "
        "or SIGTERM. The same results.h5 as `coopmanip run` (docs/ros2.md).",
        "coopmanip ros2 run paper-exp-adaptive --out out/ros2 --duration 0.5",
        EXIT_CODES,
    )
    _add_plant_options(q, many=True)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="coopmanip",
        description="Decentralized cooperative manipulation (Verginis et al.)",
        epilog=EXIT_CODES + "\n\n`coopmanip VERB --help` shows each verb's options and an example.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"coopmanip {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress details; tracebacks of internal errors")
    # -v is accepted after the verb too (SUPPRESS: the verb's parser must not reset the main one's value).
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    sub = p.add_subparsers(dest="command", required=True, metavar="VERB")

    def verb(name: str, func, exit_codes: bool = False) -> argparse.ArgumentParser:
        desc, examples = VERBS[name]
        epilog = "example:\n" + "\n".join(f"  {e}" for e in examples)
        if exit_codes:
            epilog += "\n\n" + EXIT_CODES
        s = sub.add_parser(
            name,
            parents=[common],
            help=desc,
            description=desc[0].upper() + desc[1:] + ".",
            epilog=epilog,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        s.set_defaults(func=func)
        return s

    _add_run_verbs(verb)
    _add_study_verbs(verb)
    _add_scene_verbs(verb)
    _add_ros2_verbs(verb)
    s = verb("clean", cmd_clean)
    s.add_argument("folder", metavar="DIR", help="the --out folder of the killed run")
    verb("demo", _demo)
    return p


def _on_sigterm(signum, frame) -> None:
    raise KeyboardInterrupt  # SIGTERM ends a command as Ctrl-C does: a run keeps what it simulated


def _environment_fault(e: BaseException) -> str | None:
    """The one-line message of an environment fault (:func:`~coopmanip.io.outputs.environment_fault`)
    anywhere in ``e``'s chain of causes, or None (a bug)."""
    from .io.outputs import environment_fault

    seen: set[int] = set()
    cur: BaseException | None = e
    while cur is not None and id(cur) not in seen:
        seen.add(id(cur))
        msg = environment_fault(cur)
        if msg is not None:
            return msg
        cur = cur.__cause__ or cur.__context__
    return None


def _quiet_stdout() -> None:
    """After a closed pipe: stdout to devnull, so that the interpreter's final flush does not fail
    again (the Python docs' recipe, signal module, "Note on SIGPIPE")."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())


def main(argv: list[str] | None = None) -> int:
    """The ``coopmanip`` command; returns the exit status (see ``EXIT_CODES``)."""
    try:
        return _main(argv)
    except BrokenPipeError:  # the reader went away (`coopmanip list | head -1`): stop quietly
        _quiet_stdout()
        return 0


def _main(argv: list[str] | None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit:
        sys.stdout.flush()  # --help into a closed pipe fails here, inside main's handler
        raise
    # The CLI prints every event itself; library log records show only with --verbose.
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.CRITICAL, format="%(levelname)s %(name)s: %(message)s"
    )
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if in_main else None
    try:
        code = args.func(args)
        sys.stdout.flush()  # a closed pipe shows here, not at exit
        return code
    except BrokenPipeError:
        raise  # to main
    except InputError as e:
        for problem in e.problems:  # every problem the library found, one line each
            _err(problem)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("coopmanip: interrupted; nothing was written", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:
        fault = _environment_fault(e)
        if fault is not None:  # a full disk, a read-only folder, ...: not a bug
            if args.verbose:
                traceback.print_exc()
            return _err(fault)
        if args.verbose:
            traceback.print_exc()
        print(
            f"coopmanip: internal error: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''} "
            "(a bug; please report it with the output of -v)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
