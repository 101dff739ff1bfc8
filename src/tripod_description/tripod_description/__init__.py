"""tripod_description: the tripod's MJCF and the RobotModel shared by every package."""
from tripod_description.geometry import LegGeometry, UnreachableError, rpy_matrix
from tripod_description.robot_model import (
    ACTUATED,
    ACTUATED_JOINTS,
    ARM,
    ARM_JOINTS,
    BASE,
    BASE_COORDINATES,
    COORDINATES,
    GEOM_KINDS,
    LEG_JOINTS,
    LEG_SLICES,
    LEGS,
    N_CONTACT,
    NQ,
    NU,
    GeomShapes,
    RigidBodyTerms,
    RobotModel,
    support_margin,
)

__all__ = [
    "ACTUATED", "ACTUATED_JOINTS", "ARM", "ARM_JOINTS", "BASE", "BASE_COORDINATES", "COORDINATES",
    "GEOM_KINDS", "GeomShapes", "LEG_JOINTS", "LEG_SLICES", "LEGS", "N_CONTACT", "NQ", "NU",
    "LegGeometry", "RigidBodyTerms", "RobotModel", "UnreachableError", "rpy_matrix",
    "support_margin",
]
