"""Joint sensors of the sampled-data loop: noise, encoder quantization, one-sample delay."""

from __future__ import annotations

import numpy as np

from .config import SensorModel

__all__ = ["Sensors"]


class Sensors:
    """What agent i's joint sensors report at a control instant (rad, rad/s).

    Noise is drawn from one generator seeded by ``SensorModel.seed``, in agent
    order at each control instant (only working agents read their sensors).
    """

    def __init__(self, cfg: SensorModel, n_agents: int):
        self.cfg = cfg
        self.rng = np.random.default_rng(cfg.seed)
        self.prev: list[tuple[np.ndarray, np.ndarray] | None] = [None] * n_agents

    def read(self, i: int, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = self.cfg
        qm, dqm = q.copy(), dq.copy()
        if c.noise_q_std > 0:
            qm += self.rng.normal(0.0, c.noise_q_std, q.shape)
        if c.noise_dq_std > 0:
            dqm += self.rng.normal(0.0, c.noise_dq_std, dq.shape)
        if c.encoder_resolution > 0:
            qm = np.round(qm / c.encoder_resolution) * c.encoder_resolution
        if c.delay_samples == 0:
            return qm, dqm
        prev = self.prev[i]
        out = prev if prev is not None else (qm, dqm)
        self.prev[i] = (qm, dqm)
        return out
