import numpy as np
import pyproj

from bloomtrack.geo import LocalFrame


def test_round_trip_under_a_millimetre_over_100_km():
    frame = LocalFrame(61.5, 21.0)
    rng = np.random.default_rng(0)
    x = rng.uniform(-100_000, 100_000, 2000)
    y = rng.uniform(-100_000, 100_000, 2000)
    lon, lat = frame.to_lonlat(x, y)
    x2, y2 = frame.to_xy(lon, lat)
    assert np.max(np.hypot(x2 - x, y2 - y)) < 1e-3


def test_origin_and_axes():
    frame = LocalFrame(61.5, 21.0)
    x, y = frame.to_xy(21.0, 61.5)
    assert abs(x) < 1e-6 and abs(y) < 1e-6
    x, y = frame.to_xy(21.1, 61.5)
    assert x > 5000 and abs(y) < 100  # east is +x
    x, y = frame.to_xy(21.0, 61.6)
    assert abs(x) < 1e-6 and y > 11_000  # north is +y


def test_distances_agree_with_geod_within_0_1_percent_over_50_km():
    frame = LocalFrame(61.5, 21.0)
    geod = pyproj.Geod(ellps="WGS84")
    rng = np.random.default_rng(1)
    lon1, lat1 = frame.to_lonlat(rng.uniform(-25_000, 25_000, 500), rng.uniform(-25_000, 25_000, 500))
    lon2, lat2 = frame.to_lonlat(rng.uniform(-25_000, 25_000, 500), rng.uniform(-25_000, 25_000, 500))
    _, _, d_geod = geod.inv(lon1, lat1, lon2, lat2)
    x1, y1 = frame.to_xy(lon1, lat1)
    x2, y2 = frame.to_xy(lon2, lat2)
    d_frame = np.hypot(x2 - x1, y2 - y1)
    keep = d_geod > 1000
    assert np.max(np.abs(d_frame[keep] / d_geod[keep] - 1)) < 1e-3
    # and a single 50 km leg across the frame
    la, pa = frame.to_lonlat(-25_000.0, 0.0)
    lb, pb = frame.to_lonlat(25_000.0, 0.0)
    assert abs(geod.inv(la, pa, lb, pb)[2] / 50_000.0 - 1) < 1e-3


def test_vectorised_shapes():
    frame = LocalFrame(61.5, 21.0)
    lon = np.full((3, 4), 21.0)
    lat = np.full((3, 4), 61.5)
    x, y = frame.to_xy(lon, lat)
    assert x.shape == (3, 4) and y.shape == (3, 4)
