"""Command-line interface ``coopmanip``. The library logs; only this module prints.

Bad input (scenario, robot, grasp, funnel, output folder) ends with one line
``coopmanip: error: ...`` naming the field and the fix, exit status 2, and no
output left behind. A run that a controller stops (a funnel left) or that
diverges still writes its results, reports the event and exits with 1.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np

from . import __version__
from .outputs import BadInput, commit_output, discard_output, prepare_output

EXIT_BAD_INPUT = 2
EXIT_RUN_STOPPED = 1


def _err(msg: str) -> int:
    print(f"coopmanip: error: {msg}", file=sys.stderr)
    return EXIT_BAD_INPUT


# --- progress ------------------------------------------------------------------------


class Progress:
    """A one-line progress bar on a terminal (stderr); silent otherwise."""

    def __init__(self, label: str):
        self.label = label
        self.tty = sys.stderr.isatty()
        self.last = -1

    def __call__(self, frac: float) -> None:
        if not self.tty:
            return
        pct = int(frac * 100)
        if pct != self.last:
            self.last = pct
            bar = "#" * (pct // 4)
            print(f"\r{self.label} [{bar:<25}] {pct:3d}%", end="", file=sys.stderr, flush=True)
            if pct >= 100:
                print(file=sys.stderr)


# --- commands ------------------------------------------------------------------------


def _load(name: str):
    from .scenario import load_scenario

    return load_scenario(name)


def cmd_list(args) -> int:
    from .scenario import builtin_scenarios

    for name in builtin_scenarios():
        scn, _ = _load(name)
        print(f"{name:<24} {scn.description}")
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
    for line in rep.warnings:
        print(f"  warn  {line}")
    for line in rep.problems:
        print(f"  FAIL  {line}")


def cmd_check(args) -> int:
    from .check import check_scenario

    scn, text = _load(args.scenario)
    rep = check_scenario(scn, text)
    print(f"check {scn.name}: {'feasible' if rep.ok else 'NOT feasible'}")
    _print_check(rep)
    if not rep.ok:
        print(f"coopmanip: error: {rep.problems[0]}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return 0


def _summary(metrics: dict) -> str:
    rows = [
        ("status", metrics.get("status")),
        ("simulated / wall time", f"{metrics['sim_time_s']:.2f} s / {metrics['wall_time_s']:.1f} s"),
        ("real-time factor", f"{metrics['realtime_factor']:.3g}" if metrics.get("realtime_factor") else "-"),
    ]
    if "max_position_error_m" in metrics:
        rows += [
            ("max / steady position error", f"{metrics['max_position_error_m']:.4g} / {metrics['steady_position_error_m']:.4g} m"),
            ("max / steady orientation error",
             f"{metrics['max_orientation_error_rad']:.4g} / {metrics['steady_orientation_error_rad']:.4g} rad"),
            ("funnel ratio (pose / velocity)", f"{metrics['funnel_ratio_max']} / {metrics['velocity_funnel_ratio_max']}"),
            ("torque ratio (limit / URDF)", f"{metrics['torque_ratio_max']:.3g} / {metrics['torque_ratio_urdf_max']:.3g}"),
            ("torque peaks", ", ".join(f"{p:.1f}" for p in metrics["torque_peak_Nm"]) + " N m"),
            ("saturated fraction", f"{metrics['saturated_fraction']:.3g}"),
            ("internal wrench rms", f"{metrics['internal_wrench_rms']:.3g}"),
            ("constraint residual max", f"{metrics['constraint_residual_max']:.3g}"),
        ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{w}}  {v}" for k, v in rows)


def run_scenario(name: str, out: Path, duration: float | None = None, figures: bool = True,
                 progress: bool = True) -> tuple[dict, int]:
    """Run one scenario into ``out`` (results.h5, metrics.json, figures/). Returns (metrics, exit code)."""
    from .check import check_scenario
    from .metrics import compute_metrics
    from .sim.runner import simulate

    scn, text = _load(name)
    if duration is not None:
        if not (np.isfinite(duration) and duration > 0):
            raise BadInput(f"--duration {duration}: give a positive number of seconds")
        scn = scn.model_copy(update={"simulation": scn.simulation.model_copy(update={"duration": float(duration)})})
    staging = prepare_output(out)
    try:
        rep = check_scenario(scn, text)
        if not rep.ok:
            raise BadInput(rep.problems[0])
        for w in rep.warnings:
            print(f"coopmanip: warning: {w}", file=sys.stderr)
        rs = rep.setup
        res = simulate(rs.plant, rs.controllers, rs.q0, rs.v0, rs.config, rs.disturbances, rs.trajectory,
                       rs.distribution, text, Progress(scn.name) if progress else None)
        res.save(staging / "results.h5")
        metrics = compute_metrics(res, scn.name, scn.controller.kind, backend=scn.simulation.backend)
        (staging / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        if figures and scn.outputs.figures != "none":
            from .plots import scenario_figures

            scenario_figures(res, scn, staging / "figures", rs.true_params)
        commit_output(staging, Path(out))
    except BaseException:
        discard_output(staging)
        raise
    code = 0
    if res.status != "completed":
        for e in res.events:
            if e.kind in ("controller_stop", "non_finite", "singular_configuration"):
                print(f"coopmanip: run {res.status}: {e.message}", file=sys.stderr)
        code = EXIT_RUN_STOPPED
    return metrics, code


def cmd_run(args) -> int:
    metrics, code = run_scenario(args.scenario, Path(args.out), args.duration, not args.no_figures)
    print(f"{metrics['scenario']} ({metrics['controller']}) -> {args.out}")
    print(_summary(metrics))
    return code


def cmd_reproduce(args) -> int:
    from .report import verdict
    from .reproduce import reproduce

    def done(name: str, metrics: dict, wall: float) -> None:
        print(f"  {name:<24} {metrics['status']:<10} {wall:7.1f} s wall", flush=True)

    summary = reproduce(Path(args.out), jobs=args.jobs, duration_scale=args.duration_scale, on_done=done)
    print(f"report: {summary.report}")
    for c in summary.claims:
        print(f"  [{verdict(c.holds)[0]:>13}] {c.claim}: {c.measured}")
    return 0


def cmd_plot(args) -> int:
    from .plots import generic_figures
    from .results import SimulationResult

    path = Path(args.results)
    if not path.is_file():
        raise BadInput(f"{path}: no such results file; give the path of a results.h5 written by coopmanip run")
    try:
        res = SimulationResult.load(path)
    except (OSError, KeyError) as e:
        raise BadInput(f"{path}: not a coopmanip results file ({e}); give a results.h5 written by coopmanip run")
    out = Path(args.out) if args.out else path.parent / "figures"
    staging = prepare_output(out)
    try:
        files = generic_figures(res, staging, "result")
        commit_output(staging, out)
    except BaseException:
        discard_output(staging)
        raise
    for f in files:
        print(out / Path(f).name)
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
    print(f"UR5: {ur5.nq} joints, efforts {ur5.effort_limit} N m, X_WE(home) p = {A.ee_placement(ur5, d, q).translation}")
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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="coopmanip", description="Decentralized cooperative manipulation (Verginis et al.)")
    p.add_argument("--version", action="version", version=f"coopmanip {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the built-in scenarios").set_defaults(func=cmd_list)
    s = sub.add_parser("show", help="print a scenario (built-in name or TOML path)")
    s.add_argument("scenario")
    s.add_argument("--json", action="store_true", help="the validated scenario with every default filled in")
    s.set_defaults(func=cmd_show)
    s = sub.add_parser("check", help="feasibility check before running (exit 2 with the reasons)")
    s.add_argument("scenario")
    s.set_defaults(func=cmd_check)
    s = sub.add_parser("run", help="run a scenario: DIR/results.h5, DIR/metrics.json, DIR/figures/")
    s.add_argument("scenario")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--duration", type=float, help="override the simulated duration (s)")
    s.add_argument("--no-figures", action="store_true")
    s.set_defaults(func=cmd_run)
    s = sub.add_parser("reproduce", help="run every built-in scenario, draw the paper's figures, write report.html")
    s.add_argument("--out", required=True)
    s.add_argument("--jobs", type=int, default=2, help="parallel processes (default 2)")
    s.add_argument("--duration-scale", type=float, default=1.0, help=argparse.SUPPRESS)
    s.set_defaults(func=cmd_reproduce)
    s = sub.add_parser("plot", help="figures of a results.h5")
    s.add_argument("results")
    s.add_argument("--out", help="folder (default: figures/ beside the file)")
    s.set_defaults(func=cmd_plot)
    sub.add_parser("demo", help="print the UR5 model and a load distribution").set_defaults(func=_demo)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # The CLI prints every event itself; library log records show only with --verbose.
    logging.basicConfig(level=logging.INFO if args.verbose else logging.CRITICAL, format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except BadInput as e:
        return _err(str(e))
    except ValueError as e:
        # coopmanip's own input errors (ScenarioError, UnknownRobotError, CentroidConditionError,
        # ChainInfeasibleError, ...) are ValueErrors with one-line messages.
        return _err(str(e).splitlines()[0])
    except KeyboardInterrupt:
        return _err("interrupted; nothing was written")


if __name__ == "__main__":
    sys.exit(main())
