# The multi-seed headline on N machines: what `make headline` trains (configs/train/headline.yaml:
# the clone of the oracle, then the PPO fine-tune), once per training seed, nothing sampled and
# nothing pruned, evaluated as that run is (every seed of `validation`, which chooses best/).
# Start one worker per machine on one PostgreSQL study (README, "Sweeps"); then compare the
# bundles the report lists, as `make headline` does. tests/test_sweep.py holds the trials to
# `make headline`'s runs.
description: the headline's training (clone + PPO fine-tune) over training seeds 0-4
train: headline
trials: 5
objective: {metric: rmse_10_55_deg, scenario: validation, seeds: 20, reduce: best}
pruner: {kind: none}
heartbeat: {interval_s: 30, grace_s: 180, max_retry: 3}
space:
  seed: {grid: [0, 1, 2, 3, 4]}
