# Trials per hour (README figure, `ankle sweep bench`): a small budget (8 PPO updates of
# 64 x 256 steps; at 2 updates a worker's start-up outweighs its training), nothing pruned,
# so that every trial costs about the same.
description: throughput benchmark - 131 k-step PPO trials, sampled learning rate
train: demo
overrides:
  - total_timesteps=131072
  - eval.every_steps=65536
  - checkpoint_every_steps=65536
  - torch_threads=1
trials: 4
objective: {metric: rmse_10_55_deg, scenario: randomised, seeds: 4}
pruner: {kind: none}
heartbeat: {interval_s: 10, grace_s: 60}
space:
  hyperparameters.learning_rate: {range: [0.0001, 0.003], log: true}
