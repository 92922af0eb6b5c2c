"""Where a simulated grasp's error comes from: the measurement, the calibration, the arm at the grasp.

The grasp node places the face at ``B = V · X · M`` (base): V the TCP pose the controller reported at
the view, X the calibrated hand-eye, M the locator's face pose in the (calibrated) left optical frame;
it sends the TCP to its grasp pose, which the controller reports reached (R), while the TCP truly is at
T. With the face's true centre ``p`` in the true left optical frame at that capture and its true pose F,
each part is measured from its own source:

- measurement: ``V X (M − p)``, what the locator got wrong (with the calibrated rig);
- calibration: ``V X p − F``, where a perfect measurement would have put the face (hand-eye, the arm's
  absolute error at the view, the calibrated camera frame);
- execution: ``T − R``, the arm at the grasp (where it is against where its controller says it is),
  plus ``R − B``, where the TCP was sent from the measured face (the grasp depth along the measured
  normal: its tilt).

Each is the lateral part (across the true part axis) in base, metres. None is a remainder: the gripper
measures the total itself (the simulated controller's ``lateral_error_m``, across its own axis), and the
parts' vector sum must match it (``test_cell_truth``).
"""

import numpy as np

from cyl_locator.robot.poses import face_transform, inverse


def lateral(vector: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """The part of ``vector`` across the unit ``normal``."""
    return vector - float(vector @ normal) * normal


def parts(true_face: np.ndarray, measured_face: np.ndarray, measured_position: np.ndarray,
          measured_normal: np.ndarray, true_position: np.ndarray, true_grasp_tcp: np.ndarray,
          reported_grasp_tcp: np.ndarray) -> dict[str, np.ndarray]:
    """The three lateral error vectors (m, base) from 4x4 poses in base and camera-frame vectors."""
    n = true_face[:3, 2]
    view_camera = measured_face @ inverse(face_transform(measured_position, measured_normal))  # V X
    believed_true = view_camera[:3, :3] @ true_position + view_camera[:3, 3]
    arm = true_grasp_tcp[:3, 3] - reported_grasp_tcp[:3, 3]
    sent = reported_grasp_tcp[:3, 3] - measured_face[:3, 3]
    return {"measurement": lateral(measured_face[:3, 3] - believed_true, n),
            "calibration": lateral(believed_true - true_face[:3, 3], n),
            "execution": lateral(arm, n) + lateral(sent, n)}


def split(true_face: np.ndarray, measured_face: np.ndarray, measured_position: np.ndarray,
          measured_normal: np.ndarray, true_position: np.ndarray, true_grasp_tcp: np.ndarray,
          reported_grasp_tcp: np.ndarray) -> dict[str, float]:
    """The grasp error's three parts (mm): the lengths of :func:`parts`."""
    vectors = parts(true_face, measured_face, measured_position, measured_normal, true_position, true_grasp_tcp,
                    reported_grasp_tcp)
    return {f"{name}_error_mm": 1000 * float(np.linalg.norm(v)) for name, v in vectors.items()}
