"""The two GraspNet-1Billion cameras (graspnet.md §a.1), defined once.

Their order is canonical: units sort by it and a store's camera code is the position (0 kinect, 1 realsense).
A top-level module so the store and the CLI can use it without importing the GraspNet reader.
"""

CAMERAS = ("kinect", "realsense")

__all__ = ["CAMERAS"]
