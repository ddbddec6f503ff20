# `make demo`: the main job on a short budget (PPO from scratch, 2 M steps; its time on 2 cores
# is in README, beside the demo's figures). The policy is young at this budget; the headline's
# method is configs/train/headline.yaml (`make headline`).
project_config: ../paper.yaml   # relative to this file
training_scenario: randomised
algorithm: ppo
total_timesteps: 2000000
n_envs: 64
vectorization: batched
seed: 0
normalize_observations: true
normalize_rewards: true
checkpoint_every_steps: 500000
eval: {scenario: randomised, seeds: 8, every_steps: 500000, baseline: "feedforward:sensed"}
torch_threads: 2
hyperparameters:
  learning_rate: 0.0003
  n_steps: 256
  batch_size: 2048
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
policy_kwargs:
  net_arch: [64, 64]
