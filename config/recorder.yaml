# tsmc recorder (tsmc_ros/nodes/recorder.py). Load with: tsmc recorder --ros-args --params-file config/recorder.yaml
tsmc_recorder:
  ros__parameters:
    output: ''             # bag directory; '' = tsmc_<date>-<time> in the working directory (or --output DIR)
    overwrite: false       # false: refuse an existing, non-empty bag directory
    topics: []             # [] = every topic of the package (tsmc_ros/topics.py, PACKAGE_TOPICS)
    run_name: ''
    controller_type: ''    # the run name used by `tsmc metrics` (else the bag name)
    seed: 0
    metadata_json: ''      # extra JSON object merged into the bag metadata
    split_size_mb: 0.0     # start a new <name>_<i>.mcap after this many MB; 0 = off
    split_duration: 0.0    # ... or after this many seconds of log time; 0 = off
    compression: zstd      # zstd (level 1) | lz4 | none (MCAP chunk compression)
    chunk_size: 1048576    # bytes per MCAP chunk
    nominal_period: 0.001  # s; /joint_states stamp gaps longer than this count as drops
    param_delay: 1.0       # s after start: first read of the other nodes' parameters
    param_timeout: 2.0     # s: budget for reading parameters (per collection)
    arm: ''                # whose URDF is stored as /robot_description and used for /tf ('' =
                           # tsmc_arm, the default arm) ...
    urdf: ''               # ... unless this names one; '' = the arm's
    derive_tf: true        # write /tf (from /joint_states), /tf_static and /robot_description
    scheduling: normal     # normal | idle (SCHED_IDLE: runs on what a realtime loop leaves of the
                           # cores; tsmc experiment and the launch file pick it in realtime) | nice
    intake: tap            # tap (a batch taken from the subscriptions every tap_period, no
                           # callback per message: the cheaper) | callbacks (one per message)
    tap_period: 0.020      # s between the recorder's wakes (its one timer: the tap, the match
                           # check, the parameter reader), in (0, 1]; measured: 10 ms cost more
                           # CPU, 40 ms more deadline misses of a realtime loop beside it
