# Experiment 2 (Sec. IV-B), 3-dof serial chain (Fig. 2d) in the vertical plane, with a spring in
# parallel to the base joint so that its torque stays within the actuator's limit.  The spring is
# NOT in the controller's model (a disturbance for the learning, as in the paper); only the
# holding torques Delta_i at the initial pose qhat(0) = [-pi/12, pi/12, -pi/12] are known
# (measured as the torque needed to hold the pose).  Stiffness inputs 'c', 'b', 'a' (Fig. 6), R = 3 (base)
# and R = 30 for the two light outer joints (see R_joints below).
#
#   soft-ilc simulate config/paper_exp2_3dof.yaml --iterations 20
/**/controller:
  ros__parameters:
    joints: [qbmove1, qbmove2, qbmove3]
    model:
      inertia: [0.027, 0.007, 0.0006]   # rough estimates (truth at qhat(0): 0.035 / 0.009 / 0.00074)
      damping: [0.02, 0.02, 0.02]
      load_torque: [-0.55, 0.70, 0.08]  # holding torques at qhat(0) (truth -0.567 / 0.718 / 0.085 N m)
      spring: qbmove
    Q: [1.0, 0.01]
    R: 3.0
    # Per-joint R_i (17): the paper's R = 3 for the base and R = 30 for the two light outer joints.  With
    # R = 3 everywhere the middle joint's on-line feedback (delta 1.13 N m/rad) and the flange's drive a
    # coupled 12-15 Hz mode of joints 2-3 unstable as soon as the command acts one control period after
    # its measurement, which is what every real loop does (driver: read, publish, apply next cycle):
    # measured off-line with a 1-sample command delay (soft-ilc simulate --command-delay 1, 4 s trials),
    # E(1..5) = 0.054, 0.039, 0.046, 0.050, 0.041 with the feedback chattering at 12.5 Hz, vs 0.037 ... 0.025
    # without delay.  R = 10 on joints 2-3 tolerates 3 samples of delay (diverges at 4, and over the emulated
    # hardware on a loaded machine); R = 30 learns the same up to 8 samples (40 ms).  30 iterations with
    # 0 / 1 / 4 samples of delay: -85.2 / -85.0 / -81.2 % (paper's R = 3 everywhere, no delay: -89.8 %).
    R_joints: [3.0, 30.0, 30.0]
    delta: 0.0
    epsilon: 0.9
    alpha: 1.0
    control_rate: 200.0
    trajectory:
      type: paper_exp2
    stiffness:
      type: paper_exp2
      profiles: [c, b, a]
    velocity_filter_cutoff: 5.0   # the light distal joints chatter with 15 Hz: the velocity estimated from
                                  # quantized (pi/16384) positions is too noisy for their derivative gains
    max_iterations: 30
    settle_time: 1.0
/**/sim_driver:
  ros__parameters:
    joints: [qbmove1, qbmove2, qbmove3]
    rate: 200.0
    command_timeout: 0.5
    robot:
      preset: exp2_3dof         # vertical; base parallel spring 2.0 N m/rad balancing gravity at q = 0
      gravity: true
      parallel_stiffness: [2.0, 0.0, 0.0]
      damping: [0.026, 0.026, 0.012]   # truth: the controller assumes 0.02 everywhere
      coulomb: [0.005, 0.005, 0.003]
      quantization: 0.00019174759848570515
      servo_time_constant: 0.01
      servo_velocity_limit: 8.0
