"""Missions: the config, the simulation loop (and, later, the behaviour tree)."""

from .config import MissionConfigError, load_config, validate
from .simulation import MissionResult, run_mission

__all__ = ["MissionConfigError", "MissionResult", "load_config", "run_mission", "validate"]
