"""Acquiring stereo pairs without ROS: the simulated camera, replayed files, OpenCV devices, stereo pairing."""
