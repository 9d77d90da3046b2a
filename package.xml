<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tsmc_ros</name>
  <version>0.1.0</version>
  <description>
    Neural-network terminal sliding-mode control (Wang, Chai and Zhai, IEEE TIE 56(9), 2009) of a
    current-driven manipulator: PyBullet simulation driver, controller node with PD and linear-SMC
    baselines, MCAP recorder and replay, and the paper's performance indices.
  </description>
  <maintainer email="tsmc_ros@example.org">tsmc_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key below resolves on Jazzy (test/data/rosdep_keys_jazzy.txt, checked by
       test/test_dependencies.py). What rosdep has no key for (mcap, lz4, zstandard,
       dask[distributed], optuna, foxglove-sdk) is not declared here: docs/ROS_INSTALL.md gives the
       pip line. The -pip keys are used where they exist: that pip step needs the same
       break-system-packages setting anyway, and with them rosdep installs and checks those too. -->

  <!-- ROS 2 packages (on PyPI: setup.py's `ros` extra) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- launch/sim.launch.py (full ROS installs only: no PyPI wheels) -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <!-- Python packages (setup.py install_requires) -->
  <exec_depend>python3-setuptools</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <exec_depend>python3-bokeh-pip</exec_depend>
  <exec_depend>python3-pybullet-pip</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <!-- optional at run time: where it is installed the driver publishes /tf itself -->
  <exec_depend>tf2_msgs</exec_depend>

  <!-- tests (setup.py `test` extra) -->
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-xdist</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>mcap-ros2-support</test_depend>
  <test_depend>python3-websockets</test_depend>
  <test_depend>python3-lxml</test_depend>
  <test_depend>python3-colcon-common-extensions</test_depend>
  <test_depend>pinocchio</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
