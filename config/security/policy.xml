<?xml version="1.0" encoding="UTF-8"?>
<!--
  SROS2 access-control policy of soft_ilc_ros (sros2 policy format 0.2.0).

  One enclave per executable; each may publish, subscribe, serve and call exactly the names
  listed here, everything else is denied.  The controller enclave has one profile per node
  name the launch files use (controller; controller_j1..3 of per_joint_controllers:=true).  The profiles are for robots in the root namespace
  ("/"); for `namespace:=robot1` change every ns="/" to ns="/robot1" and the absolute names
  /controller/... to /robot1/controller/....

    ros2 security create_keystore ~/sros2_keystore
    ros2 security create_enclave ~/sros2_keystore /soft_ilc_ros/controller    (same for the others)
    ros2 security create_permission ~/sros2_keystore /soft_ilc_ros/controller \
        $(ros2 pkg prefix soft_ilc_ros)/share/soft_ilc_ros/config/security/policy.xml

  or without the ros2 security CLI:
    python3 -m soft_ilc_ros.security create ~/sros2_keystore
-->
<policy version="0.2.0">
  <enclaves>
    <enclave path="/soft_ilc_ros/controller">
      <profiles>
        <profile ns="/" node="controller">
          <topics publish="ALLOW">
            <topic>command</topic>
            <topic>~/reference</topic>
            <topic>~/feedforward</topic>
            <topic>~/feedback</topic>
            <topic>~/iteration</topic>
            <topic>~/iteration_metrics</topic>
            <topic>~/identification</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>joint_states</topic>
            <topic>contact_wrench</topic>
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/run_trial</service>
            <service>~/update</service>
            <service>~/learn</service>
            <service>~/reset</service>
            <service>~/abort</service>
            <service>~/identify</service>
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
        <!-- executor: events: the fast-path node of controller (nodes/fast_path.py) -->
        <profile ns="/" node="controller_loop">
          <topics publish="ALLOW">
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>joint_states</topic>
            <topic>/clock</topic>
          </topics>
        </profile>
        <profile ns="/" node="controller_j1">
          <topics publish="ALLOW">
            <topic>command</topic>
            <topic>~/reference</topic>
            <topic>~/feedforward</topic>
            <topic>~/feedback</topic>
            <topic>~/iteration</topic>
            <topic>~/iteration_metrics</topic>
            <topic>~/identification</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>joint_states</topic>
            <topic>contact_wrench</topic>
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/run_trial</service>
            <service>~/update</service>
            <service>~/learn</service>
            <service>~/reset</service>
            <service>~/abort</service>
            <service>~/identify</service>
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
        <!-- executor: events: the fast-path node of controller_j1 (nodes/fast_path.py) -->
        <profile ns="/" node="controller_j1_loop">
          <topics publish="ALLOW">
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>joint_states</topic>
            <topic>/clock</topic>
          </topics>
        </profile>
        <profile ns="/" node="controller_j2">
          <topics publish="ALLOW">
            <topic>command</topic>
            <topic>~/reference</topic>
            <topic>~/feedforward</topic>
            <topic>~/feedback</topic>
            <topic>~/iteration</topic>
            <topic>~/iteration_metrics</topic>
            <topic>~/identification</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>joint_states</topic>
            <topic>contact_wrench</topic>
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/run_trial</service>
            <service>~/update</service>
            <service>~/learn</service>
            <service>~/reset</service>
            <service>~/abort</service>
            <service>~/identify</service>
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
        <!-- executor: events: the fast-path node of controller_j2 (nodes/fast_path.py) -->
        <profile ns="/" node="controller_j2_loop">
          <topics publish="ALLOW">
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>joint_states</topic>
            <topic>/clock</topic>
          </topics>
        </profile>
        <profile ns="/" node="controller_j3">
          <topics publish="ALLOW">
            <topic>command</topic>
            <topic>~/reference</topic>
            <topic>~/feedforward</topic>
            <topic>~/feedback</topic>
            <topic>~/iteration</topic>
            <topic>~/iteration_metrics</topic>
            <topic>~/identification</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>joint_states</topic>
            <topic>contact_wrench</topic>
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/run_trial</service>
            <service>~/update</service>
            <service>~/learn</service>
            <service>~/reset</service>
            <service>~/abort</service>
            <service>~/identify</service>
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
        <!-- executor: events: the fast-path node of controller_j3 (nodes/fast_path.py) -->
        <profile ns="/" node="controller_j3_loop">
          <topics publish="ALLOW">
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>joint_states</topic>
            <topic>/clock</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/soft_ilc_ros/sim_driver">
      <profiles>
        <profile ns="/" node="sim_driver">
          <topics publish="ALLOW">
            <topic>joint_states</topic>
            <topic>contact_wrench</topic>
            <topic>~/timing</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>command</topic>
            <topic>/clock</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/set_motors</service>
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
        <!-- executor: events: the fast-path node of sim_driver (nodes/fast_path.py) -->
        <profile ns="/" node="sim_driver_loop">
          <topics publish="ALLOW">
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>command</topic>
            <topic>/clock</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/soft_ilc_ros/qbmove_driver">
      <profiles>
        <profile ns="/" node="qbmove_driver">
          <topics publish="ALLOW">
            <topic>joint_states</topic>
            <topic>/diagnostics</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>command</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/get_info</service>
            <service>~/set_motors</service>
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
        <!-- executor: events: the fast-path node of qbmove_driver (nodes/fast_path.py) -->
        <profile ns="/" node="qbmove_driver_loop">
          <topics publish="ALLOW">
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>command</topic>
          </topics>
        </profile>
      </profiles>
    </enclave>
    <!-- the teacher: `soft-ilc teach` over ROS (its node name is soft_ilc_teach_<pid>): reads the
         joint states, commands the hold at minimum stiffness, switches the drivers' motors off
         and on (mode off).  It moves the robot, so it is not the operator's enclave. -->
    <enclave path="/soft_ilc_ros/teacher">
      <profiles>
        <profile ns="/" node="soft_ilc_teach_*">
          <topics publish="ALLOW">
            <topic>command</topic>
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>joint_states</topic>
          </topics>
          <services request="ALLOW">
            <service>/sim_driver/set_motors</service>
            <service>/qbmove_driver/set_motors</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <!-- the operator: `soft-ilc trial|learn|update|reset|abort|identify` and `ros2 param` on the
         controller (its node name is soft_ilc_cli_<pid>_<n>) -->
    <enclave path="/soft_ilc_ros/operator">
      <profiles>
        <profile ns="/" node="soft_ilc_cli_*">
          <topics publish="ALLOW">
            <topic>/rosout</topic>
            <topic>/parameter_events</topic>
          </topics>
          <topics subscribe="ALLOW">
            <topic>/controller/iteration</topic>
            <topic>/controller_j1/iteration</topic>
            <topic>/controller_j2/iteration</topic>
            <topic>/controller_j3/iteration</topic>
          </topics>
          <services request="ALLOW">
            <service>/controller/run_trial</service>
            <service>/controller/update</service>
            <service>/controller/learn</service>
            <service>/controller/reset</service>
            <service>/controller/abort</service>
            <service>/controller/identify</service>
            <service>/controller/describe_parameters</service>
            <service>/controller/get_parameters</service>
            <service>/controller/list_parameters</service>
            <service>/controller/set_parameters</service>
            <service>/controller_j1/run_trial</service>
            <service>/controller_j1/update</service>
            <service>/controller_j1/learn</service>
            <service>/controller_j1/reset</service>
            <service>/controller_j1/abort</service>
            <service>/controller_j1/identify</service>
            <service>/controller_j1/describe_parameters</service>
            <service>/controller_j1/get_parameters</service>
            <service>/controller_j1/list_parameters</service>
            <service>/controller_j1/set_parameters</service>
            <service>/controller_j2/run_trial</service>
            <service>/controller_j2/update</service>
            <service>/controller_j2/learn</service>
            <service>/controller_j2/reset</service>
            <service>/controller_j2/abort</service>
            <service>/controller_j2/identify</service>
            <service>/controller_j2/describe_parameters</service>
            <service>/controller_j2/get_parameters</service>
            <service>/controller_j2/list_parameters</service>
            <service>/controller_j2/set_parameters</service>
            <service>/controller_j3/run_trial</service>
            <service>/controller_j3/update</service>
            <service>/controller_j3/learn</service>
            <service>/controller_j3/reset</service>
            <service>/controller_j3/abort</service>
            <service>/controller_j3/identify</service>
            <service>/controller_j3/describe_parameters</service>
            <service>/controller_j3/get_parameters</service>
            <service>/controller_j3/list_parameters</service>
            <service>/controller_j3/set_parameters</service>
          </services>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
            <service>~/get_type_description</service>
          </services>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
