# TSMC of Wang, Chai and Zhai (2009), eq. 21-22, with the paper's gains (Section IV-C).
# Load with: tsmc controller --ros-args --params-file config/tsmc.yaml
tsmc_controller:
  ros__parameters:
    controller_type: tsmc
    gains:
      K: [0.4, 0.4, 0.6]            # A / (rad/s)^r
      Lambda: [10.0, 10.0, 10.0]
      Gamma: 0.2                    # scalar = Gamma * I (l x l)
      sigma: 0.003                  # A
      sigma1: 0.005                 # A
      p: [5, 7]                     # p = p1/p2, positive odd integers, 1/2 < p < 1
      r: [9, 11]                    # r = r1/r2
      es: [1.0e-4, 1.0e-4, 1.0e-4]  # rad
    rbf:                            # not given by the paper: see README "Choices"
      num_centres: 21               # l
      width: 1.0                    # sigma_j, in scaled input units
      # expected range of each input group [q, q_dot, q_r_dot, q_r_ddot] (rad, rad/s, rad/s,
      # rad/s^2), broadcast to the n joints; 4n values give each input its own range.
      input_min: [-1.5, -1.5, -3.0, -30.0]
      input_max: [1.5, 1.5, 3.0, 30.0]
    velocity_filter:
      time_constant: 0.005          # s, dirty derivative s / (tau s + 1)
