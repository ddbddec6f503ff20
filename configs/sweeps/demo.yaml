# The worked example in README: 12 trials of a short PPO run (131 k steps: 8 PPO updates),
# sampled hyperparameters, a reward weight and an observation term, three training seeds.
# env.action.mode ({choices: [absolute, residual]}) is a space key like any other.
description: demo sweep - PPO learning rate and discount, effort weight, sensed gait phase, 3 seeds
train: demo                        # configs/train/demo.yaml, shortened by the overrides below
overrides:
  - total_timesteps=131072
  - eval.every_steps=65536
  - checkpoint_every_steps=65536
  - torch_threads=1
trials: 12
objective: {metric: rmse_10_55_deg, scenario: randomised, seeds: 4, reduce: best}
sampler: {kind: tpe, startup_trials: 6}
pruner: {kind: median, startup_trials: 3, warmup_evaluations: 1}
heartbeat: {interval_s: 10, grace_s: 60, max_retry: 3}
space:
  hyperparameters.learning_rate: {range: [0.0001, 0.003], log: true}
  hyperparameters.gamma: {range: [0.95, 0.995]}
  env.reward.effort_weight_per_deg: {range: [0.0, 0.005]}
  env.observation.gait_phase: {choices: [false, true]}
  seed: {grid: [0, 1, 2]}
