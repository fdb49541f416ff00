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
    "DesiredGrid",
    "sample_grid",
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


@dataclass(frozen=True)
class DesiredGrid:
    """:class:`DesiredState` at many times at once: arrays with one row per time ``t`` (n,).

    ``p`` (n, 3), ``R`` (n, 3, 3), ``quat`` (n, 4, canonical: ``w >= 0``), ``eta``,
    ``eta_dot`` (n, 3), ``v``, ``a`` (n, 6); the same quantities and frames as one sample.
    """

    t: np.ndarray
    p: np.ndarray
    R: np.ndarray
    quat: np.ndarray
    eta: np.ndarray
    eta_dot: np.ndarray
    v: np.ndarray
    a: np.ndarray


def sample_grid(trajectory: Trajectory, ts: np.ndarray) -> DesiredGrid:
    """``trajectory.sample(t)`` for every ``t`` in ``ts`` (s), as arrays.

    Uses the trajectory's own vectorized ``sample_many(ts)`` when it has one (the
    sinusoid and the constant pose: equal to ``sample`` to round-off, ~1e-16; tested),
    else calls ``sample`` once per time.
    """
    ts = np.asarray(ts, dtype=float)
    many = getattr(trajectory, "sample_many", None)
    if many is not None:
        return many(ts)
    ss = [trajectory.sample(float(t)) for t in ts]
    return DesiredGrid(
        ts.copy(),
        *(
            np.array([getattr(s, k) for s in ss], dtype=float).reshape((len(ts), *shape))
            for k, shape in (
                ("p", (3,)),
                ("R", (3, 3)),
                ("quat", (4,)),
                ("eta", (3,)),
                ("eta_dot", (3,)),
                ("v", (6,)),
                ("a", (6,)),
            )
        ),
    )


def _grid(t, p, pd, pdd, eta, etad, etadd) -> DesiredGrid:
    """:func:`_state` on arrays of rows (the same closed forms, elementwise)."""
    from scipy.spatial.transform import Rotation

    n = len(t)
    ph, th, ps = eta[:, 0], eta[:, 1], eta[:, 2]
    thd, psd = etad[:, 1], etad[:, 2]
    cth, sth, cps, sps = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    cph, sph = np.cos(ph), np.sin(ph)
    T = np.zeros((n, 3, 3))
    T[:, 0, 0], T[:, 0, 1] = cth * cps, -sps
    T[:, 1, 0], T[:, 1, 1] = cth * sps, cps
    T[:, 2, 0], T[:, 2, 2] = -sth, 1.0
    Td = np.zeros((n, 3, 3))
    Td[:, 0, 0], Td[:, 0, 1] = -sth * cps * thd - cth * sps * psd, -cps * psd
    Td[:, 1, 0], Td[:, 1, 1] = -sth * sps * thd + cth * cps * psd, -sps * psd
    Td[:, 2, 0] = -cth * thd
    w = np.einsum("nij,nj->ni", T, etad)
    wd = np.einsum("nij,nj->ni", T, etadd) + np.einsum("nij,nj->ni", Td, etad)
    R = np.empty((n, 3, 3))  # Rz(psi) Ry(theta) Rx(phi)
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = cps * cth, cps * sth * sph - sps * cph, cps * sth * cph + sps * sph
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = sps * cth, sps * sth * sph + cps * cph, sps * sth * cph - cps * sph
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = -sth, cth * sph, cth * cph
    xyzw = Rotation.from_matrix(R).as_quat()
    quat = np.concatenate((xyzw[:, 3:], xyzw[:, :3]), axis=1)
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    quat[quat[:, 0] < 0] *= -1.0
    return DesiredGrid(np.asarray(t, float).copy(), p, R, quat, eta, etad, np.hstack((pd, w)), np.hstack((pdd, wd)))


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

    def sample_many(self, ts: np.ndarray) -> DesiredGrid:
        n, z = len(ts), np.zeros((len(ts), 3))
        rep = lambda x: np.tile(np.asarray(x, float), (n, 1))  # noqa: E731
        return _grid(ts, rep(self.p), z, z.copy(), rep(self.eta), z.copy(), z.copy())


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

    def sample_many(self, ts: np.ndarray) -> DesiredGrid:
        o, A, w, ph = (np.asarray(x, float) for x in (self.offset, self.amplitude, self.omega, self.phase))
        arg = np.asarray(ts, float)[:, None] * w + ph
        s, c = np.sin(arg), np.cos(arg)
        x, xd, xdd = o + A * s, A * w * c, -A * w * w * s
        return _grid(ts, x[:, :3], xd[:, :3], xdd[:, :3], x[:, 3:], xd[:, 3:], xdd[:, 3:])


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
