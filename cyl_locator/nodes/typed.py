"""The typed interfaces (cyl_locator_interfaces) filled from the JSON results the nodes already give.

The JSON of ``~/result`` and of the Trigger services stays the contract; these carry the same values typed:
a locator result as FaceMeasurement (left optical frame, metres), a pick cycle's result as Pick's response
(base frame), a recovery's as Recover's. Missing numbers are NaN (-1 for the robot's modes).
"""

import math

import numpy as np
from cyl_locator_interfaces.msg import FaceMeasurement
from cyl_locator_interfaces.srv import Pick, Recover
from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
from std_msgs.msg import Header

from cyl_locator.nodes.messages import face_pose
from cyl_locator.robot.poses import from_pose_vector


def face_measurement(reply: dict, header: Header) -> FaceMeasurement:
    """A locator result (``~/result``'s JSON) as a FaceMeasurement."""
    quality = reply.get("quality") or {}
    msg = FaceMeasurement(header=header, ok=bool(reply["ok"]), error=reply.get("error", ""),
                          radius=float(reply.get("radius", math.nan)), part=reply.get("part") or "",
                          method=str(quality.get("method", "")), score=float(quality.get("score", math.nan)),
                          flags=[str(f) for f in quality.get("flags") or []],
                          skew_gap=float(quality.get("skew_gap_m", math.nan)),
                          time_ms=float(reply.get("time_ms", math.nan)))
    if reply["ok"]:
        msg.pose = face_pose(np.array(reply["position"]), np.array(reply["normal"]), header).pose
        msg.normal = Vector3(x=reply["normal"][0], y=reply["normal"][1], z=reply["normal"][2])
    else:  # no face: NaN, not an identity pose or a zero normal a client could take for one
        msg.pose = Pose(position=Point(x=math.nan, y=math.nan, z=math.nan),
                        orientation=Quaternion(x=math.nan, y=math.nan, z=math.nan, w=math.nan))
        msg.normal = Vector3(x=math.nan, y=math.nan, z=math.nan)
    return msg


def pick_response(result: dict, response: Pick.Response) -> Pick.Response:
    """A pick cycle's result (the ``~/pick`` JSON) as Pick's response."""
    response.success, response.refused = bool(result["ok"]), bool(result.get("refused", False))
    response.step, response.reason = result.get("step", ""), result.get("error", "")
    response.part = result.get("part") or ""
    response.grasp_confirmed = bool(result.get("grasp_confirmed", False))
    if result["ok"]:
        base_T_face = from_pose_vector(result["face_pose_base"])
        response.face_pose = face_pose(base_T_face[:3, 3], base_T_face[:3, 2], Header()).pose
        response.coarse = result.get("coarse") is not None
        response.cycle_time = float(result["cycle_s"])
        response.dry_run = bool(result["dry_run"])
    return response


def recover_response(result: dict, response: Recover.Response) -> Recover.Response:
    """A recovery's result (the ``~/recover`` JSON) as Recover's response."""
    response.success, response.refused = bool(result["ok"]), bool(result.get("refused", False))
    response.step, response.reason = result.get("step", ""), result.get("error", "")
    state = result.get("state") or {}
    response.robot_mode, response.safety_mode = int(state.get("robot_mode", -1)), int(state.get("safety_mode", -1))
    return response
