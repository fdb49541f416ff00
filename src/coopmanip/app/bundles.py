"""``coopmanip export-bundle``: one agent of a scenario as an agent bundle (its compiled law in a folder).

The bundle is what :func:`coopmanip.sim.compiled.export_agent_bundle` writes (format:
``core/include/coopmanip/agent_bundle.hpp``), built from the agent's controller exactly as
``coopmanip run`` builds it, with the run's grid (plant step ``dt`` and ``control_every``), so
that a loop outside coopmanip (``coopmanip ros2 agent``, ``realtime_agent``, a user's C++
ros2_control plugin) steps the identical law at the identical times. The folder is staged and
moved into place whole (:mod:`coopmanip.io.outputs`); what a bundle cannot hold is refused in
one line before anything is written.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from ..io.outputs import commit_output, discard_output, prepare_output
from .build import RunSetup, build_run
from .run import with_duration
from .scenario import Scenario

__all__ = ["BundleExport", "export_bundle", "bundle_refusal", "write_bundle"]


@dataclass(frozen=True)
class BundleExport:
    """One written bundle: its folder, the agent, its law, arm and joints, and its grid."""

    directory: Path
    agent: int
    law: str
    arm: str
    joints: tuple[str, ...]
    control_period: float  # s
    dt: float  # s, the plant step of the run it was exported from
    control_every: int
    t_end: float  # s, the last control instant its desired table covers


def bundle_refusal(rs: RunSetup) -> str | None:
    """Why ``rs``'s agents cannot be exported as bundles (one line naming the field), or ``None``."""
    from ..sim.compiled import available
    from ..sim.compiled.laws import no_compiled_form

    sim = rs.config
    if sim.control == "continuous":
        return (
            'simulation.control = "continuous": a bundle is stepped on a control grid; '
            'give control = "sampled" and a control_rate'
        )
    ok, why = available()
    if not ok:
        from ..sim.compiled import MISSING_HINT

        return f"a bundle holds a compiled law, and the compiled core is unavailable ({why}); {MISSING_HINT}"
    why = no_compiled_form(rs.controllers[0])
    if why:
        kind = rs.scenario.controller.kind
        return (
            f'controller.kind = "{kind}": {why} has no compiled form, and a bundle holds a compiled law '
            "(a built-in law with a C++ twin: docs/extending.md, route 2)"
        )
    return None


def write_bundle(rs: RunSetup, agent: int, directory: str | Path) -> Path:
    """Agent ``agent``'s bundle of the built run ``rs`` into ``directory`` (created, files replaced;
    no staging), with the run's grid; what a bundle cannot hold is an :class:`InputError`."""
    from ..sim.compiled import export_agent_bundle

    why = bundle_refusal(rs)
    if why:
        raise InputError(why)
    cfg = rs.config
    return export_agent_bundle(
        rs.controllers[agent],
        directory,
        cfg.control_period,
        _t_end(rs),
        dt=cfg.dt,
        control_every=cfg.control_every,
    )


def _t_end(rs: RunSetup) -> float:
    """The last control instant of the run is at most here (s; as the compiled loop tabulates)."""
    return max(rs.config.n_steps - 1, 0) * rs.config.dt


def export_bundle(
    scenario: Scenario,
    agent: int,
    out: str | Path,
    *,
    text: str = "",
    duration: float | None = None,
    overwrite: bool = False,
    folder: str | Path | None = None,
) -> BundleExport:
    """Write agent ``agent``'s bundle of ``scenario`` into ``out`` (a folder: ``model.txt``,
    ``agent.txt``), its desired table covering the scenario's duration (or ``duration``, s).

    Refused (:class:`~coopmanip.errors.InputError`, one line, nothing written): an agent index
    out of range, continuous-time control, a law without a compiled twin (``kind = "custom"``),
    a missing compiled core; ``out`` as :func:`~coopmanip.io.outputs.prepare_output` refuses it.
    """
    scn = with_duration(scenario, duration)
    n = len(scn.arms)
    if not 0 <= agent < n:
        raise InputError(f"--agent {agent}: the scenario has {n} arms; give an index from 0 to {n - 1}")
    rs = build_run(scn, text, Path(folder) if folder is not None else None)
    why = bundle_refusal(rs)
    if why:
        raise InputError(why)
    staging = prepare_output(out, overwrite=overwrite, option="-o")
    try:
        write_bundle(rs, agent, staging.path)
        commit_output(staging)
    except BaseException:
        discard_output(staging)
        raise
    cfg, arm = rs.config, rs.arms[agent]
    return BundleExport(
        Path(out),
        agent,
        scn.controller.kind,
        arm.name,
        tuple(arm.model.names[1:]),
        cfg.control_period,
        cfg.dt,
        cfg.control_every,
        _t_end(rs),
    )
