"""Bags (read/write), PointCloud2 <-> numpy, images, tf/extrinsics, file formats."""
