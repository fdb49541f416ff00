"""coopmanip: decentralized cooperative manipulation without force/torque sensing.

Implements Verginis, Mastellaro and Dimarogonas, "Robust Cooperative
Manipulation without Force/Torque Measurements: Control Design and
Experiments", on Pinocchio. See ``docs/`` for frames, conventions and errata.
"""

import logging

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = ["__version__"]
