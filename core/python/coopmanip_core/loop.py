"""The whole sampled-data loop in C++ (mirror of ``coopmanip.sim.runner.simulate``).

:class:`Loop` holds the immutable ``LoopModel`` (plant, one compiled law per agent, the
run's settings) and the ``LoopData`` (state, the laws' state, held torques, sensor delay
buffers, preallocated logs, events) of :mod:`coopmanip_core._loop`. ``run(n)`` advances at
most ``n`` integration steps with the GIL released and returns whether the run has ended,
so a caller can run it in chunks (progress, Ctrl-C between chunks).

Everything random or offline is computed in Python and handed over: the sensor noise
(:meth:`Loop.set_noise`, drawn with the ``Sensors`` generator in its order), the desired
trajectory (the laws' tables, :mod:`coopmanip_core.agents`), the disturbances' frequencies
and phases (a :class:`coopmanip_core.Forcing`) and the distribution matrix at ``R = I``.
Building one from coopmanip's own objects: ``coopmanip.sim.compiled.simulate_compiled``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from . import _loop
from ._core import Forcing, PlantModel
from ._loop import LoopData, LoopEvent, LoopModel  # noqa: F401

__all__ = ["Loop", "LoopData", "LoopEvent", "LoopModel"]


class Loop:
    """One run of the sampled-data loop, in C++.

    ``plant``: a :class:`coopmanip_core.PlantModel`; ``laws``: one law of
    :mod:`coopmanip_core._laws` per agent (e.g. ``CompiledController.law``), copied;
    ``q0``, ``v0``: the plant state at ``t = 0``. Settings as ``SimulationConfig`` resolves
    them: ``dt`` (s), ``control_every`` (steps per control period), ``n_steps``, ``scheme``,
    ``project``, ``saturate``, ``torque_limits`` (one array per agent, N m), ``log_every``,
    ``log_dense_until`` (s), ``drift_tolerance`` (m or rad), ``failures``
    (``(time, agent, "limp" | "release")``, in time order), ``disturbances`` (a
    :class:`coopmanip_core.Forcing` with the paper's disturbances, or ``None``),
    ``distribution0`` (``G_M^+`` at ``R = I``, 6N x 6: the logged internal wrench),
    ``noise_q`` / ``noise_dq`` (the sensors add the noise given by :meth:`set_noise`),
    ``encoder_resolution`` (rad), ``delay_samples`` (0 or 1); ``continuous``: the laws at
    every stage of Dormand-Prince 5(4) under ``rtol``, ``atol`` (``dt`` the logging grid,
    ``n_steps`` its intervals; coopmanip.sim.continuous). ``external``: the agents run
    elsewhere (coopmanip.ros2): :meth:`run` pauses at every control instant with
    :attr:`awaiting` set, :meth:`readings` gives what each agent's sensors read, and
    :meth:`set_command` / :meth:`stop_by_agent` / :meth:`abort_run` answer before the next
    :meth:`run` (``laws`` then only give the layout of each agent's outputs).
    """

    def __init__(
        self,
        plant: PlantModel,
        laws: Sequence,
        q0: np.ndarray,
        v0: np.ndarray,
        *,
        dt: float,
        control_every: int,
        n_steps: int,
        torque_limits: Sequence[np.ndarray],
        distribution0: np.ndarray,
        scheme: str = "rk4",
        project: bool = True,
        saturate: bool = True,
        log_every: int = 1,
        log_dense_until: float = 0.0,
        drift_tolerance: float = 1e-6,
        failures: Sequence[tuple[float, int, str]] = (),
        disturbances: Forcing | None = None,
        noise_q: bool = False,
        noise_dq: bool = False,
        encoder_resolution: float = 0.0,
        delay_samples: int = 0,
        continuous: bool = False,
        rtol: float = 1e-6,
        atol: float = 1e-8,
        external: bool = False,
    ):
        if disturbances is None:
            disturbances = Forcing(np.zeros(plant.nv))
        self.model = LoopModel(
            plant,
            list(laws),
            disturbances,
            np.asarray(distribution0, dtype=float),
            dt=float(dt),
            control_every=int(control_every),
            n_steps=int(n_steps),
            scheme=str(scheme),
            project=bool(project),
            saturate=bool(saturate),
            torque_limits=[np.asarray(t, dtype=float) for t in torque_limits],
            log_every=int(log_every),
            log_dense_until=float(log_dense_until),
            drift_tolerance=float(drift_tolerance),
            failures=[(float(t), int(a), str(m)) for t, a, m in failures],
            noise_q=bool(noise_q),
            noise_dq=bool(noise_dq),
            encoder_resolution=float(encoder_resolution),
            delay_samples=int(delay_samples),
            continuous=bool(continuous),
            rtol=float(rtol),
            atol=float(atol),
            external=bool(external),
        )
        self.data = LoopData(self.model, np.asarray(q0, dtype=float), np.asarray(v0, dtype=float))

    # --- running --------------------------------------------------------------------------

    def run(self, n_steps: int) -> bool:
        """Advance at most ``n_steps`` integration steps (GIL released); True when the run ended.

        The logs grow here, before the steps (:meth:`reserve`): a long run allocates as it goes,
        in bounded pieces between chunks, never all at once."""
        _loop.reserve(self.model, self.data, int(n_steps))
        return _loop.run(self.model, self.data, int(n_steps))

    def reserve(self, n_steps: int) -> int:
        """Room in the logs for what the next ``n_steps`` steps may log; returns the rows reserved."""
        return _loop.reserve(self.model, self.data, int(n_steps))

    def set_noise(self, first: int, rows: np.ndarray) -> None:
        """Sensor noise for control instants ``first, first + 1, ...``: ``(n, noise_width)``,
        agent i's q noise at columns ``noise_offset[i]:+nq``, its dq noise right after."""
        _loop.set_noise(self.model, self.data, int(first), np.ascontiguousarray(rows, dtype=float))

    # --- external agents (external=True) -----------------------------------------------

    @property
    def awaiting(self) -> bool:
        """Paused at a control instant (step :attr:`k`), waiting for the agents' commands."""
        return self.data.awaiting

    def readings(self) -> list:
        """While :attr:`awaiting`: per agent its reading ``(q, dq)`` (rad, rad/s; its sensor model
        applied), ``None`` for a failed agent."""
        return _loop.readings(self.data)

    def set_command(self, agent: int, tau_cmd: np.ndarray, outputs: np.ndarray) -> None:
        """Agent ``agent``'s command (N m) with its law's outputs (the internals in
        ``output_layouts[agent]`` order) at the pending instant."""
        _loop.set_command(
            self.model, self.data, int(agent), np.asarray(tau_cmd, dtype=float), np.asarray(outputs, dtype=float)
        )

    def stop_by_agent(self, agent: int, kind: str, message: str, time: float, value: float, quantity: str) -> None:
        """Agent ``agent``'s law stopped (a ControllerStop's fields; ``kind = "non_finite_command"``
        for a non-finite command): the run stops with the event the loop records for it."""
        _loop.stop_by_agent(
            self.model, self.data, int(agent), str(kind), str(message), float(time), float(value), str(quantity)
        )

    def abort_run(self, kind: str, message: str, agent: int = -1) -> None:
        """End the run at the pending instant with an event ``kind`` naming ``agent``."""
        _loop.abort_run(self.model, self.data, str(kind), str(message), int(agent))

    # --- state and results ----------------------------------------------------------------

    @property
    def k(self) -> int:
        """The next integration step."""
        return self.data.k

    @property
    def status(self) -> str:
        """``running``, ``completed``, ``stopped`` or ``diverged``."""
        return self.data.status

    @property
    def ended(self) -> bool:
        return self.data.ended

    @property
    def continuous_stats(self) -> dict:
        """The continuous-time integrator's work (coopmanip.sim.continuous.ContinuousStats.attrs)."""
        d, acc = self.data, self.data.steps_accepted
        nan = float("nan")
        return {
            "continuous_steps": acc,
            "continuous_rejected": d.steps_rejected,
            "continuous_evaluations": d.evaluations,
            "continuous_h_min": d.h_min if acc else nan,
            "continuous_h_max": d.h_max if acc else nan,
        }

    @property
    def events(self) -> list[LoopEvent]:
        return self.data.events

    @property
    def n_steps(self) -> int:
        return self.model.n_steps

    @property
    def noise_width(self) -> int:
        return self.model.noise_width

    @property
    def noise_offset(self) -> list[int]:
        return list(self.model.noise_offset)

    @property
    def output_layouts(self) -> list[list[tuple[str, int]]]:
        """Per agent: ``[(name, size)]`` of its law's internals (the logged controller internals)."""
        return [list(map(tuple, lay)) for lay in self.data.output_layouts]

    def logs(self) -> dict:
        """The rows logged so far (new arrays): ``time``, ``position``, ``quat_wxyz``, ``twist``,
        ``internal_wrench``, ``constraint_residual`` and per agent (``agents``) ``q``, ``dq``,
        ``tau_cmd``, ``tau``, ``wrench`` and ``controller`` (name -> (T, size), NaN before the
        agent's first command; empty when no logged row has its internals, as the recorder)."""
        out = _loop.logs(self.data)
        for a, layout in zip(out["agents"], self.output_layouts):
            X = a.pop("internals")
            ctrl, off = {}, 0
            if a.pop("has_controller"):
                for name, n in layout:
                    ctrl[name] = np.ascontiguousarray(X[:, off : off + n])
                    off += n
            a["controller"] = ctrl
        return out
