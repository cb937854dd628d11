"""Vehicle models: the kinematic point vehicle (and, later, a 3-DOF manoeuvring AUV with guidance)."""

from .kinematic import KinematicVehicle, wrap_angle

__all__ = ["KinematicVehicle", "wrap_angle"]
