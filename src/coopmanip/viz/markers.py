"""Event markers on time plots: why a run stopped, when an agent failed.

Every time axes of every figure (x label ``time t [s]``, not a zoom inset)
gets, per event of the result with a finite time, a vertical line at the
event time (s) and a short rotated label at the top of the axes:

* a stop (``controller_stop``, ``non_finite``, ``singular_configuration``,
  or any other kind that ends a run): solid red, gid ``"stop"``;
* an agent failure (``agent_failure``): dashed orange, gid ``"failure"``,
  labelled with the agent and its failure mode;
* anything else (``constraint_drift``, ...): dotted grey, gid ``"event"``.

Labels have gid ``"event_label"``. The lines carry no legend label; the text
says what they are.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.transforms import offset_copy

from ..io.results import Event
from ..sim.events import CONTINUING

__all__: list[str] = []

TIME_LABEL = "time t [s]"
_MARKED = "_coopmanip_events_marked"
_MAX_LABELS = 6  # per axes; further events get a line only
_NOT_STOPS = CONTINUING
_STYLE = {
    "stop": {"color": "tab:red", "ls": "-", "lw": 1.1},
    "failure": {"color": "tab:orange", "ls": "--", "lw": 1.1},
    "event": {"color": "0.45", "ls": ":", "lw": 0.9},
}


def marker_kind(e: Event) -> str:
    """``"failure"``, ``"event"`` (drift: the run goes on) or ``"stop"``."""
    if e.kind == "agent_failure":
        return "failure"
    if e.kind in _NOT_STOPS:
        return "event"
    return "stop"


def marker_text(e: Event) -> str:
    """The label of an event's line: what happened, to which agent, when (s)."""
    who = f" agent {e.agent}" if e.agent >= 0 else ""
    if e.kind == "agent_failure":
        m = re.search(r"\((limp|release)\)", e.message)
        what = f"agent {e.agent} fails" + (f" ({m.group(1)})" if m else "")
    elif marker_kind(e) == "stop":
        # Short enough to fit beside the line on a small panel.
        cause = e.quantity or e.kind.replace("_", " ")
        what = f"stop:{who} ({cause})"
    else:
        what = e.kind.replace("_", " ")
    return f"{what}, {e.time:.3g} s"


def is_time_axes(ax) -> bool:
    return ax.get_visible() and ax.get_xlabel() == TIME_LABEL and ax.get_gid() != "zoom_inset"


def mark_axes(ax, events: Sequence[Event]) -> None:
    """Draw the event lines and labels on one time axes (once: a second call does nothing)."""
    if getattr(ax, _MARKED, False):
        return
    setattr(ax, _MARKED, True)
    shown = 0
    for e in events:
        if not np.isfinite(e.time):
            continue
        kind = marker_kind(e)
        ax.axvline(e.time, gid=kind, zorder=3, **_STYLE[kind])
        if shown < _MAX_LABELS:
            ax.text(
                e.time,
                0.98,
                marker_text(e),
                transform=offset_copy(ax.get_xaxis_transform(), fig=ax.figure, x=-2.0, units="points"),
                rotation=90,
                ha="right",
                va="top",
                fontsize=6.5,
                color=_STYLE[kind]["color"],
                gid="event_label",
                clip_on=False,
            )
            shown += 1


def mark_figure(fig: Figure, events: Sequence[Event]) -> Figure:
    """:func:`mark_axes` on every time axes of ``fig`` not marked yet; returns ``fig``."""
    for ax in fig.axes:
        if is_time_axes(ax):
            mark_axes(ax, events)
    return fig
