# camera optical frame in the TCP frame (eye-in-hand), metres / radians
tcp_T_camera:
  translation: [-0.035, 0.075, -0.09]
  rotation_vector: [0.0, 0.0, 0.0]
  quaternion_xyzw: [0.0, 0.0, 0.0, 1.0]
calibration:
  date: '2026-12-12'
  method: simulated cell (the true hand-eye of cyl-ursim + camera_driver world mode)
