"""A mission end to end, as one library call: world, kernel, estimator, simulation, metrics, figures, report.

`run_pipeline(cfg, out)` is what `bloomtrack mission` runs; benchmarks and tests call it (or its
parts: `assemble`, or `load_world`, `prepare_kernel`, `build_estimator`, `simulate`) with the same results.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ..gp.training import KernelFit
from .assembly import (  # noqa: F401 - the mission's assembly is assembly.py's; its names are here for its users
    Assembly,
    assemble,
    build_estimator,
    estimator_for,
    kernel_for,
    mission_kernel,
    prepare_kernel,
    scaled_kernel,
)
from .config import MissionConfig
from .simulate import MissionResult, simulate  # noqa: F401 - simulate: the loop, for the pipeline's users
from .worlds import (  # noqa: F401 - the world's assembly is worlds.py's; its names are here for the pipeline's users
    Prior,
    field_drift,
    file_current,
    image_series,
    load_world,
    prior_front,
    prior_knowledge,
    resolve,
    smoothed_prior,
    world_settings,
)


@dataclass
class PipelineResult:
    out: Path
    mission: MissionResult
    kernel: KernelFit | None
    metrics: dict = field(default_factory=dict)
    figures: dict = field(default_factory=dict)
    wall_time_s: float = 0.0


def run_pipeline(
    cfg: MissionConfig,
    out: str | Path,
    *,
    data_dir: Path | None = None,
    world=None,
    kernel: KernelFit | None = None,
    estimator=None,
    report: bool = True,
    figures: bool = True,
    on_kernel: Callable[[str, object], None] | None = None,
    progress: Callable[[float, float], None] | None = None,
    hooks=None,
) -> PipelineResult:
    """World, kernel (trained unless given), simulation into out/log, then (report) metrics, figures (figures) and
    report.

    on_kernel(stage, payload) hears of the kernel: ("start", None) before training, ("fit", StartResult)
    per start, ("done", KernelFit) at the end.  hooks: a driver around each step (simulate's StepHooks)."""
    from ..outputs import check_output_dir

    t0 = time.perf_counter()
    out = check_output_dir(out)
    a = assemble(
        cfg, data_dir, world=world, kernel=kernel, estimator=estimator, save_kernel_to=out / "kernel.json",
        on_kernel=on_kernel, check_route="start and plan",
    )  # fmt: skip
    result = a.simulate(out / "log", progress=progress, hooks=hooks)
    res = PipelineResult(out=out, mission=result, kernel=a.kernel)
    if report:
        from .report import write_report

        res.metrics, res.figures = write_report(out / "log", out, data_dir=data_dir, figures=figures)
    res.wall_time_s = time.perf_counter() - t0
    return res
