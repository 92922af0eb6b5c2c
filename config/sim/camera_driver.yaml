# The simulated cell's camera_driver: given after config/camera_driver.yaml, it overrides only these.
# The part and the paths that tie the driver to cyl-ursim and cyl-laser-sim (sim.part, sim.robot_host,
# sim.world_file, sim.laser_state_file) are given at start (sim_cell.launch.py, cyl-demo).
/**:
  ros__parameters:
    source: sim                 # the built-in renderer; a source: sim driver needs no calibration file
    trigger: on_demand          # a pair per ~/capture (the locator's and recognizer's measurements)
    sim:
      exposure: 0.3             # as a cell engineer sets it: the stripes unsaturated on the part at the view pose
