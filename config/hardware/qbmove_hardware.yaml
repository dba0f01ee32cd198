# Three real qbmoves (IDs 1, 2, 3 on one RS-485 bus) and the ILC controller, for
#
#   ros2 launch soft_ilc_ros soft_ilc_hardware.launch.py params_file:=<a copy of this file>
#
# Check serial_port, device_ids and the task before a first run; the launch file starts the
# qbmove_driver with autostart (configure + activate: the motors switch on).  One controller
# (section controller:) drives all three joints; with per_joint_controllers:=true the launch
# file starts one controller per joint instead (sections controller_j1..controller_j3).
# Every double is written with a dot: ROS 2 reads 1 as an integer, 1.0 as a double.
/**/qbmove_driver:
  ros__parameters:
    transport: serial
    serial_port: /dev/ttyUSB0
    device_ids: [1, 2, 3]
    rate: 200.0
    command_timeout: 0.5
    autostart: true
    # SCHED_FIFO 50 for the bus loop (as ros2_control's thread_priority), the process's other
    # threads at 1, memory locked; where not permitted: a warning and normal scheduling
    realtime_priority: 50
/**/controller:
  ros__parameters:
    joints: [qbmove1, qbmove2, qbmove3]
    model: {inertia: [0.005], damping: [0.02], load_torque: [0.0], spring: qbmove}
    Q: [1.0, 0.01]
    R: 3.0
    control_rate: 200.0
    trajectory: {type: min_jerk, duration: 2.0, start: [0.0], goal: [0.3]}
    stiffness: {type: constant, value: [0.0]}
    homing_time: 3.0
    settle_time: 1.0
    abort_error: 0.3
    realtime_priority: 50          # the trial thread's stepping (see the driver's)
/**/controller_j1:
  ros__parameters:
    joints: [qbmove1]
    model: {inertia: [0.005], damping: [0.02], load_torque: [0.0], spring: qbmove}
    Q: [1.0, 0.01]
    R: 3.0
    control_rate: 200.0
    trajectory: {type: min_jerk, duration: 2.0, start: [0.0], goal: [0.3]}
    stiffness: {type: constant, value: [0.0]}
    homing_time: 3.0
    settle_time: 1.0
    abort_error: 0.3
/**/controller_j2:
  ros__parameters:
    joints: [qbmove2]
    model: {inertia: [0.005], damping: [0.02], load_torque: [0.0], spring: qbmove}
    Q: [1.0, 0.01]
    R: 3.0
    control_rate: 200.0
    trajectory: {type: min_jerk, duration: 2.0, start: [0.0], goal: [0.3]}
    stiffness: {type: constant, value: [0.0]}
    homing_time: 3.0
    settle_time: 1.0
    abort_error: 0.3
/**/controller_j3:
  ros__parameters:
    joints: [qbmove3]
    model: {inertia: [0.005], damping: [0.02], load_torque: [0.0], spring: qbmove}
    Q: [1.0, 0.01]
    R: 3.0
    control_rate: 200.0
    trajectory: {type: min_jerk, duration: 2.0, start: [0.0], goal: [0.3]}
    stiffness: {type: constant, value: [0.0]}
    homing_time: 3.0
    settle_time: 1.0
    abort_error: 0.3
