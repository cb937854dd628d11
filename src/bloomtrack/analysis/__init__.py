"""Studies over many missions: the noise sensitivity sweep on Dask."""
