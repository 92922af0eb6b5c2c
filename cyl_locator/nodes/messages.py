"""Conversions between core types and ROS messages: camera info, poses, markers, stamps, point clouds."""

import re

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Vector3
from sensor_msgs.msg import CameraInfo, PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from cyl_locator.calibration import StereoRig
from cyl_locator.robot.poses import face_transform, from_quaternion_xyzw, quaternion_xyzw

CAPTURED = re.compile(r"captured pair stamped (\d+)\.(\d{9})")  # the camera driver's ~/capture answer


def stamp_ns(stamp: Time) -> int:
    """A header stamp in integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_time(ns: int) -> Time:
    """The header stamp of ``ns`` integer nanoseconds."""
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_text(ns: int) -> str:
    """A stamp as SEC.NANOSEC."""
    return f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"


def capture_answer(ns: int) -> str:
    """The camera driver's ``~/capture`` answer naming the pair it captured by its stamp."""
    return f"captured pair stamped {stamp_text(ns)}"


def captured_stamp(message: str) -> int | None:
    """The stamp (ns) a :func:`capture_answer` names; None for another driver's answer."""
    match = CAPTURED.search(message)
    return int(match[1]) * 1_000_000_000 + int(match[2]) if match else None


def camera_info(rig: StereoRig, side: str, header: Header) -> CameraInfo:
    """The CameraInfo of one camera of the rig (rectification r, p included) with ``header``."""
    msg = CameraInfo(**rig.to_camera_info(side))
    msg.header = header
    return msg


def camera_info_message(doc: dict) -> CameraInfo:
    """A CameraInfo from a camera_info document (calibration.files.camera_info_document's layout)."""
    return CameraInfo(width=doc["image_width"], height=doc["image_height"], distortion_model=doc["distortion_model"],
                      d=doc["distortion_coefficients"]["data"], k=doc["camera_matrix"]["data"],
                      r=doc["rectification_matrix"]["data"], p=doc["projection_matrix"]["data"])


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


_POINT_FIELD_TYPES = {PointField.FLOAT32: "f4", PointField.FLOAT64: "f8"}


def cloud_points(msg: PointCloud2) -> np.ndarray:
    """The x, y, z of a PointCloud2 (N, 3) in metres, NaN rows included; ValueError if it has no float x, y, z."""
    fields = {f.name: f for f in msg.fields}
    if not all(k in fields and fields[k].datatype in _POINT_FIELD_TYPES for k in "xyz"):
        raise ValueError("point cloud without float32/float64 x, y, z fields")
    order = ">" if msg.is_bigendian else "<"
    dtype = np.dtype({"names": list("xyz"), "formats": [order + _POINT_FIELD_TYPES[fields[k].datatype] for k in "xyz"],
                      "offsets": [fields[k].offset for k in "xyz"], "itemsize": msg.point_step})
    n = msg.width * msg.height
    if msg.point_step <= 0 or len(msg.data) < n * msg.point_step:
        raise ValueError(f"point cloud data holds {len(msg.data)} bytes, {n} points of {msg.point_step} need more")
    records = np.frombuffer(bytes(msg.data), dtype=dtype, count=n) if msg.row_step == msg.width * msg.point_step \
        else np.concatenate([np.frombuffer(bytes(msg.data[r * msg.row_step:(r + 1) * msg.row_step]), dtype=dtype,
                                           count=msg.width) for r in range(msg.height)])
    return np.stack([records[k].astype(float) for k in "xyz"], axis=1)


def points_message(points: np.ndarray, header: Header) -> PointCloud2:
    """An unorganised PointCloud2 of (N, 3) points (float32 x, y, z)."""
    data = np.asarray(points, dtype="<f4")
    fields = [PointField(name=k, offset=4 * i, datatype=PointField.FLOAT32, count=1) for i, k in enumerate("xyz")]
    return PointCloud2(header=header, height=1, width=len(data), fields=fields, is_bigendian=False, point_step=12,
                       row_step=12 * len(data), data=data.tobytes(), is_dense=bool(np.isfinite(data).all()))
