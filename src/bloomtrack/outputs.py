"""Output paths, checked before any expensive work: a folder that can be created and written, a file
that can be written.  Errors name the path and say what is wrong."""

from __future__ import annotations

import os
from pathlib import Path

from .errors import InputError


class OutputError(InputError):
    """An output path that cannot be written."""


# the folders check_output_dir made that did not exist before (the top-most new one of each): a run that then
# fails on bad input removes them (cli.command), so a failed run leaves no empty or half-written folder behind
CREATED: list[Path] = []


def _first_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_output_dir(path: str | Path) -> Path:
    """path is (or can be made) a writable directory; it is created."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"-o {path}: is an existing file, not a folder; give a folder for the outputs")
    base = _first_existing(path)
    if not base.is_dir():
        raise OutputError(f"-o {path}: {base} is a file, so no folder can be made under it")
    if not os.access(base, os.W_OK | os.X_OK):
        raise OutputError(f"-o {path}: {base} is not writable")
    new = path
    while not new.parent.exists() and new.parent != new:
        new = new.parent
    made = not new.exists()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"-o {path}: cannot create the folder ({exc.strerror})") from None
    if made:
        CREATED.append(new)
    return path


def check_output_file(path: str | Path) -> Path:
    """path can be written as a file (its folder is created)."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"-o {path}: is a folder; give a file name")
    check_output_dir(path.parent if str(path.parent) else Path("."))
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(f"-o {path}: exists and is not writable")
    return path
