# The simulated cell's grasp node: given after config/grasp.yaml, it overrides only these. The robot's
# address and the laser's serial port are given at start (sim_cell.launch.py, cyl-demo).
/**:
  ros__parameters:
    use_design_calibration: true       # the design rig and hand-eye (config/stereo.yaml, config/handeye.yaml)
    motion_enabled: true               # the simulated cell is ready for the node to move its arm
    watchdog_hz: 2.0                   # loose enough for a shared, busy machine's stalls (a cell PC: 10 Hz)
    grip_sensor: tool_digital_input    # cyl-ursim --grip-sensor tool_digital_input:0
    grip_sensor_input: 0
    measure_timeout_s: 40.0            # longer than the locator's (config/sim/locator.yaml: 30 s for a rendered
                                       # pair), so that its answer, a pose or why not, always comes first
