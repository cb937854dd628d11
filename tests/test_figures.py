"""The report's figures carry what a reader needs: legends for front, land, start and end, colour
bars with units, the time of a zoom, and a sensible extent when the front is never reached."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import pytest

from bloomtrack import plots
from bloomtrack.mission import load_config
from bloomtrack.mission.pipeline import run_pipeline
from bloomtrack.mission.report import write_report
from conftest import LOW_RES_KERNEL, SYNTHETIC_KERNEL

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def captured(monkeypatch):
    """The figures the report draws, by file name, before they are saved and closed."""
    figs = {}
    real = plots.save_figure

    def keep(fig, out):
        figs[Path(out).name] = fig
        fig.canvas.draw()
        return real(fig, out)

    monkeypatch.setattr(plots, "save_figure", keep)
    return figs


def _legend_texts(ax) -> set[str]:
    leg = ax.get_legend()
    return {t.get_text() for t in leg.get_texts()} if leg is not None else set()


def _colourbar_labels(fig) -> list[str]:
    return [ax.get_ylabel() for ax in fig.axes if ax.get_label() == "<colorbar>"]


def _mission(real_files, tmp_path, *overrides):
    _, olci = real_files
    cfg = load_config(ROOT / "configs" / "paper_mission.toml", list(overrides))
    return run_pipeline(cfg, tmp_path, data_dir=olci.parent, kernel=LOW_RES_KERNEL, report=False)


def test_overview_and_zooms_of_a_tracking_mission(real_files, tmp_path, captured):
    res = _mission(real_files, tmp_path, "limits.max_time_s=5400")
    write_report(res.mission.logdir, tmp_path, data_dir=real_files[1].parent)
    ov = captured["overview.png"]
    assert {"land", "front 7.45 mg m$^{-3}$", "AUV trajectory", "start", "end"} <= _legend_texts(ov.axes[0])
    assert "chlorophyll-a (mg m$^{-3}$)" in _colourbar_labels(ov)
    zooms = captured["zooms.png"]
    panels = [ax for ax in zooms.axes if ax.get_label() != "<colorbar>"]
    assert len(panels) == 2 and all(" h)" in ax.get_title() and "t = " in ax.get_title() for ax in panels)
    assert len([lab for lab in _colourbar_labels(zooms) if "mg m" in lab]) == 2
    for bar in (ax for ax in zooms.axes if ax.get_label() == "<colorbar>"):  # a zoom's narrow range: 3+ plain ticks
        labels = [tick.get_text() for tick in bar.get_yticklabels()]
        assert len(labels) >= 3 and all(lab.replace(".", "").isdigit() for lab in labels), labels
    for ax in panels:  # a map, not a strip: neither side under half the other (in metres)
        (w, e), (s, n) = ax.get_xlim(), ax.get_ylim()
        ratio = (e - w) * 0.477 / (n - s)  # cos(61.5 deg)
        assert 0.5 <= ratio <= 2.0, ratio
    plt.close("all")


def test_a_mission_that_never_reaches_the_front_shows_where_it_was(real_files, tmp_path, captured):
    res = _mission(real_files, tmp_path, "limits.max_time_s=300", "plan.seek=bearing")
    metrics, _ = write_report(res.mission.logdir, tmp_path, data_dir=real_files[1].parent)
    assert not metrics["reached_front"]
    ax = captured["overview.png"].axes[0]
    (w, e), (s, n) = ax.get_xlim(), ax.get_ylim()
    ratio = (e - w) * 0.477 / (n - s)
    assert 0.5 <= ratio <= 2.0, ratio
    # the day's front is drawn inside the frame: a black line with a vertex in view
    fronts = [ln for ln in ax.get_lines() if ln.get_color() == "black" and len(ln.get_xdata()) > 1]
    inside = [
        ((ln.get_xdata() > w) & (ln.get_xdata() < e) & (ln.get_ydata() > s) & (ln.get_ydata() < n)).any()
        for ln in fronts
    ]
    assert any(inside)
    plt.close("all")


def test_a_mission_without_figures_writes_its_metrics_and_report_draws_them_later(synthetic_scenario, tmp_path):
    """bloomtrack mission --no-figures: the log, metrics.json and report.md (which says how to draw them), no
    figure; `bloomtrack report` on the log then draws them, with the same metrics."""
    import json

    from typer.testing import CliRunner

    from bloomtrack.cli import app

    s = synthetic_scenario
    SYNTHETIC_KERNEL.save(tmp_path / "kernel.json")
    world = [f"data.world={json.dumps(str(s.l3_path))}", f"data.day={json.dumps(s.mission_day)}",
             f"data.kernel={json.dumps(str(tmp_path / 'kernel.json'))}", f"start.lat={s.start_lat}",
             f"start.lon={s.start_lon}", f"start.bearing_deg={(90.0 - s.start_heading_deg) % 360.0}"]  # fmt: skip
    runner = CliRunner()
    out = tmp_path / "m"
    args = ["mission", "-o", str(out), "--no-figures", "--set", "limits.max_time_s=300"]
    r = runner.invoke(app, args + [a for kv in world for a in ("--set", kv)])
    assert r.exit_code == 0, r.output
    assert (out / "log").is_dir() and not list(out.glob("*.png"))
    assert "--no-figures" in (out / "report.md").read_text()
    metrics = json.loads((out / "metrics.json").read_text())
    r = runner.invoke(app, ["report", str(out / "log"), "-o", str(tmp_path / "r")])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (tmp_path / "r").glob("*.png")) == [
        "bloom_map.png", "branches.png", "overview.png", "timeseries.png", "zooms.png"
    ]  # fmt: skip
    again = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert {k: v for k, v in again.items() if k != "steps_per_second"} == {
        k: v for k, v in metrics.items() if k != "steps_per_second"
    }
