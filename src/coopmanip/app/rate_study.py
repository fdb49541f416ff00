"""The control-rate study: ``paper-sim-ppc`` sampled at several control rates against the
sampled-data prediction (:mod:`coopmanip.app.sampled_data`).

Each rate ``f`` runs the scenario with integration step = control period
``T = 1 / f`` (zero-order hold over one step) and ``log_every`` chosen so the
log keeps about :data:`TARGET_ROWS` rows. A run's exit time is its first
controller stop (s; None: it ran its full duration). The prediction per rate
is the first time ``T lambda_max(M~^-1 K)`` reaches 2 (the ``K T / I = 2``
crossing), estimated along the desired trajectory from one build of the
scenario; the predicted curve is the same estimate over a log-spaced range of
rates. Rates in Hz, times in s.

Example::

    from coopmanip.app.rate_study import rate_study
    study = rate_study(rates=(1000.0, 4000.0), past_prediction=0.15)
    study.table()        # [{"rate Hz": ..., "predicted exit s": ..., "simulated exit s": ...}, ...]
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .build import build_run
from .run import run
from .sampled_data import sampled_data_estimate
from .scenario import Scenario, load_scenario

__all__ = [
    "DEFAULT_RATES",
    "RatePoint",
    "RatePrediction",
    "RateRun",
    "RateStudy",
    "SCENARIO",
    "TARGET_ROWS",
    "assemble_study",
    "curve_rates",
    "predict_exits",
    "rate_scenario",
    "rate_study",
    "simulate_at_rate",
]

log = logging.getLogger(__name__)

SCENARIO = "paper-sim-ppc"
#: The simulated control rates (Hz).
DEFAULT_RATES: tuple[float, ...] = (1000.0, 4000.0, 10000.0, 40000.0)
#: Rows of each run's log (about; ``log_every`` is rounded).
TARGET_ROWS = 6000


def curve_rates(lo: float = 500.0, hi: float = 50000.0, n: int = 20) -> tuple[float, ...]:
    """``n`` log-spaced control rates from ``lo`` to ``hi`` (Hz) for the predicted curve."""
    return tuple(float(f) for f in np.geomspace(lo, hi, n))


def rate_scenario(scn: Scenario, rate: float, duration: float | None = None) -> Scenario:
    """``scn`` sampled at ``rate`` (Hz, zero-order hold whatever the scenario's own control model):
    ``dt`` = control period ``1 / rate`` (s), ``log_every``
    for about :data:`TARGET_ROWS` rows over ``duration`` (s; None keeps the scenario's)."""
    dur = float(scn.simulation.duration if duration is None else duration)
    log_every = max(1, round(rate * dur / TARGET_ROWS))
    upd = {
        "control": "sampled",
        "dt": 1.0 / rate,
        "control_rate": float(rate),
        "log_every": int(log_every),
        "duration": dur,
    }
    return scn.model_copy(update={"simulation": scn.simulation.model_copy(update=upd)})


@dataclass(frozen=True)
class RateRun:
    """One simulated rate: ``status`` of the run, ``exit_s`` its first controller stop (s; None: full
    duration), ``stop_quantity`` what left its funnel, ``sim_time_s`` simulated and ``duration_s``
    asked for (s), ``wall_s`` its wall time (s), ``out`` its output folder (None: not kept)."""

    rate_hz: float
    status: str
    exit_s: float | None
    stop_quantity: str | None
    sim_time_s: float
    duration_s: float
    wall_s: float
    out: str | None = None


@dataclass(frozen=True)
class RatePrediction:
    """The sampled-data prediction: ``exits`` the predicted exit per simulated rate (s; None: not
    within ``duration_s``), ``curve`` ``(rate Hz, predicted exit s or None)`` over log-spaced rates,
    ``min_control_rate_hz`` the smallest rate keeping the margin below 2 for the whole duration,
    ``exit_axis`` the task axis of the first crossing at the lowest rate."""

    duration_s: float
    exits: Mapping[float, float | None]
    curve: tuple[tuple[float, float | None], ...]
    min_control_rate_hz: float
    exit_axis: str | None


@dataclass(frozen=True)
class RatePoint:
    """One row of the study: rate (Hz), predicted and simulated exit (s; None: none within the
    duration), the run's status and wall time (s), and ``relative_error`` ``|sim - pred| / sim``
    (None when either is None)."""

    rate_hz: float
    predicted_exit_s: float | None
    simulated_exit_s: float | None
    status: str
    sim_time_s: float
    duration_s: float
    stop_quantity: str | None
    wall_s: float

    @property
    def relative_error(self) -> float | None:
        if self.predicted_exit_s is None or self.simulated_exit_s is None:
            return None
        return abs(self.simulated_exit_s - self.predicted_exit_s) / self.simulated_exit_s

    def to_dict(self) -> dict:
        return {
            "rate_hz": self.rate_hz,
            "predicted_exit_s": self.predicted_exit_s,
            "simulated_exit_s": self.simulated_exit_s,
            "relative_error": self.relative_error,
            "status": self.status,
            "sim_time_s": self.sim_time_s,
            "duration_s": self.duration_s,
            "stop_quantity": self.stop_quantity,
            "wall_s": self.wall_s,
        }


@dataclass(frozen=True)
class RateStudy:
    """The study: one :class:`RatePoint` per simulated rate (ascending), the predicted curve
    (``(rate Hz, exit s or None)``), the minimum control rate (Hz) and the scenario's duration (s)."""

    scenario: str
    duration_s: float
    points: tuple[RatePoint, ...]
    curve: tuple[tuple[float, float | None], ...]
    min_control_rate_hz: float
    exit_axis: str | None
    continuous: RatePoint | None = None  # the continuous-time run (rate_hz = inf), when there is one

    def table(self) -> list[dict[str, str]]:
        """Report rows: rate, predicted and simulated exit (``none in D s`` when there is none)."""

        def s(x: float | None, d: float) -> str:
            return f"none in {d:.3g} s" if x is None else f"{x:.3f}"

        return [
            {
                "rate Hz": f"{p.rate_hz:g}",
                "predicted exit s": s(p.predicted_exit_s, self.duration_s),
                "simulated exit s": s(p.simulated_exit_s, p.duration_s),
                "difference": "-" if p.relative_error is None else f"{100 * p.relative_error:.1f} %",
                "status": p.status,
            }
            for p in self.points
        ] + (
            []
            if self.continuous is None
            else [
                {
                    "rate Hz": "continuous",
                    "predicted exit s": "none (no sampling)",
                    "simulated exit s": s(self.continuous.simulated_exit_s, self.continuous.duration_s),
                    "difference": "-",
                    "status": self.continuous.status,
                }
            ]
        )

    @staticmethod
    def from_dict(d: Mapping) -> RateStudy:
        """The study of a ``rate_study.json`` (:meth:`to_dict`'s output)."""

        def point(p: Mapping, rate: float) -> RatePoint:
            return RatePoint(
                rate,
                p["predicted_exit_s"],
                p["simulated_exit_s"],
                p["status"],
                p["sim_time_s"],
                p["duration_s"],
                p["stop_quantity"],
                p["wall_s"],
            )

        cont = d.get("continuous")
        return RateStudy(
            d["scenario"],
            d["duration_s"],
            tuple(point(p, p["rate_hz"]) for p in d["points"]),
            tuple((c["rate_hz"], c["predicted_exit_s"]) for c in d["curve"]),
            d["min_control_rate_hz"],
            d["exit_axis"],
            None if cont is None else point(cont, float("inf")),
        )

    def to_dict(self) -> dict:
        """JSON-ready (rates in Hz, times in s; None where there is no exit)."""
        return {
            "scenario": self.scenario,
            "criterion": "exit where T lambda_max(M~^-1 K) first reaches 2 (K T / I = 2), K = 4 g_v / rho_v^2",
            "duration_s": self.duration_s,
            "min_control_rate_hz": self.min_control_rate_hz,
            "exit_axis": self.exit_axis,
            "points": [p.to_dict() for p in self.points],
            "curve": [{"rate_hz": f, "predicted_exit_s": e} for f, e in self.curve],
            "continuous": None if self.continuous is None else self.continuous.to_dict() | {"rate_hz": None},
        }


def _scenario(duration_scale: float) -> tuple[Scenario, str]:
    scn, text = load_scenario(SCENARIO)
    if duration_scale != 1.0:
        scn = scn.model_copy(
            update={
                "simulation": scn.simulation.model_copy(update={"duration": scn.simulation.duration * duration_scale})
            }
        )
    return scn, text


def predict_exits(
    rates: Sequence[float] = DEFAULT_RATES,
    curve: Sequence[float] | None = None,
    duration_scale: float = 1.0,
    n_samples: int = 200,
) -> RatePrediction:
    """The predicted exit at each of ``rates`` and along ``curve`` (Hz; default :func:`curve_rates`)
    over the scenario's duration times ``duration_scale``. One build; only the rate varies
    (``n_samples`` along the trajectory per rate, ~1.5 s each)."""
    scn, text = _scenario(duration_scale)
    rs = build_run(scn, text)
    curve = curve_rates() if curve is None else curve
    cache: dict[float, tuple[float | None, float, str | None]] = {}
    for f in sorted({float(r) for r in (*rates, *curve)}):
        est = sampled_data_estimate(rs, n_samples=n_samples, control_rate=f)
        if est is None:
            raise ValueError(f"{SCENARIO}: no sampled-data estimate (not a PPC scenario)")
        cache[f] = (est.predicted_exit, est.min_control_rate, est.exit_axis)
    low = min(cache)
    return RatePrediction(
        duration_s=float(scn.simulation.duration),
        exits={float(r): cache[float(r)][0] for r in rates},
        curve=tuple((float(f), cache[float(f)][0]) for f in curve),
        min_control_rate_hz=cache[low][1],
        exit_axis=cache[low][2],
    )


def simulate_at_rate(
    rate: float, out: str | Path, duration: float | None = None, duration_scale: float = 1.0
) -> RateRun:
    """Run the scenario sampled at ``rate`` (Hz) into ``out`` (results.h5, metrics.json, no figures),
    over ``duration`` (s; None: the scenario's times ``duration_scale``)."""
    scn, text = _scenario(duration_scale)
    scn = rate_scenario(scn, rate, duration)
    t0 = time.perf_counter()
    o = run(scn, out, text=text, figures=False)
    wall = time.perf_counter() - t0
    stop = o.stops[0] if o.stops else None
    r = RateRun(
        rate_hz=float(rate),
        status=o.status,
        exit_s=None if stop is None else float(stop.time),
        stop_quantity=None if stop is None else stop.quantity,
        sim_time_s=float(o.metrics["sim_time_s"]),
        duration_s=float(scn.simulation.duration),
        wall_s=wall,
        out=str(out),
    )
    log.info("rate study: %g Hz %s, exit %s (%.1f s wall)", rate, r.status, r.exit_s, wall)
    return r


def assemble_study(runs: Sequence[RateRun], prediction: RatePrediction, continuous: RateRun | None = None) -> RateStudy:
    """The study's rows from the runs and the prediction (rates ascending); ``continuous``: the
    scenario's continuous-time run (its own control model), drawn and tabulated beside them."""
    points = tuple(
        RatePoint(
            rate_hz=r.rate_hz,
            predicted_exit_s=prediction.exits.get(r.rate_hz),
            simulated_exit_s=r.exit_s,
            status=r.status,
            sim_time_s=r.sim_time_s,
            duration_s=r.duration_s,
            stop_quantity=r.stop_quantity,
            wall_s=r.wall_s,
        )
        for r in sorted(runs, key=lambda r: r.rate_hz)
    )
    return RateStudy(
        scenario=SCENARIO,
        duration_s=prediction.duration_s,
        points=points,
        curve=prediction.curve,
        min_control_rate_hz=prediction.min_control_rate_hz,
        exit_axis=prediction.exit_axis,
        continuous=None
        if continuous is None
        else RatePoint(
            rate_hz=float("inf"),
            predicted_exit_s=None,
            simulated_exit_s=continuous.exit_s,
            status=continuous.status,
            sim_time_s=continuous.sim_time_s,
            duration_s=continuous.duration_s,
            stop_quantity=continuous.stop_quantity,
            wall_s=continuous.wall_s,
        ),
    )


def continuous_run(result, wall_s: float = float("nan")) -> RateRun:
    """The :class:`RateRun` of a finished continuous-time run of the scenario (its ``SimulationResult``)."""
    stop = next((e for e in result.events if e.kind in ("controller_stop", "singular_configuration")), None)
    return RateRun(
        rate_hz=float("inf"),
        status=result.status,
        exit_s=None if stop is None else float(stop.time),
        stop_quantity=None if stop is None else stop.quantity,
        sim_time_s=float(result.time[-1]) if len(result.time) else 0.0,
        duration_s=float(result.attrs.get("duration_s", float("nan"))),
        wall_s=float(result.attrs.get("wall_time_s", wall_s)),
        out=None,
    )


def rate_study(
    out: str | Path,
    rates: Sequence[float] = DEFAULT_RATES,
    curve: Sequence[float] | None = None,
    duration_scale: float = 1.0,
    past_prediction: float | None = None,
    n_samples: int = 200,
) -> RateStudy:
    """The whole study in this process, runs in ``out/<rate>hz``. ``past_prediction``: each run
    lasts that fraction past its predicted exit (e.g. 0.15; the full duration where none is
    predicted) instead of the full duration, to keep short studies short."""
    pred = predict_exits(rates, curve, duration_scale, n_samples)
    runs = []
    for f in rates:
        pe = pred.exits[float(f)]
        dur = None if past_prediction is None or pe is None else min(pred.duration_s, (1.0 + past_prediction) * pe)
        runs.append(simulate_at_rate(f, Path(out) / f"{f:g}hz", dur, duration_scale))
    return assemble_study(runs, pred)
