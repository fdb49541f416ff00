"""A user's own law (docs/extending.md): the gravity-compensation baseline plus joint damping.

Each agent's law is built from that agent's own context and called with its own readings only:
the decentralized contract of every law in coopmanip.
"""

import numpy as np

from coopmanip.control.base import ControlOutput
from coopmanip.control.gravity import GravityCompensation


class DampedHold:
    def __init__(self, ctx, damping):
        self.inner, self.damping = GravityCompensation(ctx), float(damping)  # N m s/rad

    def initialize(self, t0, q0, dq0):  # the first reading (s, rad, rad/s)
        self.inner.initialize(t0, q0, dq0)

    def __call__(self, t, q, dq):  # this agent's own readings only
        out = self.inner(t, q, dq)
        d = -self.damping * np.asarray(dq)
        return ControlOutput(out.tau + d, {"damping": d})  # tau (N m), internals to log


def make(ctx, damping=0.1):
    return DampedHold(ctx, damping)
