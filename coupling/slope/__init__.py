"""The infinite-slope factor of safety and its per-cell outputs (columns.nc, maps/)."""
