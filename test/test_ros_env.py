"""The test run's ROS settings, and a CameraInfo from the rig over real DDS (in-process)."""

import os
import time

import rclpy
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo

from cyl_locator.calibration import load_stereo_yaml
from cyl_locator.paths import config_file


def test_ros_traffic_is_confined_to_this_run():
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert 1 <= int(os.environ["ROS_DOMAIN_ID"]) <= 101


def test_camera_info_round_trip_over_dds():
    rig = load_stereo_yaml(config_file("stereo.yaml"))
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        pub_node = Node("caminfo_pub", context=context)
        sub_node = Node("caminfo_sub", context=context)
        received = []
        sub_node.create_subscription(CameraInfo, "right/camera_info", received.append, 10)
        pub = pub_node.create_publisher(CameraInfo, "right/camera_info", 10)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(pub_node)
        executor.add_node(sub_node)
        msg = CameraInfo(**rig.to_camera_info("right"))
        msg.header.frame_id = "right_camera_optical_frame"
        deadline = time.monotonic() + 15.0
        while not received and time.monotonic() < deadline:
            pub.publish(msg)
            executor.spin_once(timeout_sec=0.1)
        assert received, "no CameraInfo arrived within 15 s"
        got = received[0]
        assert got.header.frame_id == "right_camera_optical_frame"
        assert list(got.p) == list(msg.p) and got.width == 1280
        executor.shutdown()
        pub_node.destroy_node()
        sub_node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
