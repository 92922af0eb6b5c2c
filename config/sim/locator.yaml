# The simulated cell's locator: given after config/locator.yaml, it overrides only these.
/**:
  ros__parameters:
    use_design_calibration: true   # the simulated cell's design values (config/stereo.yaml), warned at start
    mode: on_demand                # measures a fresh pair per ~/measure (the grasp node's)
    measure_timeout_s: 30.0        # a rendered pair takes seconds
