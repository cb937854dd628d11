"""The `bloomtrack` command.  Thin: it parses, calls the library, prints plain text.

Every command reports bad input as one line `error: ...` (exit code 2), never a traceback; user data
(paths, keys, values) is printed as it is, never read as markup.  One module per group of commands; importing
the package registers them (in the order `--help` lists them) and loads none of the engine.
"""

from __future__ import annotations

from . import data, missions, recordings, serve, vehicles  # noqa: F401 - each registers its commands
from .common import INPUT_ERRORS, app, missing_extra

__all__ = ["INPUT_ERRORS", "app", "main", "missing_extra"]


def main() -> None:  # pragma: no cover
    app()
