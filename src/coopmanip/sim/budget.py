"""What a run will cost, known before anything is allocated: its steps and the memory of its logs.

:func:`check_budget` refuses (one :class:`~coopmanip.errors.InputError` naming the estimate) a
run with more than :data:`MAX_STEPS` integration steps, or whose logs would not fit in the
memory the machine has free now (:func:`~coopmanip.io.memory.available_memory`). It runs in
:meth:`~coopmanip.sim.config.SimulationConfig.validate`, which ``build_run``, ``check``,
``simulate`` and the compiled loop's construction all call first: ``duration = 1e9`` or
``dt = 1e-9`` are refused in a few microseconds instead of allocating for minutes.

The estimate (:func:`run_budget`) counts every logged row (:meth:`SimulationConfig.logged_rows`)
and every step kept to be logged if the run stops (:meth:`SimulationConfig.tail_steps`: the
last 50 control periods; a slow control rate on a fine step makes many) times the bytes of one
row: time, the object's pose, twist and the desired ones, the residual and the internal
wrench, and per agent its joints, commands, torques, grasp wrench and the controller's
internals (:data:`INTERNALS_PER_JOINT` per joint plus :data:`INTERNALS_BASE`, an upper bound
of the built-in laws: the adaptive law on a UR5 logs 107 numbers). The compiled loop keeps its
logs in C++ and copies them into NumPy, and a stopped run's rows are put in time order once
more: :data:`PEAK_COPIES` copies at the peak. The compiled sampled loop also holds the desired
trajectory at every control instant (:data:`TRAJECTORY_SAMPLE_BYTES` each, in NumPy and in C++).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from ..errors import InputError
from ..io.memory import available_memory, gib
from ..io.results import MAX_SAMPLES

if TYPE_CHECKING:
    from .plant import PlantModel


class _Config(Protocol):
    """What the budget reads of a :class:`~coopmanip.sim.config.SimulationConfig` (which calls it:
    the module cannot import it back)."""

    @property
    def duration(self) -> float: ...

    @property
    def dt(self) -> float: ...

    @property
    def n_steps(self) -> int: ...

    def logged_rows(self) -> int: ...

    def tail_steps(self) -> int: ...

    @property
    def implementation(self) -> str: ...

    @property
    def control(self) -> str: ...

    @property
    def control_period(self) -> float: ...


__all__ = [
    "MAX_STEPS",
    "PEAK_COPIES",
    "INTERNALS_PER_JOINT",
    "INTERNALS_BASE",
    "TRAJECTORY_SAMPLE_BYTES",
    "RunBudget",
    "run_budget",
    "check_budget",
]

#: The most integration steps (or, in continuous time, logging-grid steps) one run may take:
#: 1e8 steps are about 3 hours of the compiled core on four UR5 (9000 steps/s), 30 hours of the
#: Python reference; the paper's longest run (40 s at 40 kHz) takes 1.6e6.
MAX_STEPS = MAX_SAMPLES  # (a results file declaring more samples is refused as forged)
#: Copies of the logs alive at the peak (the compiled loop's own, NumPy's, the time ordering's).
PEAK_COPIES = 3
#: Controller internals logged per joint of an agent, and per agent (numbers; an upper bound).
INTERNALS_PER_JOINT = 20
INTERNALS_BASE = 32
_F8 = 8  # bytes per float64
#: One control instant of the compiled loop's desired-trajectory table (t, p, R, quat, eta,
#: eta_dot, v, a: 41 numbers), held twice (the NumPy samples and the C++ table).
TRAJECTORY_SAMPLE_BYTES = 2 * 41 * _F8


@dataclass(frozen=True)
class RunBudget:
    """A run's cost: ``steps`` (integration or logging-grid steps), ``rows`` logged,
    ``row_bytes`` per row, ``table_bytes`` of the compiled loop's desired-trajectory table,
    ``bytes`` at the peak (``rows * row_bytes * PEAK_COPIES + table_bytes``) and the memory
    ``available`` now (bytes; None when unknown)."""

    steps: int
    rows: int
    row_bytes: int
    bytes: int
    available: int | None
    table_bytes: int = 0


def _row_bytes(plant: PlantModel) -> int:
    N = plant.n_agents
    per_row = 1 + 3 + 4 + 6 + 3 + 4 + 6 + 1 + 6 * N  # time, pose, twist, desired, residual, internal wrench
    for a in plant.arms:
        per_row += a.nq + 3 * a.nv + 6 + INTERNALS_PER_JOINT * a.nv + INTERNALS_BASE
    return per_row * _F8


def run_budget(config: _Config, plant: PlantModel) -> RunBudget:
    """The cost of running ``config`` on ``plant`` (module docstring); nothing is allocated."""
    steps = config.n_steps
    rows = config.logged_rows() + config.tail_steps()  # (the tail: a stopped run logs those steps too)
    rb = _row_bytes(plant)
    table = 0
    if config.implementation == "compiled" and config.control == "sampled":
        table = (int(config.duration / config.control_period) + 1) * TRAJECTORY_SAMPLE_BYTES
    return RunBudget(steps, rows, rb, rows * rb * PEAK_COPIES + table, available_memory(), table)


def check_budget(config: _Config, plant: PlantModel) -> RunBudget:
    """:func:`run_budget`, refused with an :class:`~coopmanip.errors.InputError` naming the
    estimate when the steps exceed :data:`MAX_STEPS` or the logs the free memory."""
    b = run_budget(config, plant)
    what = f"duration {config.duration:g} s at dt = {config.dt:g} s is {b.steps:.3g} steps"
    if b.steps > MAX_STEPS:
        raise InputError(
            f"{what}, more than the {MAX_STEPS:.0e} one run may take (about 3 hours of the compiled "
            "core on four UR5); shorten the duration or raise dt"
        )
    if b.available is not None and b.bytes > b.available:
        per = f"{100 * b.rows / max(1, b.steps):.3g}"
        table = f" and the desired trajectory's table ({gib(b.table_bytes)})" if b.table_bytes else ""
        raise InputError(
            f"{what} with {b.rows:.3g} logged rows of {b.row_bytes} bytes{table}: about {gib(b.bytes)} at "
            f"the peak, more than the {gib(b.available)} of memory free now; log fewer rows (log_every; "
            f"{per} % of the steps are logged now), shorten the duration or raise dt"
        )
    return b
