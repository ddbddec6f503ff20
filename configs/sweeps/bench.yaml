# Trials per hour (README figure): a small budget, nothing pruned, so every trial costs the same.
description: throughput benchmark - 60 k-step PPO trials, sampled learning rate
train: demo
overrides:
  - total_timesteps=60000
  - eval.every_steps=30000
  - checkpoint_every_steps=30000
  - torch_threads=1
trials: 8
objective: {metric: rmse_10_55_deg, scenario: randomised, seeds: 4}
pruner: {kind: none}
heartbeat: {interval_s: 10, grace_s: 60}
space:
  hyperparameters.learning_rate: {range: [0.0001, 0.003], log: true}
