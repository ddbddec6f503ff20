# Trials per hour (README figure, `ankle sweep bench`): a small budget (2 PPO updates of
# 64 x 256 steps), nothing pruned, so that every trial costs the same.
description: throughput benchmark - 32 k-step PPO trials, sampled learning rate
train: demo
overrides:
  - total_timesteps=32768
  - eval.every_steps=16384
  - checkpoint_every_steps=16384
  - torch_threads=1
trials: 4
objective: {metric: rmse_10_55_deg, scenario: randomised, seeds: 4}
pruner: {kind: none}
heartbeat: {interval_s: 10, grace_s: 60}
space:
  hyperparameters.learning_rate: {range: [0.0001, 0.003], log: true}
