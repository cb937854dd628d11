"""An offline base map for the console: a PNG or JPEG chart in lon/lat degrees (EPSG:4326) with its ESRI world
file beside it (`chart.png` + `chart.pgw` / `chart.pngw` / `chart.wld`), as QGIS's "export map to image" or
GDAL (`gdal_translate -of PNG -co WORLDFILE=YES`, after `gdalwarp -t_srs EPSG:4326`) write it.  The console's
map is equirectangular in lon/lat, so such an image lies on it exactly, under the data's layers, with no
tiles and no network.

A world file is six numbers, one a line: the pixel's width in x (A), two rotation terms (D, B), the pixel's
height in y (E, negative for a north-up image), and the centre of the upper-left pixel (C, F).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError

MEDIA_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}
WORLD_FILE_SUFFIXES = {  # the world file's names for each image suffix, in the order GDAL and QGIS use them
    ".png": (".pgw", ".pngw", ".wld"),
    ".jpg": (".jgw", ".jpgw", ".wld"),
    ".jpeg": (".jgw", ".jpegw", ".wld"),
}


class BaseMapError(InputError):
    """A base map that cannot be placed: the message names the file and what was expected."""


@dataclass(frozen=True)
class BaseMap:
    """The image's bytes, its media type, and its bounds [[south, west], [north, east]] in degrees."""

    name: str
    data: bytes
    media_type: str
    bounds: tuple[tuple[float, float], tuple[float, float]]


def world_file(image: Path) -> Path:
    """The world file of an image: beside it, with the same stem; BaseMapError when there is none."""
    for suffix in WORLD_FILE_SUFFIXES[image.suffix.lower()]:
        for candidate in (image.with_suffix(suffix), image.with_suffix(suffix.upper())):
            if candidate.is_file():
                return candidate
    names = ", ".join(image.with_suffix(s).name for s in WORLD_FILE_SUFFIXES[image.suffix.lower()])
    raise BaseMapError(f"{image}: no world file beside it ({names}): the map cannot be placed")


def image_bounds(world: Path, width: int, height: int) -> tuple[tuple[float, float], tuple[float, float]]:
    """[[south, west], [north, east]] of a north-up image of width x height pixels from its world file."""
    try:
        a, d, b, e, c, f = (float(line) for line in world.read_text().split())
    except ValueError:
        raise BaseMapError(f"{world}: a world file is six numbers, one a line (A, D, B, E, C, F)") from None
    if d != 0.0 or b != 0.0:
        raise BaseMapError(f"{world}: a rotated image (D = {d:g}, B = {b:g}); expected a north-up one (D = B = 0)")
    if not (a > 0.0 and e < 0.0):
        raise BaseMapError(f"{world}: pixel size A = {a:g}, E = {e:g}; expected A > 0 and E < 0 (north up)")
    west, north = c - a / 2.0, f - e / 2.0  # (C, F) is the upper-left pixel's centre
    east, south = west + a * width, north + e * height
    if not (-180.0 <= west < east <= 360.0 and -90.0 <= south < north <= 90.0):
        raise BaseMapError(
            f"{world}: bounds {west:g}, {south:g}, {east:g}, {north:g} are not lon/lat degrees; expected an image in "
            "EPSG:4326 (gdalwarp -t_srs EPSG:4326 first)"
        )
    return (south, west), (north, east)


def load_base_map(path: str | Path) -> BaseMap:
    """The image at path and its world file, checked: a PNG or JPEG, north up, in lon/lat degrees."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    media_type = MEDIA_TYPES.get(path.suffix.lower())
    if media_type is None:
        raise BaseMapError(f"{path}: a base map is a PNG or JPEG image (.png, .jpg) with a world file")
    if not path.is_file():
        raise BaseMapError(f"{path}: no such image")
    try:
        with Image.open(path) as im:
            width, height = im.size
            kind = im.format
    except (UnidentifiedImageError, OSError) as exc:
        raise BaseMapError(f"{path}: not a readable image ({exc})") from None
    if MEDIA_TYPES.get(f".{kind.lower()}") != media_type:
        raise BaseMapError(f"{path}: a {kind} image named {path.suffix}; expected {media_type}")
    bounds = image_bounds(world_file(path), width, height)
    return BaseMap(path.name, path.read_bytes(), media_type, bounds)
