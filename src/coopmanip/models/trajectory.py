"""Desired object trajectories ``x_d(t)``: pose, twist and its derivative, world frame.

A trajectory is any object with ``sample(t) -> DesiredState``. The paper's
are sums of sinusoids in position and roll-pitch-yaw angles
(:class:`EulerSinusoid`); a constant pose is the trivial case.
Angular velocity and acceleration are in world axes:
``omega = T(eta) eta_dot`` and ``omega_dot = T(eta) eta_ddot + Tdot eta_dot``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import pinocchio as pin

from ..conventions import euler_rate_matrix, euler_rate_matrix_dot, matrix_from_rpy, quat_from_matrix

__all__ = [
    "DesiredState",
    "Trajectory",
    "ConstantPose",
    "EulerSinusoid",
    "MinimumJerkWaypoints",
    "paper_simulation_trajectory",
]


@dataclass(frozen=True)
class DesiredState:
    """Desired pose and motion at time ``t`` (s).

    ``p`` (m), ``R`` rotation matrix, ``quat`` scalar-first, ``eta`` roll-pitch-yaw
    (rad, unwrapped: the trajectory's own angles), ``v = [pdot; omega]`` and
    ``a = [pddot; omega_dot]`` in world axes.
    """

    t: float
    p: np.ndarray
    R: np.ndarray
    quat: np.ndarray
    eta: np.ndarray
    eta_dot: np.ndarray
    v: np.ndarray
    a: np.ndarray

    @property
    def X(self) -> pin.SE3:
        return pin.SE3(self.R, self.p)


class Trajectory(Protocol):
    def sample(self, t: float) -> DesiredState: ...


def _state(t, p, pd, pdd, eta, etad, etadd) -> DesiredState:
    T = euler_rate_matrix(eta)
    Td = euler_rate_matrix_dot(eta, etad)
    w = T @ etad
    wd = T @ etadd + Td @ etad
    R = matrix_from_rpy(eta)
    return DesiredState(
        float(t), p, R, quat_from_matrix(R), eta, etad, np.concatenate((pd, w)), np.concatenate((pdd, wd))
    )


@dataclass(frozen=True)
class ConstantPose:
    """Hold ``p`` (m) and roll-pitch-yaw ``eta`` (rad)."""

    p: np.ndarray
    eta: np.ndarray

    def sample(self, t: float) -> DesiredState:
        z = np.zeros(3)
        return _state(t, np.asarray(self.p, float), z, z, np.asarray(self.eta, float), z, z)


@dataclass(frozen=True)
class EulerSinusoid:
    """``x_k(t) = offset_k + amplitude_k * sin(omega_k t + phase_k)`` for the six pose coordinates.

    Coordinates are ``[x, y, z, roll, pitch, yaw]`` (m, rad). A cosine is a
    sine with phase ``pi/2``. The paper's simulation trajectory is
    ``EulerSinusoid(offset=[-0.225, -0.612, 0.25, -pi, pi/3, 0],
    amplitude=[0.1, 0.2, 0.05, 0.25, A, 0.25], omega=[0.5, 0.5, 0.5, 0.5, 0.25, 0.5],
    phase=[0, pi/2, 0, pi/2, 0, pi/2])``.
    """

    offset: np.ndarray
    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray

    def sample(self, t: float) -> DesiredState:
        o, A, w, ph = (np.asarray(x, float) for x in (self.offset, self.amplitude, self.omega, self.phase))
        s, c = np.sin(w * t + ph), np.cos(w * t + ph)
        x = o + A * s
        xd = A * w * c
        xdd = -A * w * w * s
        return _state(t, x[:3], xd[:3], xdd[:3], x[3:], xd[3:], xdd[3:])


def paper_simulation_trajectory(pitch_amplitude: float) -> EulerSinusoid:
    """The simulation section's ``x_d(t)``:
    ``p_d = [-0.225 + 0.1 sin(0.5t), -0.612 + 0.2 cos(0.5t), 0.25 + 0.05 sin(0.5t)]``,
    ``eta_d = [-pi + 0.25 cos(0.5t), pi/3 + A sin(0.25t), 0.25 cos(0.5t)]``
    (``A = pi/6`` adaptive, ``pi/9`` PPC)."""
    h = np.pi / 2
    return EulerSinusoid(
        offset=np.array([-0.225, -0.612, 0.25, -np.pi, np.pi / 3, 0.0]),
        amplitude=np.array([0.1, 0.2, 0.05, 0.25, pitch_amplitude, 0.25]),
        omega=np.array([0.5, 0.5, 0.5, 0.5, 0.25, 0.5]),
        phase=np.array([0.0, h, 0.0, h, 0.0, h]),
    )


@dataclass(frozen=True)
class MinimumJerkWaypoints:
    """Rest-to-rest minimum-jerk segments through waypoints.

    ``times`` (s, increasing), ``positions`` (m) and ``rpy`` (rad) per waypoint;
    between waypoints ``x = x_i + (x_i+1 - x_i) s(tau)``,
    ``s = 10 tau^3 - 15 tau^4 + 6 tau^5``. Angles are interpolated along the
    wrapped difference. Before the first and after the last time the pose is held.
    """

    times: tuple[float, ...]
    positions: tuple[tuple[float, float, float], ...]
    rpy: tuple[tuple[float, float, float], ...]

    def sample(self, t: float) -> DesiredState:
        from ..conventions import wrap_angle

        ts = np.asarray(self.times, dtype=float)
        X = np.hstack((np.asarray(self.positions, float), np.asarray(self.rpy, float)))
        z = np.zeros(6)
        if t <= ts[0] or t >= ts[-1]:
            x = X[0] if t <= ts[0] else X[-1]
            return _state(t, x[:3], z[:3], z[:3], x[3:], z[3:], z[3:])
        i = int(np.searchsorted(ts, t, side="right") - 1)
        T = ts[i + 1] - ts[i]
        tau = (t - ts[i]) / T
        d = X[i + 1] - X[i]
        d[3:] = wrap_angle(d[3:])
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        sd = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
        sdd = (60 * tau - 180 * tau**2 + 120 * tau**3) / T**2
        x, xd, xdd = X[i] + d * s, d * sd, d * sdd
        return _state(t, x[:3], xd[:3], xdd[:3], x[3:], xd[3:], xdd[3:])
