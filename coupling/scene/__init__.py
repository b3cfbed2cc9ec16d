"""Scenes: the key table, units, cross-key and machine checks, resolution, files."""
