<?xml version="1.0" encoding="UTF-8"?>
<!-- SROS2 access-control policy of a cyl_locator cell (sros2 policy format 0.2.0), see doc/security.md.

Only the cell controller's enclave may ask the grasp node to move the arm (~/pick, ~/pick_part,
~/measure_in_base, ~/recover, ~/recover_arm) or change its parameters (motion_enabled). The operator's enclave (the ros2
CLI, rviz, ros2 bag) may watch everything, trigger measurements and tune the stereo nodes, but not move
the arm. Names are those of the shipped launch file (namespace /stereo) and a grasp node at /grasp;
edit them if your cell remaps. -->
<policy version="0.2.0">
  <enclaves>
    <!-- the camera driver: both cameras' images and camera infos -->
    <enclave path="/cyl_locator/camera_driver">
      <profiles>
        <profile ns="/stereo" node="camera_driver">
          <!-- every node: logging, parameter events and its own parameter / type services -->
          <topics publish="ALLOW">
            <topic>/rosout</topic>
          </topics>
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
          <topics publish="ALLOW">
            <topic>left/image_raw</topic>
            <topic>left/camera_info</topic>
            <topic>right/image_raw</topic>
            <topic>right/camera_info</topic>
            <topic>left/image_raw/compressed</topic>
            <topic>right/image_raw/compressed</topic>
            <topic>~/ground_truth</topic>
            <topic>/tf_static</topic>
            <topic>/diagnostics</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/capture</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- the locator (fine mode) -->
    <enclave path="/cyl_locator/locator">
      <profiles>
        <profile ns="/stereo" node="locator">
          <!-- every node: logging, parameter events and its own parameter / type services -->
          <topics publish="ALLOW">
            <topic>/rosout</topic>
          </topics>
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
          <topics subscribe="ALLOW">
            <topic>left/image_raw</topic>
            <topic>left/camera_info</topic>
            <topic>right/image_raw</topic>
            <topic>right/camera_info</topic>
            <topic>left/image_raw/compressed</topic>
            <topic>right/image_raw/compressed</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>~/pose</topic>
            <topic>~/result</topic>
            <topic>~/measurement</topic>
            <topic>~/debug_image</topic>
            <topic>~/debug_image/compressed</topic>
            <topic>~/markers</topic>
            <topic>/diagnostics</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/measure</service>
            <service>~/measure_face</service>
          </services>
          <!-- on_demand mode asks the driver for a pair -->
          <services request="ALLOW">
            <service>camera_driver/capture</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- the coarse recognizer -->
    <enclave path="/cyl_locator/recognizer">
      <profiles>
        <profile ns="/stereo" node="recognizer">
          <!-- every node: logging, parameter events and its own parameter / type services -->
          <topics publish="ALLOW">
            <topic>/rosout</topic>
          </topics>
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
          <topics subscribe="ALLOW">
            <topic>left/image_raw</topic>
            <topic>left/camera_info</topic>
            <topic>right/image_raw</topic>
            <topic>right/camera_info</topic>
            <topic>left/image_raw/compressed</topic>
            <topic>right/image_raw/compressed</topic>
            <topic>points</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>~/pose</topic>
            <topic>~/detections</topic>
            <topic>~/markers</topic>
            <topic>/diagnostics</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/recognize</service>
          </services>
          <services request="ALLOW">
            <service>camera_driver/capture</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- the grasp node: the only one that moves the arm -->
    <enclave path="/cyl_locator/grasp">
      <profiles>
        <profile ns="/" node="grasp">
          <!-- every node: logging, parameter events and its own parameter / type services -->
          <topics publish="ALLOW">
            <topic>/rosout</topic>
          </topics>
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
          <topics publish="ALLOW">
            <topic>~/object_pose</topic>
            <topic>~/face_in_base</topic>
            <topic>~/state</topic>
            <topic>/tf</topic>
            <topic>/tf_static</topic>
            <topic>/diagnostics</topic>
          </topics>
          <!-- the arm moves only on these, and only for the cell controller (below) -->
          <services reply="ALLOW">
            <service>~/pick</service>
            <service>~/pick_part</service>
            <service>~/measure_in_base</service>
            <service>~/recover</service>
            <service>~/recover_arm</service>
          </services>
          <services request="ALLOW">
            <service>/stereo/locator/measure</service>
            <service>/stereo/recognizer/recognize</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- the cell controller (PLC bridge or supervisor) that runs the pick cycle -->
    <enclave path="/cyl_locator/cell_controller">
      <profiles>
        <profile ns="/" node="cell_controller">
          <!-- every node: logging, parameter events and its own parameter / type services -->
          <topics publish="ALLOW">
            <topic>/rosout</topic>
          </topics>
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
          <!-- the only enclave allowed to move the arm and to set the grasp node's parameters -->
          <services request="ALLOW">
            <service>/grasp/pick</service>
            <service>/grasp/pick_part</service>
            <service>/grasp/measure_in_base</service>
            <service>/grasp/recover</service>
            <service>/grasp/recover_arm</service>
            <service>/grasp/describe_parameters</service>
            <service>/grasp/get_parameter_types</service>
            <service>/grasp/get_parameters</service>
            <service>/grasp/list_parameters</service>
            <service>/grasp/set_parameters</service>
            <service>/grasp/set_parameters_atomically</service>
            <service>/grasp/get_type_description</service>
          </services>
          <topics subscribe="ALLOW">
            <topic>/grasp/state</topic>
            <topic>/grasp/object_pose</topic>
            <topic>/grasp/face_in_base</topic>
            <topic>/tf</topic>
            <topic>/tf_static</topic>
            <topic>/diagnostics</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <!-- an operator's tools: ros2 CLI, rviz, ros2 bag record (never the arm) -->
    <enclave path="/cyl_locator/operator">
      <profiles>
        <profile ns="/" node="operator">
          <!-- every node: logging, parameter events and its own parameter / type services -->
          <topics publish="ALLOW">
            <topic>/rosout</topic>
          </topics>
          <topics publish="ALLOW" subscribe="ALLOW">
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
          <!-- watch and record every topic -->
          <topics subscribe="ALLOW">
            <topic>/*</topic>
          </topics>
          <!-- measure, and tune the stereo nodes; read (not set) the grasp node's parameters -->
          <services request="ALLOW">
            <service>/stereo/locator/measure</service>
            <service>/stereo/locator/measure_face</service>
            <service>/stereo/recognizer/recognize</service>
            <service>/stereo/camera_driver/capture</service>
            <service>/stereo/camera_driver/describe_parameters</service>
            <service>/stereo/camera_driver/get_parameter_types</service>
            <service>/stereo/camera_driver/get_parameters</service>
            <service>/stereo/camera_driver/list_parameters</service>
            <service>/stereo/camera_driver/set_parameters</service>
            <service>/stereo/camera_driver/set_parameters_atomically</service>
            <service>/stereo/camera_driver/get_type_description</service>
            <service>/stereo/locator/describe_parameters</service>
            <service>/stereo/locator/get_parameter_types</service>
            <service>/stereo/locator/get_parameters</service>
            <service>/stereo/locator/list_parameters</service>
            <service>/stereo/locator/set_parameters</service>
            <service>/stereo/locator/set_parameters_atomically</service>
            <service>/stereo/locator/get_type_description</service>
            <service>/stereo/recognizer/describe_parameters</service>
            <service>/stereo/recognizer/get_parameter_types</service>
            <service>/stereo/recognizer/get_parameters</service>
            <service>/stereo/recognizer/list_parameters</service>
            <service>/stereo/recognizer/set_parameters</service>
            <service>/stereo/recognizer/set_parameters_atomically</service>
            <service>/stereo/recognizer/get_type_description</service>
            <service>/grasp/describe_parameters</service>
            <service>/grasp/get_parameter_types</service>
            <service>/grasp/get_parameters</service>
            <service>/grasp/list_parameters</service>
            <service>/grasp/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
