# cyl_locator stereo calibration: left/right intrinsics (pixels) and extrinsics
# x_right = R @ x_left + T, metres, camera optical frames (z forward, x right, y down)
image_width: 1280
image_height: 960
left:
  camera_matrix: [1650.0, 0.0, 641.3, 0.0, 1650.4, 478.9, 0.0, 0.0, 1.0]
  distortion_model: plumb_bob
  distortion_coefficients: [-0.072, 0.094, 0.0004, -0.0003, -0.021]
right:
  camera_matrix: [1655.2, 0.0, 636.8, 0.0, 1655.0, 482.1, 0.0, 0.0, 1.0]
  distortion_model: plumb_bob
  distortion_coefficients: [-0.069, 0.088, -0.0002, 0.0005, -0.018]
R: [0.9945208582422629, -0.0017453223847557107, 0.1045237598388327, 0.0014621131269823048, 0.999995049974492, 0.002786081785813015, -0.10452810505446185, -0.0026179908874179934, 0.994518487197416]
T: [-0.10955338191745327, -0.0005650095866365698, 0.010007361021549647]
calibration:
  date: '2026-12-12'
  method: design values of the simulated default rig (not a measured calibration)
