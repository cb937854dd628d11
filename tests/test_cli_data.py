from matplotlib.image import imread
from typer.testing import CliRunner

from bloomtrack.cli import app

runner = CliRunner()


def _not_blank(png):
    img = imread(png)
    return img.ndim == 3 and img[..., :3].std() > 0.05


def test_synth_info_plot(tmp_path):
    out = tmp_path / "scen"
    r = runner.invoke(app, ["synth", str(out), "--seed", "3"])
    assert r.exit_code == 0, r.output
    files = sorted(out.glob("*.nc"))
    assert len(files) == 2
    r = runner.invoke(app, ["data", "info", *map(str, files)])
    assert r.exit_code == 0, r.output
    assert "NaN (land/cloud)" in r.output and "2024-05-04" in r.output
    png = tmp_path / "map.png"
    l3 = out / "synthetic_olci_l3_chl_300m_daily.nc"
    r = runner.invoke(app, ["data", "plot", str(l3), "--time", "2024-05-04", "-o", str(png)])
    assert r.exit_code == 0, r.output
    assert png.exists() and _not_blank(png)


def test_info_and_plot_real(real_files, tmp_path):
    model, olci = real_files
    r = runner.invoke(app, ["data", "info", str(model), str(olci)])
    assert r.exit_code == 0, r.output
    assert "27.7 %" in r.output and "OCEANCOLOUR_BAL_CHL_L3_NRT_OBSERVATIONS_009_049" in r.output.replace("\n", "")
    png = tmp_path / "real.png"
    r = runner.invoke(app, ["data", "plot", str(olci), "--time", "2021-04-17", "-o", str(png)])
    assert r.exit_code == 0 and _not_blank(png)


def test_cli_errors_are_clean(tmp_path):
    r = runner.invoke(app, ["data", "info", str(tmp_path / "missing.nc")])
    assert r.exit_code == 2
    assert "missing.nc" in r.output and "Traceback" not in r.output
