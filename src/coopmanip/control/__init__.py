"""Per-agent control laws, each built from one agent's model and offline data, called with its own (t, q_i, qdot_i)."""

from .base import AgentContext, AgentController, ControllerStop, ControlOutput
from .gravity import GravityCompensation

__all__ = ["AgentContext", "AgentController", "ControllerStop", "ControlOutput", "GravityCompensation"]
