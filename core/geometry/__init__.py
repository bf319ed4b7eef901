"""Geometry: WGS-84 geodesy, terrain, roads, sensor platforms, target paths."""
