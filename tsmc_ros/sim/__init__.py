"""The simulated test bed (pure: PyBullet and numpy, no rclpy).

Modules: :mod:`plant` (the arm with DC-motor drives through harmonic drives, encoder, disturbances),
:mod:`kinematics` (forward kinematics from the URDF), :mod:`dh` (an independent DH model the tests
check the URDF against). ``urdf/tsmc_arm.urdf`` is the shipped arm.
"""
