"""The dispatcher: which figure family a scenario's ``outputs.figures`` asks for, drawn into a folder."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..control.laws import family_of
from ..io.results import SimulationResult
from .adaptive import adaptation_figure, adaptive_figures
from .data import ADAPTIVE_KEYS, PPC_KEYS, first_agent_with
from .experiment import experiment_figures
from .generic import generic_figures, state_figures
from .ppc import ppc_figures

__all__ = ["FIGURE_FAMILIES", "scenario_figures"]

log = logging.getLogger(__name__)

#: The values of a scenario's ``outputs.figures``.
FIGURE_FAMILIES = ("auto", "adaptive", "ppc", "experiment", "generic", "none")


def scenario_figures(
    result: SimulationResult,
    outdir: str | os.PathLike,
    *,
    name: str,
    family: str = "auto",
    controller: str | None = None,
    true_params: Mapping[str, Any] | None = None,
) -> list[Path]:
    """The figure set a scenario asks for, written to ``outdir`` as ``<name>_<figure>.{png,pdf}``.

    ``family``: the scenario's ``outputs.figures``, one of
    :data:`FIGURE_FAMILIES`; ``controller``: its controller kind. ``"auto"``
    picks from ``controller`` (adaptive, ppc, else generic); ``"experiment"``
    draws :func:`~coopmanip.viz.experiment.experiment_figures` for that
    controller; ``"none"`` draws nothing. ``true_params`` (see
    :func:`~coopmanip.viz.adaptive.make_adaptive_figures`) is used by the
    adaptive sets; when its shapes do not fit the estimates, the estimates'
    norms are drawn instead (with a warning). The comparison with another run
    (``outputs.compare_with``) needs both results and is drawn by the caller
    with :func:`~coopmanip.viz.ppc.ppc_figures` (``earlier=``). When the
    result lacks the internals of the requested set (another controller), the
    generic set is drawn. Every set but ``"none"`` includes the state figures
    (:func:`~coopmanip.viz.generic.make_state_figures`: ``pose``,
    ``internal_wrench``, ``joints``). An unknown ``family`` raises ValueError
    (the scenario schema already restricts it, so this is a programming error).
    """
    if family not in FIGURE_FAMILIES:
        raise ValueError(f"figure family {family!r}: expected one of {', '.join(FIGURE_FAMILIES)}")
    want = family
    if want == "none":
        return []
    law = family_of(controller) if controller is not None else "other"  # a variant draws its law's figures
    if want == "auto":
        want = law if law in ("adaptive", "ppc") else "generic"
    needs = {
        "adaptive": ADAPTIVE_KEYS,
        "ppc": PPC_KEYS,
        "experiment": (ADAPTIVE_KEYS if law == "adaptive" else PPC_KEYS if law == "ppc" else None),
    }
    if want in needs:
        keys = needs[want]
        if keys is None or first_agent_with(result, keys) is None:
            log.warning(
                "%s: figures %r need controller internals the result does not have; drawing the generic set",
                name,
                want,
            )
            want = "generic"
    if want in ("adaptive", "experiment") and true_params:
        try:
            adaptation_figure(result, true_params, "", want == "experiment")
        except ValueError as e:  # truth of another shape than the estimates: plot the estimates' norms
            log.warning("%s: true parameters not usable (%s); plotting the estimates' norms", name, e)
            true_params = None
    if want == "generic":
        return generic_figures(result, outdir, name)
    if want == "adaptive":
        files = adaptive_figures(result, outdir, name, true_params=true_params or None)
    elif want == "ppc":
        files = ppc_figures(result, outdir, name)
    else:
        assert controller is not None  # needs["experiment"] is None without a controller: drawn as generic
        files = experiment_figures(result, outdir, name, law, true_params=true_params or None)
    return files + state_figures(result, outdir, name)
