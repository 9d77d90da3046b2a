"""tsmc_ros: neural-network terminal sliding-mode control (Wang, Chai, Zhai 2009) on ROS 2."""
__version__ = '0.1.0'
