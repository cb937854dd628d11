"""Download a CMEMS subset with the Copernicus Marine toolbox into a cache directory, atomically.

The toolbox (``pip install 'bloomtrack[cmems]'``) does the download; this module checks the
preconditions first (toolbox importable, credentials present) so a user without them is told what
to do at once, and writes into a temporary file that is renamed only when the download succeeded
and the file opens as chlorophyll.  An interrupted or failed download leaves nothing half-written.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from .loader import DataError, open_chlorophyll

CREDENTIAL_ENV = ("COPERNICUSMARINE_SERVICE_USERNAME", "COPERNICUSMARINE_SERVICE_PASSWORD")
CREDENTIAL_FILE = Path.home() / ".copernicusmarine" / ".copernicusmarine-credentials"
DEFAULT_CACHE = Path(os.environ.get("BLOOMTRACK_CACHE", Path.home() / ".cache" / "bloomtrack"))


class FetchError(DataError):
    """A CMEMS download could not be made; the message says why and what to do."""


@dataclass(frozen=True)
class SubsetRequest:
    dataset_id: str
    variable: str
    bbox: tuple[float, float, float, float]  # west, south, east, north (deg)
    start: str  # ISO date or datetime
    end: str

    def filename(self) -> str:
        w, s, e, n = self.bbox
        return f"{self.dataset_id}_{self.variable}_{w:.3f}_{s:.3f}_{e:.3f}_{n:.3f}_{self.start[:10]}_{self.end[:10]}.nc"


def _toolbox_subset(**kwargs) -> None:
    """The real download: copernicusmarine.subset.  Tests replace this function with a stand-in."""
    try:
        import copernicusmarine
    except ImportError as exc:  # pragma: no cover - depends on the optional extra
        raise FetchError("the Copernicus Marine toolbox is not installed: pip install 'bloomtrack[cmems]'") from exc
    copernicusmarine.subset(**kwargs)


def have_credentials(credentials_file: Path = CREDENTIAL_FILE) -> bool:
    """True if the toolbox will find a login: both environment variables, or its credentials file."""
    return all(os.environ.get(v) for v in CREDENTIAL_ENV) or Path(credentials_file).is_file()


def fetch_subset(
    request: SubsetRequest,
    cache_dir: str | os.PathLike = DEFAULT_CACHE,
    *,
    overwrite: bool = False,
    credentials_file: Path = CREDENTIAL_FILE,
) -> Path:
    """Download one subset into cache_dir and return its path; a cached file is reused."""
    w, s, e, n = request.bbox
    if not (w < e and s < n):
        raise FetchError(f"bbox must be (west, south, east, north) with west < east, south < north; got {request.bbox}")
    cache_dir = Path(cache_dir)
    final = cache_dir / request.filename()
    if final.exists() and not overwrite:
        return final
    if not have_credentials(credentials_file):
        raise FetchError(
            "no Copernicus Marine credentials: run 'copernicusmarine login' (writes "
            f"{credentials_file}) or set {CREDENTIAL_ENV[0]} and {CREDENTIAL_ENV[1]}; "
            "an account is free at the Copernicus Marine Service"
        )
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(dir=cache_dir, prefix=".fetch-"))
    try:
        tmp_name = final.name + ".part"
        try:
            _toolbox_subset(
                dataset_id=request.dataset_id,
                variables=[request.variable],
                minimum_longitude=w,
                maximum_longitude=e,
                minimum_latitude=s,
                maximum_latitude=n,
                start_datetime=request.start,
                end_datetime=request.end,
                output_directory=str(tmpdir),
                output_filename=tmp_name,
            )
        except FetchError:
            raise
        except Exception as exc:
            raise FetchError(
                f"download of {request.dataset_id} failed ({type(exc).__name__}: {exc}); nothing was "
                "written. Check the network, the dataset id and your login ('copernicusmarine login')"
            ) from exc
        tmp = tmpdir / tmp_name
        if not tmp.exists():
            raise FetchError(f"download of {request.dataset_id} reported success but wrote no file")
        open_chlorophyll(tmp)  # refuse to cache something that is not chlorophyll
        os.replace(tmp, final)
        return final
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


def parse_bbox(text: str) -> tuple[float, float, float, float]:
    """'W,S,E,N' -> a bbox tuple, with an error naming the text."""
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 4:
        raise FetchError(f"bbox {text!r}: expected four numbers 'west,south,east,north'")
    return values  # type: ignore[return-value]
