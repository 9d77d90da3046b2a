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
    # Not given by the paper (see docs/DESIGN.md). Width, input ranges and tau are the design
    # found by `tsmc tune config/campaigns/tune.yaml` (48 trials, 4 training plants, 8 pi s;
    # docs/TUNING.md), rounded to 3 significant digits. The hand-set design before tuning was
    # width 1.0, ranges +-[1.5, 1.5, 3.0, 30.0], tau 0.005 s (pinned in the tune/verdict specs).
    rbf:
      num_centres: 21               # l
      width: 1.81                   # sigma_j, in scaled input units; tuned 1.8086
      # expected range of each input group [q, q_dot, q_r_dot, q_r_ddot] (rad, rad/s, rad/s,
      # rad/s^2), broadcast to the n joints; 4n values give each input its own range.
      # Tuned: the hand-set +-[1.5, 1.5, 3, 30] times 1.919, 2.204, 1.552, 1.121.
      input_min: [-2.88, -3.31, -4.66, -33.6]
      input_max: [2.88, 3.31, 4.66, 33.6]
    velocity_filter:
      time_constant: 0.0134         # s, dirty derivative s / (tau s + 1); tuned 0.013425
