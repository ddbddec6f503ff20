# The worked example in README: 12 trials of a short PPO run (about 40 s each on 2 cores),
# sampled hyperparameters, a reward weight and an observation term, three training seeds.
description: demo sweep - PPO learning rate, epochs, discount, effort weight, the heel-strike clock, 3 seeds
train: demo                        # configs/train/demo.yaml, shortened by the overrides below
overrides:
  - total_timesteps=300000
  - eval.every_steps=100000
  - checkpoint_every_steps=100000
  - torch_threads=1
trials: 12
objective: {metric: rmse_10_55_deg, scenario: randomised, seeds: 8, reduce: best}
sampler: {kind: tpe, startup_trials: 6}
pruner: {kind: median, startup_trials: 3, warmup_evaluations: 1}
heartbeat: {interval_s: 10, grace_s: 60, max_retry: 3}
space:
  hyperparameters.learning_rate: {range: [0.0001, 0.003], log: true}
  hyperparameters.n_epochs: {choices: [3, 5, 10]}
  hyperparameters.gamma: {range: [0.95, 0.995]}
  env.reward.effort_weight_per_deg: {range: [0.0, 0.005]}
  env.observation.time_since_heel_strike: {choices: [true, false]}
  seed: {grid: [0, 1, 2]}
