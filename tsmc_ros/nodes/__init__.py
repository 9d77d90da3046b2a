"""The ROS 2 nodes (rclpy): thin adapters between topics and the pure core.

Data path: :mod:`sim_driver` publishes ``/joint_states`` -> :mod:`controller` answers with armature
currents -> :mod:`sim_driver`; :mod:`recorder` writes everything beside them; :mod:`replay`
republishes a bag; :mod:`composed` runs driver and controller in one process; :mod:`viz` serves the
arm to Foxglove; :mod:`send_trajectory` injects a trajectory. :mod:`node_cli` is their shared
start-up and exit plumbing, :mod:`tf_publisher` the driver's own ``/tf`` where ``tf2_msgs`` exists.
"""
