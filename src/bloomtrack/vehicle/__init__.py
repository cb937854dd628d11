"""Vehicle models: the kinematic point vehicle and a 3-DOF manoeuvring AUV (REMUS 100, SAM-like) with guidance."""

from .auv3dof import AUV3DOF, MODELS, REMUS100, SAM_LIKE, AUVParams
from .kinematic import KinematicVehicle, wrap_angle

__all__ = ["AUV3DOF", "AUVParams", "KinematicVehicle", "MODELS", "REMUS100", "SAM_LIKE", "wrap_angle"]
