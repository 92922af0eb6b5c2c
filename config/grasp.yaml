# grasp parameters (any node name matches). UR base frame, metres, radians; UR pose vectors [x, y, z, rx, ry, rz].
/**:
  ros__parameters:
    robot_host: 127.0.0.1
    watchdog_hz: 10.0                  # the controller stops the arm when the node's kicks come less often
    allow_remote_power_on: false       # ~/recover_arm with power_on may power on and release the brakes
    rtde_upper_range_registers: false  # true: RTDE registers 24-47 (a fieldbus adapter holds 0-23)
    handeye_file: ""                   # cyl-calibrate handeye (its TCP must equal tcp); empty: refused
    calibration_file: ""               # the stereo rig (for the working point); empty: refused at start
    camera_info_left: ""               # or a ROS camera_info pair instead of calibration_file
    camera_info_right: ""
    use_design_calibration: false      # true: run on the simulated cell's design values without files (warned)
    working_distance: 0.35             # face distance from the rig at the view pose
    tcp: [0.0, 0.0, 0.15, 0.0, 0.0, 0.0]          # TCP on the flange, set on the robot
    # view_pose: [x, y, z, rx, ry, rz]            # unset: derived from the expected face pose
    expected_face_position: [-0.45, -0.25, 0.12]  # a bobbin standing on the table
    expected_face_normal: [0.0, 0.0, 1.0]
    max_offset_m: 0.035
    max_tilt_deg: 10.0
    min_score: 0.5
    approach_m: 0.08
    grasp_depth_m: 0.01
    lift_m: 0.10
    place_pose: [-0.25, -0.45, 0.25, 3.141592653589793, 0.0, 0.0]
    speed: 0.25
    acceleration: 1.2
    workspace_min: [-0.8, -0.8, 0.01]
    workspace_max: [0.8, 0.8, 0.9]
    gripper_output: 0
    gripper_wait_s: 0.3
    grip_sensor: none                  # none | standard_digital_input | tool_digital_input | standard_analog_input | tool_analog_input: wire your own
    grip_sensor_input: 0               # its input number (standard digital 0-7, the others 0-1)
    grip_sensor_holding_level: true    # a digital sensor reads this while holding a part
    grip_sensor_threshold: 4.0         # an analog sensor's threshold (V or mA, as the input is configured)
    grip_sensor_holding_above: true    # holding above the threshold (false: below)
    settle_s: 0.3
    laser_port: ""                     # e.g. /dev/ttyUSB0; empty: no laser control
    laser_baudrate: 9600
    laser_mode: ascii                  # ascii | rts | dtr
    laser_timeout_s: 0.5
    laser_max_on_s: 60.0               # switched off once on this long (a hung measurement)
    laser_parity: none                 # none | even | odd
    laser_on_command: LASER ON         # the ASCII protocol (see README)
    laser_off_command: LASER OFF
    laser_query_command: LASER?
    laser_ack: OK
    laser_state_on: "ON"
    laser_state_off: "OFF"
    laser_line_ending: "\\r\\n"         # escapes: \r \n
    locator_service: stereo/locator/measure
    measure_timeout_s: 20.0
    recognizer_service: stereo/recognizer/recognize   # coarse search when the view pose finds no measurable part; "" off
    recognize_timeout_s: 30.0
    # overview_pose: [x, y, z, rx, ry, rz]        # unset: derived from the expected face pose
    overview_distance: 0.5             # face distance from the rig at the derived overview pose
    overview_tilt_deg: 35.0            # the recognizer needs to see the part's side
    overview_azimuths_deg: [0.0, 90.0] # overviews tried in turn: tilt azimuth, 0 toward the robot, 90 counter-clockwise
    search_radius_m: 0.15              # a part found farther from the expected position is not picked
    search_tilt_deg: 30.0
    move_timeout_margin_s: 5.0
    base_frame: base                   # TF: base -> tool0 on /tf, tool0 -> camera (hand-eye) on /tf_static
    tool_frame: tool0
    camera_frame: left_camera_optical_frame
    tf_rate_hz: 50.0                   # base -> tool0 from RTDE; 0: none
    dry_run: false
    motion_enabled: false              # set true once the cell is ready for this node to move the arm
