"""Frames on TF as tf2_ros' broadcasters send them: ``/tf_static`` (latched) and ``/tf``, without tf2_ros.

A static broadcaster's topic is transient local with depth 1, so each node sends every static transform
it owns in one message (a late listener gets them all; a listener needs a depth for one message per
broadcasting node, tf2_ros' is 100); dynamic transforms go on ``/tf`` (volatile, depth 100), as tf2_ros'
TransformBroadcaster sends them.
"""

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Transform, TransformStamped, Vector3
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header
from tf2_msgs.msg import TFMessage

from cyl_locator.calibration import StereoRig
from cyl_locator.nodes.messages import quaternion

STATIC_QOS = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST)
DYNAMIC_QOS = QoSProfile(depth=100, durability=DurabilityPolicy.VOLATILE, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)


def transform_stamped(parent_T_child: np.ndarray, parent: str, child: str, stamp: Time) -> TransformStamped:
    """The TransformStamped of a 4x4 ``parent_T_child`` (m): the child frame's pose in the parent's."""
    t = parent_T_child[:3, 3]
    return TransformStamped(header=Header(stamp=stamp, frame_id=parent), child_frame_id=child,
                            transform=Transform(translation=Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
                                                rotation=quaternion(parent_T_child[:3, :3])))


def right_in_left(rig: StereoRig) -> np.ndarray:
    """The right camera's optical frame in the left one (4x4, m), from the rig's extrinsics (x_r = R x_l + T)."""
    out = np.eye(4)
    out[:3, :3] = rig.R.T
    out[:3, 3] = -rig.R.T @ rig.T
    return out


def publish_static(node: Node, transforms: list[TransformStamped]) -> Publisher:
    """Send ``transforms`` on ``/tf_static`` once, latched; the publisher (keep it alive as long as the node)."""
    publisher = node.create_publisher(TFMessage, "/tf_static", STATIC_QOS)
    publisher.publish(TFMessage(transforms=transforms))
    return publisher
