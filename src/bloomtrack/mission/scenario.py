"""The built-in scenario: synthesise the data, then a mission config that points at it."""

from __future__ import annotations

from pathlib import Path

from ..data.synthetic import generate
from .config import MissionConfig, load_config

SYNTHETIC_DURATION_S = 6 * 3600.0  # about 1.2 h to reach the front, then following it


def synthetic_config(
    outdir: str | Path, seed: int = 0, overrides: list[str] | None = None, plan: str | Path | None = None
) -> MissionConfig:
    """Write the synthetic scenario under outdir/scenario and return a validated mission config for it.  The
    overrides and the plan are checked first: a bad one is refused before anything is written."""
    load_config(None, list(overrides or []), plan=plan)
    scen = generate(Path(outdir) / "scenario", seed=seed)
    base = [
        f'data.world="{scen.l3_path}"',
        f'data.training="{scen.model_path}"',
        f'data.day="{scen.mission_day}"',
        f"data.synthetic_seed={seed}",
        f"start.lat={scen.start_lat!r}",
        f"start.lon={scen.start_lon!r}",
        f"start.bearing_deg={(90.0 - scen.start_heading_deg) % 360.0!r}",
        f"limits.max_time_s={SYNTHETIC_DURATION_S}",
    ]
    return load_config(None, list(overrides or []), plan=plan, base=load_config(None, base))
