"""Dynamics of the closed chain formed by the arms and the object."""

from .coupled import AgentState, CoupledDynamics, coupled_dynamics

__all__ = ["AgentState", "CoupledDynamics", "coupled_dynamics"]
