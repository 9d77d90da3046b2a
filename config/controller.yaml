# Node-level parameters of the controller node (tsmc controller / ros2 run tsmc_ros controller).
# The law's gains come from config/<controller_type>.yaml (tsmc.yaml, lsmc.yaml, pd.yaml); pass
# both files, this one first:
#   tsmc controller --ros-args --params-file config/controller.yaml --params-file config/tsmc.yaml
# Every parameter is read-only once the node runs.
tsmc_controller:
  ros__parameters:
    controller_type: tsmc           # tsmc | lsmc | pd (the law files set it too)
    velocity_source: filter         # filter: the loop's first-order filter on q (paper);
                                    # message: /joint_states velocity when present, else filter
    reference: paper                # paper: Section IV-C sinusoids from the first sample after
                                    #   activation; hold: hold q at that sample; topic: command
                                    #   nothing until a trajectory arrives on
                                    #   /tsmc_controller/joint_trajectory (all modes accept them)
    state_timeout: 0.25             # s: no fresh /joint_states for this long (steady time), or a
                                    # sample this far behind /clock (use_sim_time) is stale
    autostart: true                 # configure + activate at start (no lifecycle manager needed)
    arm: ''                         # shipped arm name or folder path (as the driver's `arm`;
                                    # '' = tsmc_arm, the default arm):
                                    # its joint names, the `paper` reference's sinusoids and its
                                    # controllers.yaml designs over config/<type>.yaml
    joint_names: []                 # [] = the arm's
    period: 0.001                   # s, nominal sample period (velocity filter, weight update);
                                    # must equal the driver's period
    diagnostics_period: 1.0         # s, /diagnostics publication period (steady clock)
    sched_priority: 0               # 1-99: run the process in SCHED_FIFO at this priority
                                    # (needs root or CAP_SYS_NICE); 0 = normal scheduling
    gc_freeze: true                 # the startup objects frozen out of the garbage
                                    # collector before the loop (no ~20 ms full collection mid-run)
    timer_slack_ns: 0               # ns a timed wait of the process may oversleep; 0 = leave
                                    # the platform's (Linux: 50000); 1 measured no better here
    cpu_affinity: -1                # the CPU every thread of the process runs on (e.g. 1,
                                    # the driver on 0); -1 = the kernel's choice
