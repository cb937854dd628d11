"""Missions: the typed config and plan, the tracker core and its behaviour tree, the drivers around it."""

from .config import MissionConfig, MissionConfigError, load_config
from .core import Decision, TrackerCore
from .pipeline import PipelineResult, build_estimator, load_world, prepare_kernel, run_pipeline
from .simulate import MissionResult, simulate

__all__ = [
    "Decision",
    "MissionConfig",
    "MissionConfigError",
    "MissionResult",
    "PipelineResult",
    "TrackerCore",
    "build_estimator",
    "load_config",
    "load_world",
    "prepare_kernel",
    "run_pipeline",
    "simulate",
]
