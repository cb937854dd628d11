"""Data ingestion: CMEMS products and the synthetic scenario into one canonical xarray form."""

from .loader import (
    CoverageError,
    DataError,
    DataFileNotFoundError,
    NoChlorophyllVariableError,
    UnitsError,
    day_slice,
    open_chlorophyll,
    summary,
    units_factor_to_mg_m3,
)

__all__ = [
    "CoverageError",
    "DataError",
    "DataFileNotFoundError",
    "NoChlorophyllVariableError",
    "UnitsError",
    "day_slice",
    "open_chlorophyll",
    "summary",
    "units_factor_to_mg_m3",
]
