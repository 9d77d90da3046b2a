"""Pure I/O, no rclpy: the bytes and files the nodes and tools share.

Modules: :mod:`cdr` (JointState and Clock codecs of the 1 kHz loop), :mod:`bag` (rosbag2 MCAP
writer and numpy reader), :mod:`config` (``config/*.yaml`` parameter files), :mod:`loss` (loss
accounting of a recording), :mod:`tf` (``/tf`` and ``/robot_description`` bytes).
"""
