"""Simulation: the constrained multibody plant, integration and the sampled-data loop."""
