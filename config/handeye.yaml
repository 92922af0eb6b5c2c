# camera optical frame in the TCP frame (eye-in-hand), metres / radians
tcp_T_camera:
  translation: [-0.035, 0.075, -0.09]
  rotation_vector: [0.0, 0.0, 0.0]
  quaternion_xyzw: [0.0, 0.0, 0.0, 1.0]
calibration:
  date: '2026-12-12'
  method: drawing values of the camera mount (true only in the exact simulated cell; calibrate a real one)
  tcp: [0.0, 0.0, 0.15, 0.0, 0.0, 0.0]
