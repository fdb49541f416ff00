"""What the figures read from a result: task-coordinate names and units, controller internals, joints.

Error figures show every agent's internals by default (one line style per
agent; ``agent=i`` for one): every agent computes its own copy of the
object's errors, equal up to round-off when the sensing is exact.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..io.results import SimulationResult

__all__ = [
    "ADAPTIVE_KEYS",
    "agent_label",
    "agents_with",
    "controller_internals",
    "first_agent_with",
    "joint_info",
    "pose_axes",
    "PoseAxes",
    "PPC_KEYS",
    "result_coordinates",
    "task_coordinates",
    "units_label",
]

ADAPTIVE_KEYS = ("e_p", "e_zeta", "e_vf")
PPC_KEYS = ("e_s", "rho_s", "e_v", "rho_v")

# A name in ``result.attrs["task_coordinates"]`` -> (pose symbol, unit, velocity symbol, unit).
_COORDINATES = {
    "x": ("x", "m", "v_x", "m/s"),
    "y": ("y", "m", "v_y", "m/s"),
    "z": ("z", "m", "v_z", "m/s"),
    "roll": (r"\phi", "rad", r"\omega_x", "rad/s"),
    "pitch": (r"\theta", "rad", r"\omega_y", "rad/s"),
    "yaw": (r"\psi", "rad", r"\omega_z", "rad/s"),
}


def task_coordinates(
    k: int, names: str | Sequence[str] | None = None
) -> tuple[list[str], list[str], list[str], list[str]]:
    """``(pose names, pose units, velocity names, velocity units)`` of a k-D task (names as mathtext).

    ``names``: the coordinates the simulator recorded in
    ``result.attrs["task_coordinates"]``, a comma-separated string such as
    ``"x,y,z,roll,pitch,yaw"`` or ``"x,z,pitch"`` (or a sequence of names);
    it must name k coordinates. ``x, y, z`` are positions (m, twist ``v_*`` in
    m/s), ``roll, pitch, yaw`` angles (rad, twist ``omega_x, omega_y,
    omega_z`` in rad/s); any other name is shown as given, without a unit.

    ``names=None`` (files written before the simulator recorded the
    attribute): the names are guessed from k alone: k = 6 is the spatial
    ``[x, y, z, roll, pitch, yaw]``, k = 3 the planar ``[x, z, pitch]`` (see
    :mod:`coopmanip.models.task`); other sizes get generic names ``c_j`` and no units.
    """
    if names is not None:
        parts = [
            (s.decode() if isinstance(s, bytes) else str(s)).strip()
            for s in (names.split(",") if isinstance(names, str) else names)
        ]
        if len(parts) != k:
            raise ValueError(f"task_coordinates {','.join(parts)!r} names {len(parts)} coordinates, the result has {k}")
        out: tuple[list[str], list[str], list[str], list[str]] = ([], [], [], [])
        for p in parts:
            known = _COORDINATES.get(p.lower())
            if known is None:
                word = re.sub(r"[^A-Za-z0-9]", "", p) or "c"
                known = (rf"\mathrm{{{word}}}", "-", rf"\dot{{\mathrm{{{word}}}}}", "-")
            for lst, v in zip(out, known):
                lst.append(v)
        return out
    if k == 6:
        return (
            ["x", "y", "z", r"\phi", r"\theta", r"\psi"],
            ["m"] * 3 + ["rad"] * 3,
            ["v_x", "v_y", "v_z", r"\omega_x", r"\omega_y", r"\omega_z"],
            ["m/s"] * 3 + ["rad/s"] * 3,
        )
    if k == 3:
        return ["x", "z", r"\theta"], ["m", "m", "rad"], ["v_x", "v_z", r"\omega_y"], ["m/s", "m/s", "rad/s"]
    return [f"c_{j}" for j in range(k)], ["-"] * k, [f"c_{j}" for j in range(k)], ["-"] * k


def result_coordinates(result: SimulationResult, k: int) -> tuple[list[str], list[str], list[str], list[str]]:
    """:func:`task_coordinates` of ``result``: its recorded names when present, else the guess from k."""
    return task_coordinates(k, result.attrs.get("task_coordinates"))


def units_label(units: Sequence[str]) -> str:
    u = list(dict.fromkeys(units))
    return " | ".join(u)


def controller_internals(result: SimulationResult, agent: int, keys: Sequence[str]) -> dict[str, np.ndarray]:
    """All controller internals of ``agent`` (trimmed to the time axis); refuses when ``keys`` are missing."""
    if not (0 <= agent < result.n_agents):
        raise ValueError(f"agent {agent} not in the result ({result.n_agents} agents)")
    c = result.agents[agent].controller
    missing = [k for k in keys if k not in c]
    if missing:
        raise ValueError(
            f"agent {agent}: controller internals {missing} not in the result "
            f"(has {sorted(c)}); is this the right controller?"
        )
    n = len(result.time)
    return {k: np.asarray(c[k], dtype=float)[:n] for k in c}


def first_agent_with(result: SimulationResult, keys: Sequence[str]) -> int | None:
    """Index of the first agent whose controller logged all ``keys``, else None."""
    for i, a in enumerate(result.agents):
        if all(k in a.controller for k in keys):
            return i
    return None


def agent_label(agent: int | None) -> str:
    return "all agents" if agent is None else f"agent {agent}"


def agents_with(result: SimulationResult, agent: int | None, keys) -> list[int]:
    """``[agent]``, or every agent whose controller logged ``keys`` (``agent=None``); refuses none."""
    if agent is not None:
        controller_internals(result, agent, keys)  # refuses a missing agent or internals
        return [agent]
    idx = [i for i, a in enumerate(result.agents) if all(k in a.controller for k in keys)]
    if not idx:
        controller_internals(result, 0, keys)  # the same message as for one agent
    return idx


_NO_LIMIT = 1e30  # Pinocchio writes +-max float for a joint without position limits


def joint_info(result: SimulationResult, agent: int) -> tuple[list[str], np.ndarray, np.ndarray]:
    """``(names, lower, upper)`` of an agent's joints: URDF names (``joint j`` when the result has
    none) and position limits (rad or m; NaN where the joint has none or the result does not say)."""
    a = result.agents[agent]
    n = np.asarray(a.q).shape[1]
    raw = a.attrs.get("joint_names")
    names = [s.strip() for s in raw.split(",")] if isinstance(raw, str) and raw else []
    if len(names) != n:
        names = [f"joint {j + 1}" for j in range(n)]

    def limit(key: str) -> np.ndarray:
        v = a.attrs.get(key)
        v = np.full(n, np.nan) if v is None else np.asarray(v, dtype=float).ravel()
        if v.shape != (n,):
            return np.full(n, np.nan)
        return np.where(np.isfinite(v) & (np.abs(v) < _NO_LIMIT), v, np.nan)

    lo, hi = limit("position_lower"), limit("position_upper")
    bad = ~(hi > lo)
    lo[bad], hi[bad] = np.nan, np.nan
    return names, lo, hi


@dataclass(frozen=True)
class PoseAxes:
    """The world axes a run's task moves the object along (``positions``: 0, 1, 2 for x, y, z) and
    turns it about (``angles``: 0, 1, 2 for roll, pitch, yaw; for wrenches, the moment axes)."""

    positions: tuple[int, ...] = (0, 1, 2)
    angles: tuple[int, ...] = (0, 1, 2)


def pose_axes(result: SimulationResult) -> PoseAxes:
    """The pose coordinates of ``result.attrs["task_coordinates"]`` (a planar run's ``x, z, pitch``:
    positions x and z, the angle pitch about y); all six when the attribute is missing or names a
    coordinate that is not a world axis. Figures draw only these: the others stay exactly constant
    (a planar chain cannot leave its plane)."""
    names = result.attrs.get("task_coordinates")
    if not names:
        return PoseAxes()
    parts = [(s.decode() if isinstance(s, bytes) else str(s)).strip().lower() for s in str(names).split(",")]
    pos = tuple(i for i, n in enumerate(("x", "y", "z")) if n in parts)
    ang = tuple(i for i, n in enumerate(("roll", "pitch", "yaw")) if n in parts)
    if len(pos) + len(ang) != len(parts):
        return PoseAxes()
    return PoseAxes(pos, ang)
