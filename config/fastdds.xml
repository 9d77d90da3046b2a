<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the tsmc_ros nodes, loaded unless FASTRTPS_DEFAULT_PROFILES_FILE (or
  FASTDDS_DEFAULT_PROFILES_FILE) names another file (tsmc_ros/nodes/node_cli.py, dds_defaults).

  Every node waits at exit until its reliable readers acknowledged what it published (the exit
  contract, docs/ARCHITECTURE.md). A reader acknowledges when the writer sends a heartbeat, every
  3 s by default: the last messages of a run waited up to 3 s for their acknowledgement. A 0.1 s
  heartbeat ends that wait within ~0.1 s; at 1 kHz it is one small extra message per 100 samples.
  The ROS QoS of each topic (history, depth, reliability, durability) still comes from the code.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="tsmc_ros_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
