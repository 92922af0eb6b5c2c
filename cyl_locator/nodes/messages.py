"""Conversions between core types and ROS messages: camera info, poses, markers, stamps."""

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Vector3
from sensor_msgs.msg import CameraInfo
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from cyl_locator.calibration import StereoRig
from cyl_locator.robot.poses import face_transform, from_quaternion_xyzw, quaternion_xyzw


def stamp_ns(stamp: Time) -> int:
    """A header stamp in integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def camera_info(rig: StereoRig, side: str, header: Header) -> CameraInfo:
    """The CameraInfo of one camera of the rig (rectification r, p included) with ``header``."""
    msg = CameraInfo(**rig.to_camera_info(side))
    msg.header = header
    return msg


def quaternion(rotation: np.ndarray) -> Quaternion:
    """Quaternion message of a rotation matrix (w >= 0)."""
    x, y, z, w = quaternion_xyzw(rotation)
    return Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))


def rotation_of(q: Quaternion) -> np.ndarray:
    """Rotation matrix of a quaternion message."""
    return from_quaternion_xyzw([q.x, q.y, q.z, q.w])


def face_pose(position: np.ndarray, normal: np.ndarray, header: Header) -> PoseStamped:
    """PoseStamped of a face (m): the frame of robot.poses.face_transform."""
    msg = PoseStamped(header=header)
    msg.pose = Pose(position=Point(x=float(position[0]), y=float(position[1]), z=float(position[2])),
                    orientation=quaternion(face_transform(position, normal)[:3, :3]))
    return msg


def face_markers(position: np.ndarray, normal: np.ndarray, radius: float, header: Header, ns: str = "face",
                 ok: bool = True) -> MarkerArray:
    """RViz markers: the fitted disk (a thin cylinder) and the normal (an arrow 2 radii long)."""
    colour = ColorRGBA(r=0.1, g=0.8, b=0.2, a=0.6) if ok else ColorRGBA(r=0.9, g=0.2, b=0.1, a=0.6)
    disk = Marker(header=header, ns=ns, id=0, type=Marker.CYLINDER, action=Marker.ADD)
    disk.pose = face_pose(position, normal, header).pose
    disk.scale = Vector3(x=2 * radius, y=2 * radius, z=0.001)
    disk.color = colour
    arrow = Marker(header=header, ns=ns, id=1, type=Marker.ARROW, action=Marker.ADD)
    tip = np.asarray(position) + 2 * radius * np.asarray(normal)
    arrow.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in (position, tip)]
    arrow.scale = Vector3(x=0.004, y=0.008, z=0.01)
    arrow.color = ColorRGBA(r=0.1, g=0.3, b=1.0, a=0.9)
    return MarkerArray(markers=[disk, arrow])
