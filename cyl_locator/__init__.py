"""cyl_locator: stereo cross-laser location of cylindrical textile parts (ROS 2 Jazzy)."""

__version__ = "0.1.0"
