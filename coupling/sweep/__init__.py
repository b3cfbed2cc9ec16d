"""Parameter sweeps: the spec, the dask runner's worker, the sweep's analysis."""
