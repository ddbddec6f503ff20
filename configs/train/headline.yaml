# `make headline`: the training method of the headline result, run for five seeds
# (`ankle train --seeds 0-4`). Behaviour cloning of the oracle on the training distribution
# gives the start; the critic then learns alone for 16 rollouts (the cloned actor and the
# observation statistics held fixed),
# and PPO fine-tunes for 12.6 M steps; the bundle kept (best/) is the one that does best on the
# whole `validation` scenario set, so neither `randomised` nor `held-out` choose it.
# Variants tried and their figures: docs/headline_summary.md.
project_config: ../paper.yaml
overrides:
  - env.observation.gait_phase=true     # sensed phase and stride period
  - env.observation.reference=true      # reference at the sensed phase, tracking error
  - env.observation.history_length=4    # the last 4 observations (40 ms), newest first
  - env.action.mode=residual            # action 0 = feedforward:sensed
  - env.action.residual_range_deg=60    # 30 clips 40 % of the oracle's corrections, 90 clones worse
  - env.reward.servo_travel_weight_per_deg=0.002
  - env.action.schedule_alone_from_pct=75   # late swing: the schedule alone (servo travel, no tracking)
  - env.action.filter_time_constant_s=0.05  # 50 ms low-pass on the command (targets cloned through it)
training_scenario: randomised
algorithm: ppo
total_timesteps: 12582912          # 768 PPO rollouts after the clone (6.3 M: 5.09 on validation over 5 seeds, 12.6 M: 5.00)
critic_warmup_steps: 262144        # the first 16 rollouts train the critic only
n_envs: 64
vectorization: batched
seed: 0
normalize_observations: true
normalize_rewards: true
checkpoint_every_steps: 524288
eval: {scenario: validation, seeds: 20, every_steps: 262144, baseline: "feedforward:sensed"}  # all 20: 8 let a lucky early bundle win
torch_threads: 1
hyperparameters:
  learning_rate: 0.0003             # 5e-5 kept the clone's bias on the paper's subject (seed 0, validation / val-nominal: 4.93 / 2.84 against 4.94 / 2.63; docs)
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.1
  ent_coef: 0.0
policy_kwargs:
  net_arch: [64, 64]
  log_std_init: -2.0                # exploration std 0.14 of the action range around the clone
pretrain:
  subjects: 256                     # seeds 500000.. of the training distribution (64, 128, 512: docs)
  strides: 2
  seeds_start: 500000
  mean_strides: true                # plans that do not foresee each stride's deviations
  # the plans' knots to 70 %, held after (`tail: schedule` with `schedule_weight` plans under the
  # residual policy's constraints: a far better clone, 0.1 deg worse after PPO; docs)
  oracle: {knot_spacing_pct: 5.0, last_knot_pct: 70.0, population_per_knot: 4, generations: 40, restarts: 1, polish: false, lookahead_passes: 0}
  jobs: 2
  cache_dir: ../../runs/pretrain-cache
  epochs: 200
  learning_rate: 0.001
  batch_size: 512
  loss: l1                          # the median of the oracle's corrections at a state, not their mean
