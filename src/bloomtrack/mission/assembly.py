"""One mission assembly for every driver (simulation, fleet, sweep, replay, bridge, console): from a config, the
world, the prior knowledge, the kernel (the one rule for when a mission needs one: `kernel_for`), the gradient
estimator and the tracker core.

    a = assemble(cfg, data_dir)        # world, prior, kernel (loaded or trained), estimator
    a.simulate(logdir)                 # the simulation loop (simulate.py) on them
    core = a.core()                    # or the tracker core alone, for a live or replay driver
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from ..data.loader import open_chlorophyll
from ..estimators import GPGradientEstimator, LSQGradientEstimator
from ..geo import LocalFrame
from ..gp.training import KernelFit, train_kernel, training_days
from .config import MissionConfig, MissionConfigError
from .core import TrackerCore
from .simulate import MissionResult, simulate
from .worlds import Prior, load_world, prior_knowledge, resolve


@dataclass(frozen=True)
class Assembly:
    """What a mission of cfg flies with.  world: the World (None: a log's decisions recomputed, no chart);
    kernel: at the map's scale, as loaded or trained (None: none needed); mission_kernel: at the mission's
    scale (a field trial's shrunk to the trial), the estimator's and the Kalman filter's."""

    cfg: MissionConfig
    world: object | None
    frame: LocalFrame
    prior: Prior | None
    kernel: KernelFit | None
    mission_kernel: KernelFit | None
    estimator: object

    def core(self, **kw) -> TrackerCore:
        """The tracker core on this assembly (kw: TrackerCore's autostart, tick_every_step)."""
        chart = self.world.chart() if self.world is not None else None
        mk = self.mission_kernel
        return TrackerCore(
            self.cfg, self.estimator, chart, self.frame, kernel=mk.kernel if mk else None, prior=self.prior, **kw
        )

    def simulate(self, logdir: str | Path, **kw) -> MissionResult:
        """The simulated mission (simulate.simulate's progress, hooks, meta_extra, core ...) into logdir."""
        kernel, prior = self.mission_kernel, self.prior
        return simulate(self.cfg, self.world, self.estimator, logdir, kernel=kernel, prior=prior, **kw)

    def for_vehicle(self, cfg: MissionConfig, world) -> Assembly:
        """A fleet's vehicle: its own config, its view of the world and its own estimator; the fleet's kernel
        and prior."""
        return assemble(cfg, world=world, kernel=self.kernel, prior=self.prior, needed=False)


def assemble(
    cfg: MissionConfig,
    data_dir: Path | None = None,
    *,
    world=None,
    kernel: KernelFit | None = None,
    estimator=None,
    prior: Prior | None = None,
    needed: bool | None = None,
    save_kernel_to: Path | None = None,
    on_kernel: Callable | None = None,
    check_route: str | None = None,
) -> Assembly:
    """The world (loaded unless given), the route checked against its chart (check_route: what the error
    names), the prior knowledge (before training: a world file without the days before fails in the first
    second), the kernel (kernel_for: needed, save_kernel_to, on_kernel) and the estimator (unless given)."""
    world = world if world is not None else load_world(cfg, data_dir)
    if check_route is not None:
        from .plan import validate_route

        validate_route(cfg, world.chart(), check_route)
    prior = prior if prior is not None else prior_knowledge(cfg, data_dir, world)
    kernel = kernel_for(
        cfg, data_dir, world, kernel, estimator_given=estimator is not None, needed=needed, save_to=save_kernel_to,
        on_kernel=on_kernel,
    )  # fmt: skip
    mk = mission_kernel(cfg, kernel, world) if kernel is not None else None
    estimator = estimator if estimator is not None else estimator_for(cfg, mk)
    return Assembly(cfg, world, world.frame, prior, kernel, mk, estimator)


def recomputing(cfg: MissionConfig, frame: LocalFrame, kernel: KernelFit | None, prior: Prior | None) -> Assembly:
    """A log's decisions recomputed (replay): no world and no chart, the log's frame, its kernel (at the
    mission's scale already) and prior."""
    return Assembly(cfg, None, frame, prior, None, kernel, estimator_for(cfg, kernel))


def prepare_kernel(cfg: MissionConfig, data_dir: Path | None, world, progress: Callable | None = None) -> KernelFit:
    """The kernel at the map's scale: cfg.data.kernel if given, else trained on the days before the mission day."""
    d = cfg.data
    if d.kernel:
        return KernelFit.load(resolve(d.kernel, data_dir))
    train_da = open_chlorophyll(resolve(d.training or d.world, data_dir))
    frame = world.source_map.frame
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
    needed: bool | None = None,
    save_to: Path | None = None,
    on_kernel: Callable | None = None,
) -> KernelFit | None:
    """The kernel a mission of cfg flies with, decided here for every driver: the one given; else, when the
    mission needs one (a GP, or the Kalman gradient filter's increments; with its own estimator given, only
    the filter's; `needed`: the driver's own reason, a console's bloom map or a study's estimators),
    cfg.data.kernel or one trained on the days before (prepare_kernel), saved to save_to; else None.
    on_kernel(stage, payload): ("start", None), ("fit", (k, n, StartResult)), ("done", KernelFit)."""
    if kernel is not None:
        return kernel
    if needed is None:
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
