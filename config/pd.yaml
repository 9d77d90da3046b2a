# PD baseline of the paper (Section IV-C): u = Kp e + Kd e_dot.
tsmc_controller:
  ros__parameters:
    controller_type: pd
    gains:
      Kp: [12.0, 18.0, 18.0]        # A/rad
      Kd: [0.4, 0.6, 0.6]           # A s/rad
    velocity_filter:
      time_constant: 0.005
