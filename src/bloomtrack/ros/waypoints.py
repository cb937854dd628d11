"""Live waypoints as the vehicle's behaviour tree reads them.

SMaRC's behaviour tree takes a GotoWaypoint on `smarc_bt/live_wp/wp` (smarc_bt `A_ReadWaypoint`): with
`pose.header.frame_id == "latlon"` it converts `lat`, `lon` to UTM itself; any other frame is taken as UTM
already, and a UTM waypoint at x = y = 0 is dropped as empty ("Empty wp!").  SMaRC's own 2022 tracker
(smarc_algal_bloom_tracking/publishers.py) filled UTM x, y (from the vehicle's LatLonToUTM service) with
frame "utm".  `fill` fills a waypoint the way a profile's vehicle reads it (UTM from pyproj, in the zone
of the position, for "utm"; both forms carry lat/lon too), with a unit quaternion for the heading;
`read` is the tree's reading of one (lat, lon of the target, or None where the tree drops it) and
`smarc_bt_accepts` its acceptance rule with the reason.
"""

from __future__ import annotations

import math
from functools import cache

from .profiles import VehicleProfile


def utm_zone(lon: float, lat: float) -> tuple[int, bool]:
    """(zone number, northern hemisphere) of the standard UTM zone holding (lon, lat)."""
    return int((lon + 180.0) // 6.0) % 60 + 1, lat >= 0.0


@cache
def _utm(zone: int, north: bool):
    from pyproj import Transformer

    epsg = (32600 if north else 32700) + zone
    return Transformer.from_crs("EPSG:4326", f"EPSG:{epsg}", always_xy=True)


def lonlat_to_utm(lon: float, lat: float, zone: tuple[int, bool] | None = None) -> tuple[float, float]:
    """Easting, northing (m) of (lon, lat) in a UTM zone (by default the position's own)."""
    x, y = _utm(*(zone or utm_zone(lon, lat))).transform(lon, lat)
    return float(x), float(y)


def utm_to_lonlat(x: float, y: float, zone: tuple[int, bool]) -> tuple[float, float]:
    lon, lat = _utm(*zone).transform(x, y, direction="INVERSE")
    return float(lon), float(lat)


def heading_quaternion(course_rad: float) -> dict:
    """The unit quaternion of a yaw (rad, counter-clockwise from east: ENU, as the vehicle's UTM frame)."""
    c = course_rad if math.isfinite(course_rad) else 0.0
    return {"x": 0.0, "y": 0.0, "z": math.sin(c / 2.0), "w": math.cos(c / 2.0)}


def fill(
    profile: VehicleProfile, lon: float, lat: float, course_rad: float, speed_m_s: float, header: dict, name: str
) -> dict:
    """A GotoWaypoint (plain dict) to (lon, lat), filled as the profile's vehicle reads it: frame "latlon"
    (lat, lon) or "utm" (pose x, y in the position's UTM zone, lat, lon too); the profile's fixed fields
    (tolerance, depth and speed control); the commanded speed; the heading as a unit quaternion."""
    position = {"x": 0.0, "y": 0.0, "z": 0.0}
    frame = profile.waypoint_frame
    if frame == "utm":
        position["x"], position["y"] = lonlat_to_utm(lon, lat)
    msg = {
        "pose": {
            "header": {**header, "frame_id": frame},
            "pose": {"position": position, "orientation": heading_quaternion(course_rad)},
        },
        "travel_speed": float(speed_m_s),
        "lat": float(lat),
        "lon": float(lon),
        **profile.wp_fields,
    }
    fields = profile.typestore().fielddefs[profile.msgtype("wp")][1]
    names = {f for f, _ in fields}
    if "name" in names:
        msg["name"] = name
    return {k: v for k, v in msg.items() if k in names}


def smarc_bt_accepts(msg: dict, zone: tuple[int, bool] | None = None) -> tuple[bool, str]:
    """smarc_bt's A_ReadWaypoint on one waypoint (plain dict): (taken, why not).  A "latlon" waypoint needs a
    valid lat, lon; any other frame is UTM, and x = y = 0 there is "Empty wp!".  Beyond the tree's rule, as
    its controllers need: a finite pose, a unit quaternion, and (zone given) a UTM pose that is the lat, lon
    it carries, within 1 m."""
    pose = msg.get("pose", {})
    frame = pose.get("header", {}).get("frame_id", "")
    p = pose.get("pose", {}).get("position", {})
    q = pose.get("pose", {}).get("orientation", {})
    x, y = float(p.get("x", 0.0)), float(p.get("y", 0.0))
    lat, lon = float(msg.get("lat", 0.0)), float(msg.get("lon", 0.0))
    norm = math.sqrt(sum(float(q.get(k, 0.0)) ** 2 for k in "xyzw"))
    if abs(norm - 1.0) > 1e-6:
        return False, f"orientation is not a unit quaternion (norm {norm:g})"
    if frame == "latlon":
        if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 360):
            return False, f"latlon waypoint with lat {lat}, lon {lon}"
        return True, ""
    if x == 0.0 and y == 0.0:
        return False, f"Empty wp! (frame {frame!r} is read as UTM, and x = y = 0)"
    if not (math.isfinite(x) and math.isfinite(y)):
        return False, "UTM waypoint with a non-finite pose"
    if zone is not None:
        ulon, ulat = utm_to_lonlat(x, y, zone)
        ex, ey = lonlat_to_utm(lon, lat, zone)
        if math.hypot(ex - x, ey - y) > 1.0:
            return False, f"UTM pose ({ulon:.6f}, {ulat:.6f}) is not the waypoint's lat, lon ({lon:.6f}, {lat:.6f})"
    return True, ""


def read(msg: dict, zone: tuple[int, bool]) -> tuple[float, float] | None:
    """The target (lon, lat) the vehicle's tree takes from a waypoint, or None where it drops it; a UTM pose
    is read in the vehicle's zone (SMaRC's /utm_zone parameter)."""
    ok, _ = smarc_bt_accepts(msg)
    if not ok:
        return None
    if msg.get("pose", {}).get("header", {}).get("frame_id") == "latlon":
        return float(msg["lon"]), float(msg["lat"])
    p = msg["pose"]["pose"]["position"]
    return utm_to_lonlat(float(p["x"]), float(p["y"]), zone)
