# The verdict: the tuned design of each controller and the hand-set design from before tuning,
# on 1000 held-out Monte Carlo plants of the paper scenario (8 pi s); the same plant per seed for
# every design and controller (paired). 6000 runs.
#   tsmc tune config/campaigns/tune.yaml --out results/tune
#   tsmc verdict config/campaigns/verdict.yaml --tuned results/tune --out results/verdict
name: verdict
duration: 25.132741228718345      # 8 pi s
controllers: [tsmc, lsmc, pd]
designs: [tuned, default]         # default: config/<type>.yaml with the fixed controller keys
                                  # below (the hand-set design); tuned: best.json of --tuned
                                  # over that (its values override fixed)
reference: paper
seeds: 1000                       # seeds 0..999, held out: disjoint from the tuning's training
                                  # seeds 1001-1003 (checked)
training_spec: tune.yaml          # the tuning spec, for that check
fixed:                            # the hand-set design before tuning (the default design)
  controller.rbf.width: 1.0
  controller.rbf.input_min: [-1.5, -1.5, -3.0, -30.0]   # q, q_dot, q_r_dot, q_r_ddot
  controller.rbf.input_max: [1.5, 1.5, 3.0, 30.0]
  controller.velocity_filter.time_constant: 0.005       # s
random:                           # the same uncertainty model as the tuning
  plant.payload_mass: {dist: uniform, low: 0.0, high: 1.0}                 # kg
  plant.torque_constant:          # N m/A, +-20 %, one draw per joint
    {dist: uniform, low: [0.048, 0.048, 0.048], high: [0.072, 0.072, 0.072]}
  plant.motor_coulomb:            # N m, one draw per joint
    {dist: loguniform, low: [0.005, 0.005, 0.005], high: [0.02, 0.02, 0.02]}
  plant.encoder_noise: {dist: uniform, low: 0.0, high: 2.6e-4}             # rad, 0-2 counts
  plant.current_lag: {dist: uniform, low: 0.0, high: 1.0e-3}               # s
