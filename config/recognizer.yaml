# recognizer parameters (any node name matches). Units: SI; poses in the left camera optical frame.
/**:
  ros__parameters:
    calibration_file: ""        # stereo.yaml (cyl-calibrate stereo); empty: refused at start
    camera_info_left: ""        # or a ROS camera_info pair instead of calibration_file
    camera_info_right: ""
    use_design_calibration: false  # true: run on the simulated cell's design values without files (warned)
    calibration_source: file    # file | topics: the rig from left/camera_info + right/camera_info (any ROS stereo driver)
    mode: on_demand             # on_demand | continuous (about 0.3 s per pair)
    recognize_timeout_s: 20.0
    capture_service: camera_driver/capture   # called by ~/recognize in on_demand mode; empty: not called
    approximate_sync: false
    approximate_sync_tolerance_seconds: 0.01
    queue_size: 5
    max_frame_age_s: 2.0
    image_qos: sensor_data      # sensor_data | reliable
    image_transport: raw        # raw | compressed: <side>/image_raw/compressed (PNG lossless; JPEG lossy, warned)
    parts_file: ""              # empty: config/parts.yaml
    templates_file: ""          # .npz from `cyl-cloud templates`; empty: built at start-up from the part table
    use_point_cloud: false      # true: 3-D branch on the 'points' PointCloud2 (RGB-D camera) instead of stereo
    min_fitness: 0.85
    depth_min: 0.3              # dense stereo search range (m): the laser distance (0.35) to beyond the overview
    depth_max: 1.1
    diagnostics_period_s: 1.0
