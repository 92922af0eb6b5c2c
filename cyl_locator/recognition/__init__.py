"""Coarse recognition: point clouds, 2-D contours and features, templates and fusion (no ROS import)."""
