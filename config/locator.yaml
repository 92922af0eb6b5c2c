# locator parameters (any node name matches). Units: SI; poses in the left camera optical frame.
/**:
  ros__parameters:
    calibration_file: ""        # stereo.yaml (cyl-calibrate stereo); empty: refused at start
    camera_info_left: ""        # or a ROS camera_info pair instead of calibration_file
    camera_info_right: ""
    use_design_calibration: false  # true: run on the simulated cell's design values without files (warned)
    calibration_source: file    # file | topics: the rig from left/camera_info + right/camera_info (any ROS stereo driver)
    mode: continuous            # continuous | on_demand
    measure_timeout_s: 5.0
    capture_service: camera_driver/capture   # called by ~/measure in on_demand mode; empty: not called
    approximate_sync: false     # exact stamps by default
    approximate_sync_tolerance_seconds: 0.01
    queue_size: 5
    max_frame_age_s: 2.0
    image_qos: sensor_data      # sensor_data | reliable
    image_transport: raw        # raw | compressed: <side>/image_raw/compressed (PNG lossless; JPEG lossy, warned)
    part: ""                    # part expected; empty: the table entry nearest the measured radius, or none
    parts_file: ""              # empty: config/parts.yaml
    laser_channel: gray         # gray | red | green | blue: colour images measured on their grey or the laser's channel
    min_score: 0.0
    publish_debug_image: true
    debug_image_scale: 0.5      # of the two full images side by side
    debug_image_qos: reliable   # reliable | sensor_data (best effort)
    skew_gap_warn_m: 0.0001
    diagnostics_period_s: 1.0
