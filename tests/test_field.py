import numpy as np
import pytest
import xarray as xr

from bloomtrack.data import open_chlorophyll
from bloomtrack.field import Field
from bloomtrack.geo import LocalFrame
from conftest import central_difference_gradient

FRAME = LocalFrame(61.5, 21.0)


def _analytic_image(fn, half_m=20_000.0, spacing_m=300.0):
    """A lon/lat grid around FRAME's origin holding fn(x, y) of the nodes' metric positions."""
    lon_min, lat_min = FRAME.to_lonlat(-half_m, -half_m)
    lon_max, lat_max = FRAME.to_lonlat(half_m, half_m)
    lat = np.arange(lat_min, lat_max, spacing_m / 111_320)
    lon = np.arange(lon_min, lon_max, spacing_m / (111_320 * np.cos(np.radians(61.5))))
    x, y = FRAME.to_xy(*np.meshgrid(lon, lat))
    return xr.DataArray(fn(x, y), dims=("lat", "lon"), coords={"lat": lat, "lon": lon})


def test_plane_value_and_gradient_exact():
    a, b, c = 2e-4, -1e-4, 5.0
    field = Field(_analytic_image(lambda x, y: a * x + b * y + c), frame=FRAME)
    pts = np.random.default_rng(0).uniform(-15_000, 15_000, (200, 2))
    assert np.allclose(field.value(pts), a * pts[:, 0] + b * pts[:, 1] + c, atol=2e-3)
    g = field.gradient(pts)
    # the grid is a plane in (lon, lat) only approximately; grid accuracy is about 1e-3 relative
    assert np.allclose(g[:, 0], a, rtol=2e-3) and np.allclose(g[:, 1], b, rtol=5e-3, atol=1e-7)


def test_gradient_matches_finite_differences_of_value():
    field = Field(_analytic_image(lambda x, y: 5 + 3 * np.tanh((x + 0.3 * y) / 2000.0)), frame=FRAME)
    rng = np.random.default_rng(1)
    pts = rng.uniform(-10_000, 10_000, (300, 2))
    fd = central_difference_gradient(field.value, pts, h_m=0.05)
    g = field.gradient(pts)
    scale = np.abs(g).max()
    # away from cell edges (where the bilinear gradient jumps) the two agree closely
    close = np.abs(fd - g).max(axis=1) < 1e-3 * scale
    assert close.mean() > 0.95


def test_tanh_front_distance_and_gradient_direction():
    # front: x = 1000 m, a tanh profile across it, values 2..12 around 7
    field = Field(_analytic_image(lambda x, y: 7 + 5 * np.tanh((x - 1000.0) / 1500.0)), frame=FRAME)
    pts = np.column_stack([np.linspace(-8000, 8000, 41), np.linspace(-5000, 5000, 41)])
    d = field.distance_to_front(pts, 7.0)
    assert np.allclose(d, np.abs(pts[:, 0] - 1000.0), atol=30.0)  # grid accuracy (300 m cells)
    g = field.gradient(pts)
    angle = np.arctan2(g[:, 1], g[:, 0])
    assert np.max(np.abs(angle)) < 0.02
    lines = field.front(7.0)
    assert len(lines) == 1
    assert np.allclose(lines[0].xy[:, 0], 1000.0, atol=30.0)
    assert np.allclose(field.value(lines[0].xy), 7.0, atol=1e-6)


def test_off_grid_and_nan_cells_give_nan_not_exceptions():
    img = _analytic_image(lambda x, y: np.where(x > 5000, np.nan, 1.0 + 0 * x))
    field = Field(img, frame=FRAME)
    out = field.value([[1e7, 0.0], [8000.0, 0.0], [0.0, 0.0], [np.nan, 0.0]])
    assert np.isnan(out[0]) and np.isnan(out[1]) and out[2] == pytest.approx(1.0) and np.isnan(out[3])
    g = field.gradient([[1e7, 0.0], [8000.0, 0.0]])
    assert np.all(np.isnan(g))
    assert list(field.is_water([[0.0, 0.0], [8000.0, 0.0], [1e7, 0.0]])) == [True, False, False]
    assert np.isnan(field.value([0.0, 1e9]))  # single point API returns a scalar


def test_no_front_gives_infinite_distance():
    field = Field(_analytic_image(lambda x, y: 1.0 + 0 * x), frame=FRAME)
    assert field.front(7.45) == []
    assert np.isinf(field.distance_to_front([[0.0, 0.0]], 7.45)[0])


def test_real_olci_front_on_17_april(real_files):
    _, olci = real_files
    da = open_chlorophyll(olci)
    field = Field.from_dataarray(da, day="2021-04-17")
    lines = field.front(7.45)
    assert lines and lines[0].length_m > 50_000
    on_front = lines[0].xy[::10]
    v = field.value(on_front)
    # vertices on the edge of a cloud cell read NaN (the cell beside them has a NaN corner)
    assert np.isfinite(v).mean() > 0.9
    assert np.allclose(v[np.isfinite(v)], 7.45, atol=1e-6)
    on_front = on_front[np.isfinite(v)]
    # crossing: a step either way along the gradient lands on both sides of 7.45
    g = field.gradient(on_front)
    ok = np.all(np.isfinite(g), axis=1) & (np.hypot(*g.T) > 0)
    unit = g[ok] / np.hypot(*g[ok].T)[:, None]
    above = field.value(on_front[ok] + 20 * unit)
    below = field.value(on_front[ok] - 20 * unit)
    valid = np.isfinite(above) & np.isfinite(below)
    assert np.mean((above[valid] > 7.45) & (below[valid] < 7.45)) > 0.9
    # land mask: clouds (NaN on one day only) are not land
    assert field.land_mask.mean() < np.isnan(field.values).mean()


def test_scalar_fast_path_equals_the_array_path():
    field = Field(
        _analytic_image(lambda x, y: np.where(x > 5000, np.nan, 7 + np.sin(x / 900.0) * np.cos(y / 700.0))), frame=FRAME
    )
    pts = np.random.default_rng(5).uniform(-25_000, 25_000, (500, 2))
    vec = field.value(pts)
    scal = np.array([field.value_at(x, y) for x, y in pts])
    np.testing.assert_array_equal(np.isnan(vec), np.isnan(scal))
    ok = np.isfinite(vec)
    assert ok.sum() > 100 and (~ok).sum() > 100
    np.testing.assert_allclose(scal[ok], vec[ok], rtol=1e-12)


def test_the_bicubic_world_is_c1_and_its_gradient_at_nodes_is_the_central_difference(real_files):
    """The real 17 April image: the gradient is the exact derivative of the value everywhere (finite
    differences agree, also across cell edges, where the bilinear world's derivative jumps), and at the
    grid nodes it is numpy.gradient of the grid in metres (the reference code's truth), up to the local
    frame's meridian convergence (the frame's north is not the grid's north away from its centre)."""
    _, olci = real_files
    da = open_chlorophyll(olci)
    cubic = Field.from_dataarray(da, day="2021-04-17")
    linear = Field.from_dataarray(da, day="2021-04-17", interpolation="bilinear")
    rng = np.random.default_rng(4)
    water = np.argwhere(np.isfinite(cubic.values[1:-1, 1:-1])) + 1
    pick = water[rng.choice(len(water), 400, replace=False)]
    # points on cell edges (half the cases) and inside cells
    fi = pick[:, 1] + np.where(rng.random(400) < 0.5, 0.0, rng.uniform(0.1, 0.9, 400))
    fj = pick[:, 0] + rng.uniform(0.1, 0.9, 400)
    lon = np.interp(fi, np.arange(cubic.lon.size), cubic.lon)
    lat = np.interp(fj, np.arange(cubic.lat.size), cubic.lat)
    pts = np.column_stack(cubic.frame.to_xy(lon, lat))
    h = 0.05  # metres; the cells are 300 m (on an edge the central difference errs by O(h): the curvature jumps)
    for field, expect_close in ((cubic, True), (linear, False)):
        fd = np.stack(
            [
                (field.value(pts + [h, 0]) - field.value(pts - [h, 0])) / (2 * h),
                (field.value(pts + [0, h]) - field.value(pts - [0, h])) / (2 * h),
            ],
            axis=-1,
        )
        g = field.gradient(pts)
        ok = np.all(np.isfinite(fd) & np.isfinite(g), axis=1)
        rel = np.hypot(*(fd - g)[ok].T) / np.hypot(*g[ok].T)
        assert ok.sum() > 300
        if expect_close:
            assert np.percentile(rel, 99) < 1e-3
        else:
            assert np.mean(rel > 0.05) > 0.2  # the bilinear derivative jumps at the edges
    # at the nodes: the metric central difference
    nodes = pick[:100]
    node_xy = np.column_stack(cubic.frame.to_xy(cubic.lon[nodes[:, 1]], cubic.lat[nodes[:, 0]]))
    g = cubic.gradient(node_xy)
    mx, my = cubic.frame.metres_per_degree()
    dlat_m = np.gradient(cubic.lat) * my
    dlon_m = np.gradient(cubic.lon) * mx * np.cos(np.radians(cubic.lat))[:, None] / np.cos(np.radians(cubic.frame.lat0))
    gy_ref, gx_ref = np.gradient(cubic.values, axis=0) / dlat_m[:, None], np.gradient(cubic.values, axis=1) / dlon_m
    ref = np.column_stack([gx_ref[nodes[:, 0], nodes[:, 1]], gy_ref[nodes[:, 0], nodes[:, 1]]])
    ok = np.all(np.isfinite(ref), axis=1) & np.all(np.isfinite(g), axis=1)
    angle = np.abs(np.angle((g[ok, 0] + 1j * g[ok, 1]) / (ref[ok, 0] + 1j * ref[ok, 1])))
    assert ok.sum() > 80 and np.max(angle) < 0.012  # the convergence: under 0.7 deg on this map
    np.testing.assert_allclose(np.hypot(*g[ok].T), np.hypot(*ref[ok].T), rtol=0.01)


def test_the_papers_truth_is_the_reference_plotters_interpolated_node_directions(real_files):
    """field.PaperTruth against the reference's own recipe, written here with numpy and scipy as the
    plotter (gp4aes Plotter.gradient_comparison) writes it: np.gradient of the grid, normalised at the nodes,
    each component read with RegularGridInterpolator((lon, lat), ...) linear; but per metre east and north
    (the plotter's index units turned into metres with pyproj's metres per degree at each node)."""
    from scipy.interpolate import RegularGridInterpolator

    from bloomtrack.geo import metres_per_degree_at

    _, olci = real_files
    field = Field.from_dataarray(open_chlorophyll(olci), day="2021-04-17")
    lon, lat, v = field.lon, field.lat, field.values
    # the plotter's np.gradient(chl), in index units, per degree of the axes' spacing (np.gradient with the
    # float32 axes as coordinates would add their round-off); NaN beside NaN nodes (one-sided in PaperTruth)
    d_lat, d_lon = np.gradient(v)
    d_lat, d_lon = d_lat / np.gradient(lat)[:, None], d_lon / np.gradient(lon)[None, :]
    lon2, lat2 = np.meshgrid(lon, lat)
    mx, my = metres_per_degree_at(lon2.ravel(), lat2.ravel())
    gx, gy = d_lon / mx.reshape(v.shape), d_lat / my.reshape(v.shape)
    n = np.hypot(gx, gy)
    with np.errstate(invalid="ignore"):
        ref = [RegularGridInterpolator((lon, lat), (c / n).T, bounds_error=False) for c in (gx, gy)]
    rng = np.random.default_rng(3)  # near the frame's origin, where its axes are east and north (to 1e-3 rad)
    plon = field.frame.lon0 + rng.uniform(-0.08, 0.08, 4000)
    plat = field.frame.lat0 + rng.uniform(-0.08, 0.08, 4000)
    want = np.column_stack([r((plon, plat)) for r in ref])
    x, y = field.frame.to_xy(plon, plat)
    got = field.paper_gradient(np.column_stack([x, y]))
    both = np.all(np.isfinite(want), axis=1) & np.all(np.isfinite(got), axis=1)
    assert both.sum() > 2000
    # the blends of the nodes' unit vectors agree component by component (the frame's axes are within 2e-3 rad
    # of east and north here); their directions too, but where the four nodes point apart and the blend is short
    assert np.max(np.abs(got[both] - want[both])) < 3e-3
    ang = np.abs(np.arctan2(got[both, 1], got[both, 0]) - np.arctan2(want[both, 1], want[both, 0]))
    ang = np.minimum(ang, 2 * np.pi - ang)
    assert np.median(ang) < 1e-3
    # at a node it is the central difference's direction, unit length; where the world's derivative and the
    # paper's truth part is inside the cells
    i, j = int(np.searchsorted(lon, field.frame.lon0)), int(np.searchsorted(lat, field.frame.lat0))
    p = field.paper_gradient(np.column_stack(field.frame.to_xy(lon[i], lat[j])))[0]
    assert np.hypot(p[0], p[1]) == pytest.approx(1.0, abs=1e-6)
    assert np.arctan2(p[1], p[0]) == pytest.approx(np.arctan2(gy[j, i], gx[j, i]), abs=2e-3)
