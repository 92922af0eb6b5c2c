"""ROS 2 glue: nodes that convert messages, hold parameters and call the core packages."""
