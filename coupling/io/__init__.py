"""Files: the run directory (lock, manifest, space), outputs and checkpoints, grids, readers."""
