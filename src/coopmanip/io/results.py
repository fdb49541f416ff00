"""The result of a run and its HDF5 file format (public; see docs/results.md).

Layout (T samples, N agents, SI units, world frame, twists and wrenches
``[linear; angular]``, quaternions ``[w, x, y, z]``)::

    /time                      (T,)      s
    /object/position           (T, 3)    m
    /object/quat_wxyz          (T, 4)
    /object/twist              (T, 6)    [m/s; rad/s]
    /desired/position, /desired/quat_wxyz, /desired/twist
    /agents/<i>/q, /dq         (T, n_i)  rad, rad/s
    /agents/<i>/tau_cmd        (T, n_i)  N m, commanded (before saturation)
    /agents/<i>/tau            (T, n_i)  N m, applied (saturated; zero after a failure)
    /agents/<i>/wrench         (T, 6)    the paper's f_i: wrench of agent i on the
                                         object, referred to the grasp point E_i
    /agents/<i>/controller/<name>  (T, ...) controller internals
    /internal_wrench           (T, 6N)   (I - G_M^+ G^T) f, the internal part of the
                                         stacked grasp wrenches for the run's distribution
    /constraint_residual       (T,)      worst grasp error max(|dp| [m], |dR| [rad])

Root attributes: ``scenario`` (resolved scenario text), ``coopmanip_version``,
``pin_version``, ``created`` (ISO 8601 UTC), ``status`` (``completed``,
``stopped`` or ``diverged``), ``events`` (JSON list of events). Each
``/agents/<i>`` has attributes ``robot``, ``ee_frame``, ``base_position``,
``base_quat_wxyz``, ``grasp_position``, ``grasp_quat_wxyz`` (the pose X_EO),
``torque_limit`` (the run's saturation) and ``urdf_effort_limit``.
Files are written to a temporary name in the same folder and renamed, so a
reader never sees a half-written file.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .outputs import atomic_write

__all__ = ["Event", "AgentRecord", "SimulationResult"]


@dataclass(frozen=True)
class Event:
    """Something the run reports: a failure, a funnel left, drift, a NaN.

    ``kind`` is a short tag (``agent_failure``, ``controller_stop``,
    ``constraint_drift``, ``non_finite``, ...); ``agent`` is -1 when not tied
    to one agent; ``value`` the offending number when there is one (else None);
    ``quantity`` what it measures (e.g. ``e_s[yaw]`` for a funnel ratio).
    """

    time: float
    kind: str
    message: str
    agent: int = -1
    value: float | None = None
    quantity: str = ""

    def to_dict(self) -> dict:
        return {
            "time": self.time,
            "kind": self.kind,
            "message": self.message,
            "agent": self.agent,
            "value": self.value,
            "quantity": self.quantity,
        }

    @staticmethod
    def from_dict(d: dict) -> Event:
        return Event(d["time"], d["kind"], d["message"], d.get("agent", -1), d.get("value"), d.get("quantity", ""))


@dataclass
class AgentRecord:
    """Per-agent logs (T rows) and descriptive attributes."""

    q: np.ndarray
    dq: np.ndarray
    tau_cmd: np.ndarray
    tau: np.ndarray
    wrench: np.ndarray
    controller: dict[str, np.ndarray] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)


@dataclass
class SimulationResult:
    """One run: arrays in the HDF5 layout above, plus events and metadata."""

    time: np.ndarray
    object_position: np.ndarray
    object_quat_wxyz: np.ndarray
    object_twist: np.ndarray
    desired_position: np.ndarray
    desired_quat_wxyz: np.ndarray
    desired_twist: np.ndarray
    agents: list[AgentRecord]
    internal_wrench: np.ndarray
    constraint_residual: np.ndarray
    status: str = "completed"
    events: list[Event] = field(default_factory=list)
    scenario: str = ""
    attrs: dict[str, Any] = field(default_factory=dict)

    # --- persistence ---------------------------------------------------------

    def save(self, path: str | os.PathLike) -> Path:
        """Write the HDF5 file atomically (:func:`~coopmanip.io.outputs.atomic_write`)."""
        import h5py
        import pinocchio as pin

        from .. import __version__

        path = Path(path)
        with atomic_write(path) as tmp:
            with h5py.File(tmp, "w") as f:
                f.attrs["scenario"] = self.scenario
                f.attrs["coopmanip_version"] = __version__
                f.attrs["pin_version"] = pin.__version__
                f.attrs["created"] = self.attrs.get("created", _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"))
                f.attrs["status"] = self.status
                f.attrs["events"] = json.dumps([e.to_dict() for e in self.events])
                for k, v in self.attrs.items():
                    if k not in ("created",):
                        f.attrs[k] = v
                f["time"] = self.time
                f["object/position"] = self.object_position
                f["object/quat_wxyz"] = self.object_quat_wxyz
                f["object/twist"] = self.object_twist
                f["desired/position"] = self.desired_position
                f["desired/quat_wxyz"] = self.desired_quat_wxyz
                f["desired/twist"] = self.desired_twist
                f["internal_wrench"] = self.internal_wrench
                f["constraint_residual"] = self.constraint_residual
                for i, a in enumerate(self.agents):
                    g = f.create_group(f"agents/{i}")
                    for name in ("q", "dq", "tau_cmd", "tau", "wrench"):
                        g[name] = getattr(a, name)
                    for k, v in a.attrs.items():
                        g.attrs[k] = v
                    for k, v in a.controller.items():
                        g[f"controller/{k}"] = v
        return path

    @staticmethod
    def load(path: str | os.PathLike) -> SimulationResult:
        import h5py

        with h5py.File(path, "r") as f:
            n = len(f["agents"]) if "agents" in f else 0
            agents = []
            for i in range(n):
                g = f[f"agents/{i}"]
                ctrl = {k: g[f"controller/{k}"][()] for k in g["controller"]} if "controller" in g else {}
                agents.append(
                    AgentRecord(
                        g["q"][()],
                        g["dq"][()],
                        g["tau_cmd"][()],
                        g["tau"][()],
                        g["wrench"][()],
                        ctrl,
                        {k: _plain(v) for k, v in g.attrs.items()},
                    )
                )
            reserved = {"scenario", "status", "events"}
            attrs = {k: _plain(v) for k, v in f.attrs.items() if k not in reserved}
            return SimulationResult(
                f["time"][()],
                f["object/position"][()],
                f["object/quat_wxyz"][()],
                f["object/twist"][()],
                f["desired/position"][()],
                f["desired/quat_wxyz"][()],
                f["desired/twist"][()],
                agents,
                f["internal_wrench"][()],
                f["constraint_residual"][()],
                str(f.attrs["status"]),
                [Event.from_dict(e) for e in json.loads(f.attrs["events"])],
                str(f.attrs["scenario"]),
                attrs,
            )

    # --- views ---------------------------------------------------------------

    @property
    def n_agents(self) -> int:
        return len(self.agents)

    def events_of(self, kind: str) -> list[Event]:
        return [e for e in self.events if e.kind == kind]


def _plain(v):
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v
