"""Where a simulated grasp's error comes from: the measurement, the calibration, the arm at the grasp.

The grasp node places the face at ``B = V · X · M`` (base): V the TCP pose the controller reported at
the view, X the calibrated hand-eye, M the locator's face pose in the (calibrated) left optical frame.
With the face's true centre ``p`` in the true left optical frame at that capture and its true pose F:

- measurement: ``V X (M − p)``, what the locator got wrong (with the calibrated rig);
- calibration: ``V X p − F``, where a perfect measurement would have put the face (hand-eye, the arm's
  absolute error at the view, the calibrated camera frame);
- execution: the rest of the gripper's lateral offset (the arm's error at the grasp pose, the measured
  normal's tilt over the grasp depth).

Each is the lateral part (across the true part axis) in base, metres; the three add up to the lateral
offset of the true TCP from the true face centre.
"""

import numpy as np

from cyl_locator.robot.poses import face_transform, inverse


def lateral(vector: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """The part of ``vector`` across the unit ``normal``."""
    return vector - float(vector @ normal) * normal


def split(true_face: np.ndarray, measured_face: np.ndarray, measured_position: np.ndarray,
          measured_normal: np.ndarray, true_position: np.ndarray, true_grasp_tcp: np.ndarray) -> dict[str, float]:
    """The lateral grasp error and its three parts (mm), from 4x4 poses in base and camera-frame vectors."""
    n = true_face[:3, 2]
    view_camera = measured_face @ inverse(face_transform(measured_position, measured_normal))  # V X
    believed_true = view_camera[:3, :3] @ true_position + view_camera[:3, 3]
    calibration = lateral(believed_true - true_face[:3, 3], n)
    measurement = lateral(measured_face[:3, 3] - believed_true, n)
    total = lateral(true_grasp_tcp[:3, 3] - true_face[:3, 3], n)
    return {"measurement_error_mm": 1000 * float(np.linalg.norm(measurement)),
            "calibration_error_mm": 1000 * float(np.linalg.norm(calibration)),
            "execution_error_mm": 1000 * float(np.linalg.norm(total - measurement - calibration))}
