"""One lock for every NetCDF (HDF5) call of this process: the HDF5 library is not thread-safe.

The console renders bloom maps and reads logs in worker threads while a mission (or a fleet's vehicles) writes
its trajectory.nc in another; xarray's own locks do not cover opening and closing, so two of those at once can
crash the process (a segmentation fault, not an exception).  Hold ``NETCDF_LOCK`` around each open/read/write.
"""

from __future__ import annotations

import threading

NETCDF_LOCK = threading.RLock()  # re-entrant: a reader called from inside a locked write does not deadlock
