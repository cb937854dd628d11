"""A mission end to end, as one library call: world, kernel, estimator, simulation, metrics, figures, report.

`run_pipeline(cfg, out)` is what `bloomtrack mission` runs; benchmarks and tests call it (or its
parts: `load_world`, `prepare_kernel`, `build_estimator`, `simulate`) with the same results.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..data.loader import open_chlorophyll
from ..estimators import GPGradientEstimator, LSQGradientEstimator
from ..gp.training import KernelFit, train_kernel, training_days
from .config import MissionConfig, MissionConfigError
from .simulate import MissionResult, simulate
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


def prepare_kernel(cfg: MissionConfig, data_dir: Path | None, world, progress: Callable | None = None) -> KernelFit:
    """The kernel at the map's scale: cfg.data.kernel if given, else trained on the days before the mission day."""
    d = cfg.data
    if d.kernel:
        return KernelFit.load(resolve(d.kernel, data_dir))
    train_da = open_chlorophyll(resolve(d.training or d.world, data_dir))
    frame = getattr(world, "map", world).frame
    days, frame, _ = training_days(
        train_da, d.day, days_before=d.days_before, n_points=d.training_points, frame=frame, seed=cfg.run.seed
    )
    return train_kernel(
        days,
        cfg.sensor.noise_std,
        n_starts=d.training_starts,
        seed=cfg.run.seed,
        workers=min(2, d.training_starts),
        frame=frame,
        progress=progress,
    )


def kernel_for(
    cfg: MissionConfig,
    data_dir: Path | None,
    world,
    kernel: KernelFit | None = None,
    *,
    estimator_given: bool = False,
    save_to: Path | None = None,
    on_kernel: Callable | None = None,
) -> KernelFit | None:
    """The kernel a mission of cfg flies with, decided here for every driver: the one given; else, when the
    mission needs one (a GP, or the Kalman gradient filter's increments; with its own estimator given, only
    the filter's), cfg.data.kernel or one trained on the days before (prepare_kernel), saved to save_to;
    else None.  on_kernel(stage, payload): ("start", None), ("fit", (k, n, StartResult)), ("done", KernelFit)."""
    if kernel is not None:
        return kernel
    needed = cfg.control.gradient_filter == "kalman" if estimator_given else cfg.needs_kernel()
    if not needed:
        return None
    if on_kernel:
        on_kernel("start", None)
    progress = (lambda k, n, r: on_kernel("fit", (k, n, r))) if on_kernel else None
    kernel = prepare_kernel(cfg, data_dir, world, progress=progress)
    if save_to is not None:
        kernel.save(save_to)
    if on_kernel:
        on_kernel("done", kernel)
    return kernel


def scaled_kernel(kernel: KernelFit, ratio: tuple[float, float]) -> KernelFit:
    """The kernel with its length scales times (east, north) ratios."""
    return replace(kernel, lengthscales_m=(kernel.lengthscales_m[0] * ratio[0], kernel.lengthscales_m[1] * ratio[1]))


def mission_kernel(cfg: MissionConfig, kernel: KernelFit, world) -> KernelFit:
    """The kernel the vehicle uses: a field trial's map kernel shrunk to the trial (length scales times
    metres at sea per map metre)."""
    return scaled_kernel(kernel, world.metres_ratio()) if cfg.trial.enabled else kernel


def estimator_for(cfg: MissionConfig, kernel: KernelFit | None):
    """The configured gradient estimator; a GP needs the kernel at the mission's scale."""
    if cfg.estimator.kind == "gp":
        if kernel is None:
            raise MissionConfigError("estimator.kind = 'gp' needs a kernel (data.kernel, or training data)")
        est = cfg.estimator
        pos = est.position_noise_m if est.position_noise_m is not None else cfg.sensor.gps_noise_m
        refit_every = max(1, round(est.refit_kernel_s * cfg.sensor.rate_hz)) if est.refit_kernel_s else 0
        k = replace(kernel.kernel, nu=est.kernel_nu)  # the images' fit (a 3/2's) as the estimator's Matern
        return GPGradientEstimator(k, est.noise_std, window=est.window, position_noise_m=pos,
                                   refit_every=refit_every, refit_samples=est.refit_samples,
                                   refit_points=est.refit_points)  # fmt: skip
    return LSQGradientEstimator(window=cfg.estimator.lsq_window)


def build_estimator(cfg: MissionConfig, kernel: KernelFit | None, world):
    """The configured gradient estimator for a world, from a kernel at the map's scale."""
    return estimator_for(cfg, mission_kernel(cfg, kernel, world) if kernel is not None else None)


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
    from .plan import validate_route

    t0 = time.perf_counter()
    out = check_output_dir(out)
    world = world if world is not None else load_world(cfg, data_dir)
    validate_route(cfg, world.chart(), "start and plan")
    # the prior front before training: a world file without the days before fails in the first second
    prior = prior_knowledge(cfg, data_dir, world)
    kernel = kernel_for(
        cfg, data_dir, world, kernel, estimator_given=estimator is not None, save_to=out / "kernel.json",
        on_kernel=on_kernel,
    )  # fmt: skip
    estimator = estimator if estimator is not None else build_estimator(cfg, kernel, world)
    result = simulate(
        cfg,
        world,
        estimator,
        out / "log",
        kernel=mission_kernel(cfg, kernel, world) if kernel else None,
        progress=progress,
        prior=prior,
        hooks=hooks,
    )
    res = PipelineResult(out=out, mission=result, kernel=kernel)
    if report:
        from .report import write_report

        res.metrics, res.figures = write_report(out / "log", out, data_dir=data_dir, figures=figures)
    res.wall_time_s = time.perf_counter() - t0
    return res
