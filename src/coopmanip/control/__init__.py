"""Per-agent controllers. Each gets its own model and offline data, and at run time only (t, q_i, qdot_i)."""

from .base import AgentContext, AgentController, ControllerStop, ControlOutput, GravityCompensation

__all__ = ["AgentContext", "AgentController", "ControllerStop", "ControlOutput", "GravityCompensation"]
