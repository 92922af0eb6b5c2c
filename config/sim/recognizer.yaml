# The simulated cell's recognizer: given after config/recognizer.yaml, it overrides only these.
/**:
  ros__parameters:
    use_design_calibration: true   # the simulated cell's design values (config/stereo.yaml), warned at start
    mode: on_demand
