"""Models: arms (Pinocchio), task spaces, the object and the grasps."""

from .arm import ArmData, ArmModel, load_arm
from .object import RigidObject, box
from .task import PLANAR_XZ_PITCH, SPATIAL, TaskSpace

__all__ = ["ArmModel", "ArmData", "load_arm", "RigidObject", "box", "TaskSpace", "SPATIAL", "PLANAR_XZ_PITCH"]
