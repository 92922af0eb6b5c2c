"""The ``sim.*`` parameters of the camera driver's simulated source, described without loading the simulator.

The driver declares every source's parameters whatever its source, so these are read on a cell PC too;
the simulator itself (``camera_source``) is imported only when the ``sim`` source is opened.
"""

from cyl_locator.parameter_spec import Param, Unset, finite_vector

PARAMETERS = (
    Param("sim.config", "", "sim source: simulator configuration (empty: the package's config/sim.yaml)",
          read_only=True),
    Param("sim.part", "", "sim source: part-table entry (empty: the first part)"),
    Param("sim.position", Unset.DOUBLE_ARRAY, "sim source: face centre [x, y, z] in the left optical frame (m); "
          "unset: the simulator's nominal pose", check=finite_vector(3)),
    Param("sim.normal", Unset.DOUBLE_ARRAY, "sim source: outward face normal [nx, ny, nz] (left optical frame); "
          "unset: facing the rig", check=finite_vector(3)),
    Param("sim.roll", 0.0, "sim source: turn of the part about its axis (rad)", low=-6.3, high=6.3),
    Param("sim.ambient", 1.0, "sim source: room light (1 = nominal)", low=0.0, high=10.0),
    Param("sim.exposure", 0.45, "sim source: exposure (255 * exposure DN for white under ambient 1)",
          low=0.01, high=10.0),
    Param("sim.seed", 0, "sim source: texture and noise seed", low=0, high=2**31 - 1),
    Param("sim.robot_host", "", "sim source, world mode: the simulated robot (cyl-ursim) whose TCP pose, read "
          "over RTDE at each capture (with sim.cell_truth: its true pose, from the world file), carries the "
          "camera (empty: poses are in the camera frame)", read_only=True),
    Param("sim.world_file", "", "sim source, world mode: cyl-ursim's world file (the part's pose in base)",
          read_only=True),
    Param("sim.tcp_T_camera", [-0.035, 0.075, -0.09, 0.0, 0.0, 0.0], "sim source, world mode: the TRUE "
          "hand-eye, left optical frame in the TCP frame as a UR pose vector (m, rad)", check=finite_vector(6)),
    Param("sim.cell_truth", "", "sim source, world mode: a simulated cell's hidden truth (cell_truth.json): "
          "the images are rendered with its true rig from its true camera mount on the arm's true pose "
          "(cyl-ursim --cell-truth); camera_info still comes from the calibration parameters", read_only=True),
    Param("sim.laser_on", True, "sim source: laser state when sim.laser_state_file is empty"),
    Param("sim.laser_state_file", "", "sim source: state file of the simulated laser controller "
          "(cyl-laser-sim --state-file): the stripes follow the real switch; unreadable = laser off"),
)
