"""The cross-laser locator: one module per pipeline stage (no ROS import)."""
