"""Mapping: voxel map, dynamic-point removal, static map export."""
