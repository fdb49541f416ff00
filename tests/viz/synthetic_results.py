"""Small synthetic results for the figure tests: known internals, events, joint limits; no simulation."""

from __future__ import annotations

import numpy as np

from coopmanip.io.results import AgentRecord, Event, SimulationResult

STOP_T, FAIL_T = 1.7, 1.0


def make_result(kind="ppc", n_agents=3, k=3, T=240, duration=2.0, stopped=True, seed=0) -> SimulationResult:
    """``kind``: "adaptive" or "ppc" internals, per agent slightly different (so each agent's line is its own).

    ``stopped``: the run ends with a controller stop at ``STOP_T`` s (agent 0)
    after agent 1 failed (release) at ``FAIL_T`` s; the planned duration is
    ``duration`` + 1 s, so the steady window was never reached.
    """
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, duration, T)
    n = 3
    agents = []
    for i in range(n_agents):
        d = np.exp(-t)[:, None] * (1.0 + 0.1 * i)
        if kind == "adaptive":
            half = 1e-3 * np.exp(-t) * (1 + 0.1 * i)  # scalar quaternion part within 1e-6 of 1: an offset axis
            c = {
                "e_p": 0.05 * d * np.array([1.0, 0.0, -0.5]),
                "e_zeta": np.column_stack((np.cos(half), np.zeros(T), np.sin(half), np.zeros(T))),
                "e_vf": 0.1 * d * np.sin(np.outer(t, np.arange(1, k + 1))),
                "theta_hat": 1.0 + 0.1 * d * np.ones((T, 10)),
                "theta_O_hat": 2.0 + 0.2 * d * np.ones((T, 10)),
            }
        else:
            rho_s = 0.1 * np.exp(-0.5 * t)[:, None] * np.ones(k) + 0.02
            rho_v = np.exp(-0.5 * t)[:, None] * np.ones(k) + 0.05
            c = {
                "e_s": 0.6 * rho_s * np.cos(np.outer(t, np.ones(k)) + np.arange(k) + 0.2 * i),
                "rho_s": rho_s,
                "e_v": -0.5 * rho_v * np.sin(3 * np.outer(t, np.ones(k)) + 0.2 * i),
                "rho_v": rho_v,
            }
        q = 0.3 * np.sin(np.outer(t, np.ones(n)) + i) + np.arange(n) * 0.2
        tau = np.sin(np.outer(t, np.arange(1, n + 1)) + i)
        agents.append(
            AgentRecord(
                q,
                np.gradient(q, t, axis=0),
                tau,
                tau,
                rng.normal(size=(T, 6)),
                c,
                {
                    "robot": "synthetic",
                    "torque_limit": np.full(n, 3.0),
                    "urdf_effort_limit": np.full(n, 3.0),
                    "joint_names": ",".join(f"j{i}_{j}" for j in range(n)),
                    "position_lower": np.array([-1.0, -2.0, -1.79e308]),  # joint 3 unlimited
                    "position_upper": np.array([1.0, 2.0, 1.79e308]),
                },
            )
        )
    p = np.column_stack((0.3 + 0.01 * np.sin(t), np.zeros(T), 0.15 + 0.01 * np.cos(t)))
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (T, 1))
    events = (
        [
            Event(FAIL_T, "agent_failure", f"agent 1 failed (release) at t = {FAIL_T:.4f} s", 1),
            Event(STOP_T, "controller_stop", "agent 0: e_v[z] left its funnel", 0, 1.2, "e_v[z]"),
        ]
        if stopped
        else []
    )
    return SimulationResult(
        t,
        p,
        quat,
        np.zeros((T, 6)),
        p + 0.001,
        quat,
        np.zeros((T, 6)),
        agents,
        rng.normal(size=(T, 6 * n_agents)),
        np.zeros(T),
        status="stopped" if stopped else "completed",
        events=events,
        attrs={"duration_s": duration + (1.0 if stopped else 0.0), "dt": t[1] - t[0], "task_coordinates": "x,z,pitch"},
    )
