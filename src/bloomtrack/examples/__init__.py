"""The example data bloomtrack ships: the paper's two cropped CMEMS files (Pori, 14-17 April 2021; their
README has the Copernicus Marine attribution and product IDs) and the kernels `bloomtrack train` found on them.
A config names them as it names any file; they are found here when not where the config looks."""

from __future__ import annotations

from pathlib import Path

HERE = Path(__file__).resolve().parent
EXAMPLE_DATA = HERE / "data" / "cmems_pori_2021-04"
KERNELS = HERE / "kernels"


def example_file(name: str) -> Path | None:
    """A shipped data file or kernel by its file name, or a kernel by its name without '.json'; None if none."""
    for path in (EXAMPLE_DATA / name, KERNELS / name, KERNELS / f"{name}.json"):
        if path.is_file() and path.name.endswith((".nc", ".json")):
            return path
    return None
