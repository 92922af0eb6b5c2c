# camera_driver parameters (any node name matches). Units: SI; frames: the left camera optical frame.
/**:
  ros__parameters:
    source: opencv              # opencv | files | bag | sim (the simulated cell: config/sim/camera_driver.yaml)
    trigger: free_run           # free_run (at rate_hz) | on_demand (~/capture only)
    rate_hz: 5.0
    max_pair_skew_s: 0.02       # a pair whose two images were exposed further apart is refused (s)
    calibration_file: ""        # stereo.yaml (cyl-calibrate stereo); empty: refused, except source: sim
    camera_info_left: ""        # or a ROS camera_info pair instead of calibration_file
    camera_info_right: ""
    use_design_calibration: false  # true: run on the simulated cell's design values without files (warned)
    frame_prefix: ""            # optical frames: <prefix>left_camera_optical_frame, <prefix>right_...
    publish_compressed: false   # also <side>/image_raw/compressed (PNG, lossless), encoded while subscribed
    publish_tf: true            # the rig on /tf_static (the right optical frame in the left one)
    files_dir: ""               # files source: folder of <scene>/left.png + right.png
    files_loop: true
    bag_path: ""                # bag source: a rosbag2 recording (folder, .mcap or .db3)
    bag_left_topic: /stereo/left/image_raw     # ending in /compressed: CompressedImage
    bag_right_topic: /stereo/right/image_raw
    bag_left_info_topic: ""     # recorded camera_info to publish instead of calibration_file's (with the right one)
    bag_right_info_topic: ""
    bag_rate: 1.0               # free run: playback speed of the recorded timing; 0: a pair per rate_hz tick
    bag_loop: false
    bag_restamp: false          # true: stamp pairs now; false: their recorded stamps (set max_frame_age_s: 0 downstream)
    sim:
      config: ""                # simulator configuration; empty: config/sim.yaml
      part: ""                  # part-table entry; empty: the first part
      # position: [x, y, z]     # face centre (m); unset: the simulator's nominal pose
      # normal: [nx, ny, nz]    # outward face normal; unset: facing the rig
      roll: 0.0                 # rad
      ambient: 1.0
      exposure: 0.45
      seed: 0
      laser_on: true            # laser state when laser_state_file is empty
      laser_state_file: ""      # state file of cyl-laser-sim (--state-file): stripes follow the serial switch
      robot_host: ""            # world mode: the arm simulator (cyl-ursim) carrying the camera; empty: off
      world_file: ""            # world mode: cyl-ursim's world file (the part's pose in base)
      tcp_T_camera: [-0.035, 0.075, -0.09, 0.0, 0.0, 0.0]   # world mode: the TRUE hand-eye (UR pose vector)
      cell_truth: ""            # world mode: a simulated cell's hidden truth (cyl-ursim --cell-truth)
    opencv:
      left_device: "0"          # index (/dev/videoN) or path
      right_device: "1"
      side_by_side: false       # one device delivering left|right halves
      width: 0                  # 0: device default
      height: 0
      exposure: -1.0            # < 0: device default (CAP_PROP_EXPOSURE units)
      gain: -1.0
