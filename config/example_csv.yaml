# Example: a task given as CSV files (relative paths are resolved against this file's folder).
# 1-dof horizontal qbmove as in paper_exp1.yaml; trajectory from example_trajectory.csv (t, q_1),
# stiffness input d(t) from example_stiffness.csv (t, d_1), R chosen from a stiffness budget.
#
#   soft-ilc gains config/example_csv.yaml
#   soft-ilc simulate config/example_csv.yaml --iterations 20 --out results/example_csv
/**/controller:
  ros__parameters:
    joints: [qbmove1]
    model:
      inertia: [0.005]
      damping: [0.02]
      load_torque: [0.0]
      spring: qbmove
    Q: [1.0, 0.01]
    R: 1.0                   # ignored: delta > 0
    delta: 0.5               # N m/rad: R is chosen so that max sigma |K_pon| <= 0.5
    epsilon: 0.9
    alpha: 1.0
    control_rate: 200.0
    trajectory:
      type: csv
      path: example_trajectory.csv
    stiffness:
      type: csv
      path: example_stiffness.csv
    velocity_filter_cutoff: 15.0
    max_iterations: 20
    settle_time: 1.0
/**/sim_driver:
  ros__parameters:
    joints: [qbmove1]
    rate: 200.0
    command_timeout: 0.5
    robot:
      preset: exp1_1dof
      gravity: false
      damping: [0.014]
      coulomb: [0.004]
      quantization: 0.00019174759848570515
      servo_time_constant: 0.01
      servo_velocity_limit: 8.0
