# The multi-seed headline on N machines: the headline PPO run (configs/train/ppo.yaml) once per
# training seed, nothing sampled and nothing pruned. Start one worker per machine on one
# PostgreSQL study (README, "Sweeps"); then compare the bundles the report lists.
description: headline PPO over training seeds 0-4
train: ppo
trials: 5
objective: {metric: rmse_10_55_deg, scenario: randomised, seeds: 8, reduce: best}
pruner: {kind: none}
heartbeat: {interval_s: 30, grace_s: 180, max_retry: 3}
space:
  seed: {grid: [0, 1, 2, 3, 4]}
