# Linear SMC with the same RBF network (the paper's LSMC baseline, Section IV-C).
tsmc_controller:
  ros__parameters:
    controller_type: lsmc
    gains:
      K: [0.3, 0.3, 0.5]            # A / (rad/s)
      Lambda: [30.0, 30.0, 30.0]    # 1/s
      Gamma: 0.4
      sigma: 0.006                  # A
    rbf:
      num_centres: 21
      width: 1.0
      input_min: [-1.5, -1.5, -3.0, -30.0]
      input_max: [1.5, 1.5, 3.0, 30.0]
    velocity_filter:
      time_constant: 0.005
