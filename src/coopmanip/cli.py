"""Command-line interface ``coopmanip``: parses, calls the library, prints. Only this module prints.

Exit status: 0 done; 1 a run that a controller stopped (a funnel left) or
that diverged (its results are still written, the event is printed); 2 bad
input (scenario, robot, grasp, funnel, output folder: one line
``coopmanip: error: ...`` naming the field and the fix, nothing left
behind); 3 an internal error (a bug: one line without ``-v``, the traceback
with it); 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import traceback
from pathlib import Path

import numpy as np

from . import __version__
from .errors import InputError
from .io.outputs import BadInput, commit_output, discard_output, prepare_output

EXIT_RUN_STOPPED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3
EXIT_INTERRUPTED = 130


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
    from .app.scenario import load_scenario

    return load_scenario(name)


def cmd_list(args) -> int:
    from .app.scenario import builtin_scenarios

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
    from .app.check import check_scenario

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
            (
                "max / steady position error",
                f"{metrics['max_position_error_m']:.4g} / {metrics['steady_position_error_m']:.4g} m",
            ),
            (
                "max / steady orientation error",
                f"{metrics['max_orientation_error_rad']:.4g} / {metrics['steady_orientation_error_rad']:.4g} rad",
            ),
            (
                "funnel ratio (pose / velocity)",
                f"{metrics['funnel_ratio_max']} / {metrics['velocity_funnel_ratio_max']}",
            ),
            (
                "torque ratio (limit / URDF)",
                f"{metrics['torque_ratio_max']:.3g} / {metrics['torque_ratio_urdf_max']:.3g}",
            ),
            ("torque peaks", ", ".join(f"{p:.1f}" for p in metrics["torque_peak_Nm"]) + " N m"),
            ("saturated fraction", f"{metrics['saturated_fraction']:.3g}"),
            ("internal wrench rms", f"{metrics['internal_wrench_rms']:.3g}"),
            ("constraint residual max", f"{metrics['constraint_residual_max']:.3g}"),
        ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{w}}  {v}" for k, v in rows)


def _print_stops(outcome) -> None:
    for e in outcome.stops:
        print(f"coopmanip: run {outcome.status}: {e.message}", file=sys.stderr)


def cmd_run(args) -> int:
    from .app.run import run

    scn, text = _load(args.scenario)
    outcome = run(
        scn, Path(args.out), text=text, duration=args.duration, figures=not args.no_figures, progress=Progress(scn.name)
    )
    for w in outcome.warnings:
        print(f"coopmanip: warning: {w}", file=sys.stderr)
    _print_stops(outcome)
    print(f"{outcome.scenario} ({outcome.controller}) -> {args.out}")
    print(_summary(outcome.metrics))
    return 0 if outcome.completed else EXIT_RUN_STOPPED


def cmd_reproduce(args) -> int:
    from .app.reproduce import reproduce
    from .viz.report import verdict

    def done(outcome, wall: float) -> None:
        _print_stops(outcome)
        print(f"  {outcome.scenario:<24} {outcome.status:<10} {wall:7.1f} s wall", flush=True)

    summary = reproduce(Path(args.out), jobs=args.jobs, duration_scale=args.duration_scale, on_done=done)
    print(f"report: {summary.report}")
    for c in summary.claims:
        print(f"  [{verdict(c.holds)[0]:>13}] {c.claim}: {c.measured}")
    return 0


def cmd_plot(args) -> int:
    from .io.results import SimulationResult
    from .viz.generic import generic_figures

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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="coopmanip", description="Decentralized cooperative manipulation (Verginis et al.)"
    )
    p.add_argument("--version", action="version", version=f"coopmanip {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress details; tracebacks of internal errors")
    # -v is accepted after the verb too (SUPPRESS: the verb's parser must not reset the main one's value).
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("list", parents=[common], help="list the built-in scenarios").set_defaults(func=cmd_list)
    s = sub.add_parser("show", parents=[common], help="print a scenario (built-in name or TOML path)")
    s.add_argument("scenario")
    s.add_argument("--json", action="store_true", help="the validated scenario with every default filled in")
    s.set_defaults(func=cmd_show)
    s = sub.add_parser("check", parents=[common], help="feasibility check before running (exit 2 with the reasons)")
    s.add_argument("scenario")
    s.set_defaults(func=cmd_check)
    s = sub.add_parser("run", parents=[common], help="run a scenario: DIR/results.h5, DIR/metrics.json, DIR/figures/")
    s.add_argument("scenario")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--duration", type=float, help="override the simulated duration (s)")
    s.add_argument("--no-figures", action="store_true")
    s.set_defaults(func=cmd_run)
    s = sub.add_parser(
        "reproduce", parents=[common], help="run every built-in scenario, draw the paper's figures, write report.html"
    )
    s.add_argument("--out", required=True)
    s.add_argument("--jobs", type=int, default=2, help="parallel processes (default 2)")
    s.add_argument("--duration-scale", type=float, default=1.0, help=argparse.SUPPRESS)
    s.set_defaults(func=cmd_reproduce)
    s = sub.add_parser("plot", parents=[common], help="figures of a results.h5")
    s.add_argument("results")
    s.add_argument("--out", help="folder (default: figures/ beside the file)")
    s.set_defaults(func=cmd_plot)
    sub.add_parser("demo", parents=[common], help="print the UR5 model and a load distribution").set_defaults(
        func=_demo
    )
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # The CLI prints every event itself; library log records show only with --verbose.
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.CRITICAL, format="%(levelname)s %(name)s: %(message)s"
    )
    try:
        return args.func(args)
    except InputError as e:
        return _err(str(e).splitlines()[0])
    except KeyboardInterrupt:
        print("coopmanip: interrupted; nothing was written", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:
        if args.verbose:
            traceback.print_exc()
        print(
            f"coopmanip: internal error: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''} "
            "(a bug; please report it with the output of -v)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
