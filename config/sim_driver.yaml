# sim_driver: the simulated test bed of docs/MODEL.md, sections 2-3 (PyBullet arm, DC-motor
# drives through harmonic drives, encoders). Load with
# `--ros-args --params-file config/sim_driver.yaml`; the in-process experiment reads the same
# file through sim_driver.plant.PlantParams.default().
# Per-joint values are listed in the order of joint_names; a scalar means every joint.
sim_driver:
  ros__parameters:
    # --- driver loop -----------------------------------------------------------------------
    mode: lockstep              # lockstep (wait for each command) | realtime (1 kHz wall clock)
    rate: 1000.0                # control rate (Hz); sample k has stamp k / rate
    duration: 0.0               # sim time (s) after which the driver exits 0; 0 = forever
    seed: 0                     # seeds encoder noise and the noise disturbance
    watchdog_timeout: 0.005     # s without a valid command -> current zeroed (5 periods)
    lockstep_timeout: 1.0       # lockstep: wall s to wait for a sample's command
    lockstep_retries: 3         # lockstep: re-publications of the sample within that wait
    lockstep_busy_wait: 0.0     # lockstep: wall s of each wait for a command spent polling
                                # for it (one core busy) before blocking; 0 = block at once
    startup_timeout: 30.0       # wall s to wait for discovery (and, lockstep, the first command)
    wait_for_subscribers: 1     # matched /joint_states subscribers needed before sample 0
    wait_for_recorder: false    # also wait for matched readers of /clock and the ground truth
    discovery_wait: 1.5         # wall s from start for DDS to discover readers already running
                                # (a recorder); each one the graph shows must match first.
                                # With config/fastdds.xml (250 ms announcements); 4.0 without
    deadline: 0.8               # realtime: command deadline as a fraction of the period
    publish_velocity: false     # fill /joint_states velocity with (y_k - y_k-1) / T
    diagnostics_period: 1.0     # wall s between /diagnostics messages
    sched_priority: 0           # 1-99: run the process in SCHED_FIFO at this priority (needs
                                # root or CAP_SYS_NICE; fewer realtime misses); 0 = normal
    gc_freeze: true             # the startup objects frozen out of the garbage
                                # collector before the loop (no ~20 ms full collection mid-run)
    timer_slack_ns: 0           # ns a timed wait of the process may oversleep; 0 = leave the
                                # platform's (Linux: 50000); 1 measured no better here
    cpu_affinity: -1            # the CPU every thread of the process runs on (e.g. 0, the
                                # controller on 1); -1 = the kernel's choice
    tf_rate: 50.0               # Hz of the driver's own /tf where tf2_msgs exists (full ROS); 0 = off
    # --- plant: the arm ----------------------------------------------------------------------
    # An arm is a folder: URDF + arm.yaml (joint names, drive and sensor table: torque_constant,
    # rotor_inertia, gear_ratio, motor_viscous, joint_viscous, motor_coulomb[_negative],
    # coulomb_velocity, current_limit, encoder_resolution; default reference). Shipped:
    # sim_driver/arms/tsmc_arm (the paper experiment's) and sim_driver/arms/puma560; or the path of
    # a folder of yours. Any table entry can be overridden here or with -p (one value per joint,
    # or one for all); joint_names, initial_position, initial_velocity and disturbance_amplitude
    # are per joint too (default: the arm's names, zeros).
    arm: ''                     # '' = tsmc_arm, the default arm
    urdf: ''                    # '' = the arm's URDF
    physics_dt: 0.001           # physics step (s); 1/rate must be an integer multiple of it
    gravity: 9.81               # m/s^2
    gui: false                  # PyBullet GUI instead of DIRECT
    # --- plant: sensors and options (all off by default) ------------------------------------
    encoder_noise: 0.0          # std of position noise before counting (rad)
    payload_mass: 0.0           # point mass at payload_link (kg)
    payload_link: ''            # '' = the arm's tool link
    disturbance_type: none      # none | sine | step | pulse | noise (joint-side torque)
    disturbance_frequency: 0.0  # Hz (sine)
    disturbance_start: 0.0      # s
    disturbance_duration: 0.0   # s it lasts from disturbance_start; 0 = no end (pulse needs > 0)
    current_lag: 0.0            # current-loop time constant (s); 0 = ideal current drive
