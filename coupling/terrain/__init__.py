"""The digital terrain: grids in, terrain.vtu and runout maps out."""
