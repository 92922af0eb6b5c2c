"""The cell's hardware without ROS: the serial laser switch (and, later, the UR arm and pick planning)."""
