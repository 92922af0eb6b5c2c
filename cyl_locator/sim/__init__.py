"""Physically based stereo cross-laser simulator: the ground truth of the tests (no ROS import)."""
