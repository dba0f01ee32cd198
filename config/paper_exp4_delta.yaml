# Experiment 4 (Sec. IV-D, Figs. 11-13): the qbdelta (a 3-dof Delta driven by three qbmoves, MuJoCo)
# moves its end-effector rest-to-rest from target T1 to T2, its tool passing between the two columns
# of obstacle O1 and jumping over the barricade O2 (soft_ilc_ros/sim/delta_task.py).  The desired
# trajectory is the demonstrated end-effector path solved by the inverse kinematics
# (paper_exp4_delta_trajectory.csv); d(t) is stiff over the targets and soft past the obstacles
# (paper_exp4_delta_stiffness.csv); R = 3.  Trials blocked by an obstacle are learned from
# (abort_mode: contact_tolerant).
#
#   soft-ilc simulate config/paper_exp4_delta.yaml --iterations 150 --out results/exp4
/**/controller:
  ros__parameters:
    joints: [qbmove1, qbmove2, qbmove3]
    model:
      inertia: [0.006, 0.006, 0.006]      # joint-space inertia of the Delta at qhat(0), rounded
      damping: [0.02, 0.02, 0.02]
      load_torque: [0.34, 0.10, 0.52]     # holding torques at qhat(0) (truth 0.344 / 0.097 / 0.515 N m)
      spring: qbmove
    Q: [1.0, 0.01]
    R: 3.0
    delta: 0.0
    epsilon: 0.9
    alpha: 1.0
    control_rate: 200.0
    trajectory:
      type: csv
      path: paper_exp4_delta_trajectory.csv
    stiffness:
      type: csv
      path: paper_exp4_delta_stiffness.csv
    velocity_filter_cutoff: 15.0
    abort_mode: contact_tolerant
    contact_abort_error: 1.5
    max_iterations: 150
    settle_time: 1.0
    # Homing over the obstacles (a straight line in joint space from T2 would drag the tool back
    # through O2 and O1): up to 12 cm above the working height between O1 and O2, across to 6 cm
    # above T1, then down to r_ff(0).  Motor positions r (rad, qbmove1..3 per waypoint) = the
    # Delta IK (soft_ilc_ros/model/delta.py) of the plate centres (0, -0.005, z_work + 0.12) and
    # T1 + (0, 0, 0.06), rounded to 1e-4 rad; the same route serves a homing from T1 (the first
    # trial) and from where a blocked trial stopped.  Checked contact-free in the MuJoCo scene
    # from the T2 end pose and from T1 (test/unit/test_delta_task.py).
    homing_waypoints: [1.1094, 0.9215, 1.426, 0.8366, -0.2336, 0.9512]
    homing_time: 4.0
/**/sim_driver:
  ros__parameters:
    joints: [qbmove1, qbmove2, qbmove3]
    rate: 200.0
    command_timeout: 0.5
    robot:
      # the preset's lab imperfections: 12-bit shaft and motor encoders (2 pi / 4096 rad per
      # count), 10 ms motor servo lag, 8 rad/s motor speed, 1.5 A motor current limit
      # (soft_ilc_ros/sim/delta_task.py)
      preset: qbdelta_exp4
      backend: mujoco
      servo_time_constant: 0.01
      servo_velocity_limit: 8.0
