"""A simulated cell's hidden truth: how this cell's rig, camera mount, arm and table differ from the drawings.

A real cell never matches its nominal files: the cameras' intrinsics and extrinsics are not the design
values in ``config/stereo.yaml``, the camera sits on the tool a few millimetres and degrees off the
drawing in ``config/handeye.yaml``, the arm's true kinematics differ from the nominal UR5e DH table the
controller computes its TCP with, it repeats a pose only to a few hundredths of a millimetre, and the
table and the parts are not exactly their nominal heights. ``draw`` makes one such cell from a seed; only
the simulator (renderer, arm simulator) reads it, the product sees the nominal files and its own
calibrations. Metres, radians; frames as in the product (left optical frame, UR base, TCP).
"""

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from cyl_locator.calibration import CameraModel, StereoRig, load_rig, save_stereo_yaml
from cyl_locator.calibration.handeye_file import load_handeye
from cyl_locator.paths import config_file
from cyl_locator.robot.poses import angle_between, from_pose_vector, rotation_matrix, to_pose_vector, transform
from cyl_locator.robot.ur_kinematics import Arm


@dataclass(frozen=True)
class Tolerances:
    """Largest deviations of a cell from its drawings (uniform within ±; link and joint ones are 1 sigma)."""

    focal_fraction: float = 0.01          # focal length, relative
    principal_point_px: float = 10.0      # principal point, per axis
    extrinsic_rotation: float = np.deg2rad(0.5)
    baseline_m: float = 0.001
    mount_translation_m: float = 0.005    # camera mount on the tool, per axis
    mount_rotation: float = np.deg2rad(2.0)
    link_sigma_m: float = 2e-4            # DH a and d, per link
    twist_sigma: float = np.deg2rad(0.01)  # DH alpha, per joint
    joint_sigma: float = np.deg2rad(0.01)  # joint zero offsets
    residual_fraction: float = 0.3        # what the controller's own kinematic calibration leaves of them
    repeatability_sigma_m: float = 1e-5   # unseen TCP scatter per reached pose, per axis (UR5e: ±0.03 mm)
    table_height_m: float = 0.0015
    part_length_m: float = 0.0005


@dataclass(frozen=True)
class CellTruth:
    """One simulated cell as it really is."""

    seed: int
    rig: StereoRig                  # the true stereo rig (the renderer draws with it)
    tcp_T_camera: np.ndarray        # the true hand-eye: left optical frame in the TCP frame
    arm: Arm                        # the true kinematics (nominal UR5e DH + this arm's deviations)
    controller_arm: Arm             # the controller's calibrated kinematics: it moves and reports with these
    repeatability_sigma_m: float
    table_z_m: float                # the table's true height in base (nominal 0)
    part_length_m: dict[str, float]  # the true length of each part type (nominal: the part table)

    def face_height(self, part: str, nominal_length: float) -> float:
        """True height (base z) of a standing part's face."""
        return self.table_z_m + nominal_length + self.part_length_m.get(part, 0.0)



def _perturbed_camera(camera: CameraModel, rng: np.random.Generator, tol: Tolerances) -> CameraModel:
    k = camera.K.copy()
    scale = 1.0 + rng.uniform(-tol.focal_fraction, tol.focal_fraction)
    k[0, 0] *= scale
    k[1, 1] *= scale * (1.0 + rng.uniform(-1e-4, 1e-4))
    k[:2, 2] += rng.uniform(-tol.principal_point_px, tol.principal_point_px, 2)
    return replace(camera, K=k)


def _small_rotation(rng: np.random.Generator, largest: float) -> np.ndarray:
    axis = rng.normal(size=3)
    return rotation_matrix(axis / np.linalg.norm(axis) * rng.uniform(-largest, largest))


def _deviated(arm: Arm, rng: np.random.Generator, tol: Tolerances, scale: float) -> Arm:
    """``arm`` with its DH lengths, twists and joint zeros moved by ``scale`` x the tolerances (normal)."""
    return replace(arm, a=tuple(np.add(arm.a, rng.normal(0, scale * tol.link_sigma_m, 6))),
                   d=tuple(np.add(arm.d, rng.normal(0, scale * tol.link_sigma_m, 6))),
                   alpha=tuple(np.add(arm.alpha, rng.normal(0, scale * tol.twist_sigma, 6))),
                   theta=tuple(np.add(arm.theta, rng.normal(0, scale * tol.joint_sigma, 6))))


def draw(seed: int, nominal_rig: StereoRig | None = None, nominal_tcp_T_camera: np.ndarray | None = None,
         parts: tuple[str, ...] = (), tol: Tolerances = Tolerances()) -> CellTruth:
    """A cell whose rig, mount, arm and table deviate from the nominal files within ``tol`` (seeded)."""
    rng = np.random.default_rng([16, seed])
    nominal_rig = nominal_rig or load_rig(config_file("stereo.yaml"))
    if nominal_tcp_T_camera is None:
        nominal_tcp_T_camera, _ = load_handeye(config_file("handeye.yaml"))
    t = nominal_rig.T * (1.0 + rng.uniform(-tol.baseline_m, tol.baseline_m) / nominal_rig.baseline)
    rig = replace(nominal_rig, left=_perturbed_camera(nominal_rig.left, rng, tol),
                  right=_perturbed_camera(nominal_rig.right, rng, tol),
                  R=_small_rotation(rng, tol.extrinsic_rotation) @ nominal_rig.R, T=t, source=f"cell {seed} truth")
    mount = np.asarray(nominal_tcp_T_camera, dtype=float).copy()
    mount[:3, 3] += rng.uniform(-tol.mount_translation_m, tol.mount_translation_m, 3)
    mount[:3, :3] = _small_rotation(rng, tol.mount_rotation) @ mount[:3, :3]
    arm = _deviated(Arm(), rng, tol, 1.0)
    controller_arm = _deviated(arm, rng, tol, tol.residual_fraction)
    lengths = {p: float(rng.uniform(-tol.part_length_m, tol.part_length_m)) for p in parts}
    return CellTruth(seed=seed, rig=rig, tcp_T_camera=mount, arm=arm, controller_arm=controller_arm,
                     repeatability_sigma_m=tol.repeatability_sigma_m,
                     table_z_m=float(rng.uniform(-tol.table_height_m, tol.table_height_m)), part_length_m=lengths)


def _arm_doc(arm: Arm) -> dict:
    return {"a": list(arm.a), "d": list(arm.d), "alpha": list(arm.alpha), "theta": list(arm.theta)}


def _arm_from(doc: dict) -> Arm:
    return replace(Arm(), **{k: tuple(float(v) for v in doc[k]) for k in ("a", "d", "alpha", "theta")})


def save_truth(truth: CellTruth, folder: Path) -> Path:
    """Write ``cell_truth.json`` (and the true rig as ``true_stereo.yaml``) into ``folder``; returns the json."""
    folder.mkdir(parents=True, exist_ok=True)
    save_stereo_yaml(truth.rig, folder / "true_stereo.yaml", meta={"method": f"simulated cell {truth.seed}: truth"})
    doc = {"seed": truth.seed, "stereo": "true_stereo.yaml",
           "tcp_T_camera": to_pose_vector(truth.tcp_T_camera).tolist(),
           "arm": _arm_doc(truth.arm), "controller_arm": _arm_doc(truth.controller_arm),
           "repeatability_sigma_m": truth.repeatability_sigma_m, "table_z_m": truth.table_z_m,
           "part_length_m": truth.part_length_m}
    path = folder / "cell_truth.json"
    path.write_text(json.dumps(doc, indent=2))
    return path


def load_truth(path: str | Path) -> CellTruth:
    """Read a ``cell_truth.json`` written by ``save_truth`` (ValueError / OSError on a bad file)."""
    path = Path(path)
    doc = json.loads(path.read_text(encoding="utf-8"))
    try:
        return CellTruth(seed=int(doc["seed"]), rig=load_rig(path.parent / doc["stereo"]),
                         tcp_T_camera=from_pose_vector(doc["tcp_T_camera"]), arm=_arm_from(doc["arm"]),
                         controller_arm=_arm_from(doc["controller_arm"]),
                         repeatability_sigma_m=float(doc["repeatability_sigma_m"]), table_z_m=float(doc["table_z_m"]),
                         part_length_m={str(k): float(v) for k, v in doc["part_length_m"].items()})
    except (KeyError, TypeError) as err:
        raise ValueError(f"{path}: not a cell truth file ({err})") from None


def stereo_error(truth: CellTruth, rig: StereoRig) -> dict[str, float]:
    """How far a calibrated rig is from the true one: worst camera and axis for focal and principal point."""
    focal, centre = [], []
    for true_cam, cam in ((truth.rig.left, rig.left), (truth.rig.right, rig.right)):
        focal += [abs(cam.K[i, i] / true_cam.K[i, i] - 1.0) for i in (0, 1)]
        centre.append(float(np.linalg.norm(cam.K[:2, 2] - true_cam.K[:2, 2])))
    return {"focal_pct": 100 * float(max(focal)), "principal_point_px": max(centre),
            "baseline_mm": 1000 * abs(rig.baseline - truth.rig.baseline),
            "rotation_deg": float(np.degrees(angle_between(transform(rig.R, np.zeros(3)),
                                                           transform(truth.rig.R, np.zeros(3)))))}


def handeye_error(truth: CellTruth, tcp_T_camera: np.ndarray) -> dict[str, float]:
    """How far a calibrated hand-eye is from the true camera mount."""
    return {"translation_mm": 1000 * float(np.linalg.norm(tcp_T_camera[:3, 3] - truth.tcp_T_camera[:3, 3])),
            "rotation_deg": float(np.degrees(angle_between(tcp_T_camera, truth.tcp_T_camera)))}
