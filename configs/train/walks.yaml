# The headline method on walks, with earned authority (issue 32; docs/no-harm.md): the same
# observation, residual action and cloning as configs/train/headline.yaml, trained on the
# random-walk distribution (configs/scenarios/walks.yaml: level at changing speeds, ramps,
# stairs, standing) and chosen on walks-validation; the residual's correction counts only as
# far as the last sensed stride's tracking error earns it (none below 3 deg RMS, all from
# 4 deg), so a wearer the schedule already tracks gets the schedule. A budget cut to fit a
# shared 2-core machine: 64 cloning subjects, 6.3 M PPO steps (headline: 256 and 12.6 M).
project_config: ../paper.yaml
overrides:
  - env.observation.gait_phase=true
  - env.observation.reference=true
  - env.observation.history_length=4
  - env.action.mode=residual
  - env.action.residual_range_deg=60
  - env.reward.servo_travel_weight_per_deg=0.002
  - env.action.schedule_alone_from_pct=75
  - env.action.filter_time_constant_s=0.05
  - env.action.filter_input=residual       # the filter on the correction: no authority = the schedule itself
  - "env.action.authority={from_error_deg: 3.0, full_error_deg: 4.0}"
training_scenario: walks
algorithm: ppo
total_timesteps: 6291456
critic_warmup_steps: 262144
n_envs: 64
vectorization: batched
seed: 0
normalize_observations: true
normalize_rewards: true
checkpoint_every_steps: 524288
eval: {scenario: walks-validation, seeds: 20, every_steps: 524288, baseline: "feedforward:sensed"}
torch_threads: 1
hyperparameters:
  learning_rate: 0.0003
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.1
  ent_coef: 0.0
policy_kwargs:
  net_arch: [64, 64]
  log_std_init: -2.0
pretrain:
  subjects: 64
  strides: 2
  seeds_start: 500000
  mean_strides: true
  oracle: {knot_spacing_pct: 5.0, last_knot_pct: 70.0, population_per_knot: 4, generations: 40, restarts: 1, polish: false}
  jobs: 1
  cache_dir: ../../runs/pretrain-cache
  epochs: 200
  learning_rate: 0.001
  batch_size: 512
  loss: l1
