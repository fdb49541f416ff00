"""Run settings of the sampled-data loop: duration and steps, control rate, sensors, failures, limits, engine."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..errors import InputError
from .integrate import SCHEMES
from .plant import CHAIN_SOLVERS, PlantModel

__all__ = [
    "AgentFailure",
    "SensorModel",
    "SimulationConfig",
    "BACKENDS",
    "IMPLEMENTATIONS",
    "CONTROL_MODELS",
    "INTEGRATORS",
    "DRIFT_TOLERANCE",
    "DT_RANGE",
    "MAX_DURATION",
    "TAIL_PERIODS",
]

#: Physics engines a run can use (``SimulationConfig.backend``); see :mod:`coopmanip.sim.engines`.
BACKENDS = ("pinocchio", "mujoco")
#: Implementations of the loop (``SimulationConfig.implementation``): the Python reference, or the
#: compiled core (``coopmanip_core``), which runs the same loop in C++; see :mod:`coopmanip.sim.compiled`.
IMPLEMENTATIONS = ("python", "compiled")
#: Default ``drift_tolerance`` (m or rad) per backend: the exact plant's projected welds hold to
#: ~1e-12; MuJoCo's soft welds open by ``|R f| timeconst^2``, measured 1.2e-6 to 4.1e-6 m over
#: 2 s of the sampled built-ins (2.4e-5 m in paper-exp-ppc's funnel exit), so its default is
#: 1e-4: a normal MuJoCo run reports no drift, a weld torn open does.
DRIFT_TOLERANCE = {"pinocchio": 1e-6, "mujoco": 1e-4}
#: Integration steps (s) a run accepts: below 1 us a step is beyond any control loop coopmanip
#: models (the paper's fastest is 40 kHz) and the run's step count outgrows the step cap
#: (:data:`~coopmanip.sim.budget.MAX_STEPS`); above 0.1 s RK4 misses the arms' dynamics.
DT_RANGE = (1e-6, 0.1)
#: The longest simulated duration (s) a run accepts: one day (the paper's runs are 10 to 70 s).
MAX_DURATION = 86400.0
#: Control periods before a stop (or a divergence) that are always logged at every step,
#: whatever ``log_every``: the figures then show the exit itself (both loops keep them).
TAIL_PERIODS = 50
#: How the controllers run (``SimulationConfig.control``): ``"sampled"``, zero-order hold at
#: ``control_rate``, as a digital controller; ``"continuous"``, evaluated inside the
#: integrator at every stage, as the paper's MATLAB simulation (:mod:`coopmanip.sim.continuous`).
CONTROL_MODELS = ("sampled", "continuous")
#: Integrators of continuous-time control (``SimulationConfig.integrator``): Dormand-Prince
#: 5(4) with step-size control (MATLAB's ode45; both implementations), or SciPy's implicit
#: Radau IIA / BDF (MATLAB's ode15s) on the same right-hand side (Python implementation).
INTEGRATORS = ("dopri5", "radau", "bdf")


@dataclass(frozen=True)
class AgentFailure:
    """Agent ``agent`` fails at ``time`` (s): ``limp`` (zero torque, still grasping)
    or ``release`` (zero torque and its grasp constraint removed)."""

    agent: int
    time: float
    mode: Literal["limp", "release"] = "limp"

    def __post_init__(self) -> None:
        if self.mode not in ("limp", "release"):
            raise InputError(f"failure of agent {self.agent}: mode {self.mode!r}; use limp or release")


@dataclass(frozen=True)
class SensorModel:
    """Joint sensors: Gaussian noise (rad, rad/s), encoder resolution (rad, 0 = ideal),
    ``delay_samples`` control periods of delay (0 or 1), ``seed`` for the noise."""

    noise_q_std: float = 0.0
    noise_dq_std: float = 0.0
    encoder_resolution: float = 0.0
    delay_samples: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.delay_samples not in (0, 1):
            raise InputError("sensor.delay_samples must be 0 or 1")
        if not (self.noise_q_std >= 0 and self.noise_dq_std >= 0 and self.encoder_resolution >= 0):
            raise InputError("sensor: noise_q_std, noise_dq_std and encoder_resolution must be non-negative")


@dataclass(frozen=True)
class SimulationConfig:
    """Run settings.

    ``dt`` integration step (s); ``control_rate`` (Hz, default ``1/dt``) must
    make the control period a whole number of steps. ``torque_limits``: one
    array per agent (N m); default the URDF effort limits. ``log_every``:
    record every n-th step (every step while ``t < log_dense_until``, s).
    ``drift_tolerance``: a constraint residual above it (m or rad) is
    reported (NaN, the default: the backend's, :data:`DRIFT_TOLERANCE`).
    ``saturate=False`` records the limits but applies the commands
    unclipped (the paper's comparison PPC ignores input bounds). ``backend``:
    the physics engine, ``"pinocchio"`` (the exact plant) or ``"mujoco"``
    (see :mod:`coopmanip.sim.engines`; RK4 only, no Coulomb friction).
    ``implementation``: ``"python"`` (the reference) or ``"compiled"`` (the
    same loop in C++; Pinocchio engine only), ``implementation_reason`` why (the reason of
    ``coopmanip.sim.compiled.decide``, recorded in the results). ``chain_solver``: how the plant
    solves the closed chain (:data:`~coopmanip.sim.plant.CHAIN_SOLVERS`);
    ``None`` picks each implementation's faster one (:meth:`solver`).

    ``control``: ``"sampled"`` (zero-order hold every control period) or
    ``"continuous"`` (the controllers evaluated at every stage of an adaptive
    ``integrator`` under the error tolerances ``rtol`` (relative) and ``atol``
    (absolute, rad, m, rad/s, m/s and the adaptive estimates' units); there
    ``dt`` is the logging grid and the first trial step, and ``scheme`` and
    ``control_rate`` do not apply; see :mod:`coopmanip.sim.continuous`).

    Field checks happen at construction (:class:`~coopmanip.errors.InputError`);
    :meth:`validate` adds the checks that need the plant.
    """

    duration: float
    dt: float = 1e-3
    control_rate: float | None = None
    scheme: str = "rk4"
    project: bool = True
    torque_limits: Sequence[np.ndarray] | None = None
    sensor: SensorModel = field(default_factory=SensorModel)
    failures: Sequence[AgentFailure] = ()
    log_every: int = 1
    drift_tolerance: float = float("nan")
    saturate: bool = True
    log_dense_until: float = 0.0
    backend: str = "pinocchio"
    implementation: str = "python"
    implementation_reason: str = ""
    chain_solver: str | None = None
    control: str = "sampled"
    integrator: str = "dopri5"
    rtol: float = 1e-6
    atol: float = 1e-8

    def __post_init__(self) -> None:
        known = np.isfinite(self.duration) and np.isfinite(self.dt) and self.dt > 0
        steps = f"{self.duration / self.dt:.3g} steps" if known else "?"  # the estimate, in both messages
        if not (np.isfinite(self.duration) and 0 < self.duration <= MAX_DURATION):
            raise InputError(
                f"duration {self.duration:g} s ({steps} at dt = {self.dt:g} s): give a positive number of seconds, "
                f"at most {MAX_DURATION:g} (one day of simulated time; the paper's runs last 10 to 70 s)"
            )
        lo, hi = DT_RANGE
        if not (np.isfinite(self.dt) and lo <= self.dt <= hi):
            raise InputError(
                f"dt {self.dt:g} s ({steps} in {self.duration:g} s): must be within [{lo:g}, {hi:g}] s (a step below "
                "1 us is faster than any control loop modelled here and makes billions of steps; above 0.1 s RK4 "
                "misses the arms' dynamics)"
            )
        if self.scheme not in SCHEMES:
            raise InputError(f"scheme must be one of {', '.join(SCHEMES)}")
        if self.backend not in BACKENDS:
            raise InputError(f"backend must be one of {', '.join(BACKENDS)}, not {self.backend!r}")
        if self.drift_tolerance is None or np.isnan(self.drift_tolerance):  # frozen: resolved once, here
            object.__setattr__(self, "drift_tolerance", DRIFT_TOLERANCE[self.backend])
        if self.backend == "mujoco" and self.scheme != "rk4":
            raise InputError('backend "mujoco" integrates with MuJoCo\'s RK4 only; use scheme = "rk4"')
        if self.implementation not in IMPLEMENTATIONS:
            raise InputError(f"implementation must be one of {', '.join(IMPLEMENTATIONS)}, not {self.implementation!r}")
        if self.chain_solver is not None and self.chain_solver not in CHAIN_SOLVERS:
            raise InputError(f"chain_solver must be one of {', '.join(CHAIN_SOLVERS)}, not {self.chain_solver!r}")
        if not (isinstance(self.log_every, int) and self.log_every >= 1):
            raise InputError("log_every must be a positive integer")
        self._check_control_model()
        object.__setattr__(self, "_control_every", self._steps_per_control())

    def _check_control_model(self) -> None:
        if self.control not in CONTROL_MODELS:
            raise InputError(f"control must be one of {', '.join(CONTROL_MODELS)}, not {self.control!r}")
        if self.integrator not in INTEGRATORS:
            raise InputError(f"integrator must be one of {', '.join(INTEGRATORS)}, not {self.integrator!r}")
        if not (np.isfinite(self.rtol) and 0 < self.rtol < 1 and np.isfinite(self.atol) and self.atol > 0):
            raise InputError("rtol must be in (0, 1) and atol positive")
        if self.control == "sampled":
            return
        if self.backend != "pinocchio":
            raise InputError(
                'control = "continuous" needs backend = "pinocchio": MuJoCo\'s integrator cannot evaluate '
                'the controllers inside its steps; use control = "sampled" with MuJoCo'
            )
        if self.control_rate is not None:
            raise InputError('control_rate applies to control = "sampled"; remove it for control = "continuous"')
        s = self.sensor
        if s.noise_q_std > 0 or s.noise_dq_std > 0 or s.encoder_resolution > 0 or s.delay_samples > 0:
            raise InputError(
                'control = "continuous" reads ideal sensors (noise, quantization and delay are sampled-data '
                'effects); remove [simulation.sensor] or use control = "sampled"'
            )

    def solver(self) -> str:
        """The chain solver asked for: ``chain_solver``, else the implementation's faster one.

        Block-wise in C++ (half a constraintDynamics call on four UR5, linear in
        the number of arms); constraintDynamics in Python, where the block-wise
        solve's many small calls cost more than one call of Pinocchio's.
        """
        if self.chain_solver is not None:
            return self.chain_solver
        return "blockwise" if self.implementation == "compiled" else "constraint_dynamics"

    @property
    def n_steps(self) -> int:
        """Integration steps of the run."""
        return int(round(self.duration / self.dt))

    @property
    def control_every(self) -> int:
        """Integration steps per control period (1 in continuous time: every logged grid step)."""
        return self._control_every  # type: ignore[attr-defined]

    @property
    def control_period(self) -> float:
        """The control period (s): ``control_every * dt`` (in continuous time the logging step)."""
        return self.control_every * self.dt

    def _steps_per_control(self) -> int:
        if self.control == "continuous":
            return 1
        rate = self.control_rate if self.control_rate is not None else 1.0 / self.dt
        n = int(round(1.0 / (rate * self.dt)))
        if n < 1 or abs(n * self.dt * rate - 1.0) > 1e-9:
            raise InputError(
                f"control_rate {rate:g} Hz is not a whole number of integration steps of {self.dt:g} s; "
                f"choose dt = 1/({rate:g} k) s for an integer k"
            )
        return n

    def logged_rows(self) -> int:
        """How many of the ``n_steps`` steps are recorded (:meth:`logged`), counted without a loop:
        every ``log_every``-th step, and every step before ``log_dense_until``."""
        n, e = self.n_steps, self.log_every
        sparse = -(-n // e)  # k = 0, e, 2e, ... < n
        if self.log_dense_until <= 0:
            return sparse
        # steps k < n with k dt < log_dense_until: k < K, the first k with k dt >= log_dense_until
        K = min(n, max(0, int(np.ceil(self.log_dense_until / self.dt - 1e-9))))
        while K > 0 and not (K - 1) * self.dt < self.log_dense_until:
            K -= 1
        while K < n and K * self.dt < self.log_dense_until:
            K += 1
        return K + sparse - (-(-K // e))  # dense ones, plus the sparse ones from K on

    def tail_steps(self) -> int:
        """The steps a loop keeps besides its logged rows, to log them if the run stops: every step of
        the last :data:`TAIL_PERIODS` control periods (at most the run's steps)."""
        return min(self.n_steps, TAIL_PERIODS * self.control_every)

    def logged(self, k: int) -> bool:
        """Whether step ``k`` is recorded."""
        return k % self.log_every == 0 or k * self.dt < self.log_dense_until

    def validate(self, plant: PlantModel) -> None:
        """The checks that need the plant (agent counts, the engine's model limits), and the run's
        step and memory budget (:func:`~coopmanip.sim.budget.check_budget`), before anything is
        allocated."""
        from .budget import check_budget

        check_budget(self, plant)
        if self.torque_limits is not None and len(self.torque_limits) != plant.n_agents:
            raise InputError("torque_limits: one array per agent")
        for f in self.failures:
            if not 0 <= f.agent < plant.n_agents:
                raise InputError(f"failure {f}: agent index out of range (0..{plant.n_agents - 1})")
        if self.backend == "mujoco" and np.any(plant.coulomb != 0):
            raise InputError(
                'backend "mujoco" models no Coulomb joint friction; set the arms\' '
                'truth.coulomb_friction to 0 or use backend = "pinocchio"'
            )
        if plant.static_friction is not None and self.backend != "pinocchio":
            raise InputError(
                'static joint friction (truth.static_friction) runs on backend "pinocchio" only; '
                "set it, or static_friction = 0"
            )
        if plant.static_friction is not None and self.control == "continuous":
            raise InputError(
                "static joint friction (truth.static_friction) switches between sticking and sliding once per "
                'fixed step; use control = "sampled", or static_friction = 0'
            )
