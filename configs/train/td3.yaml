# TD3 on the batched environment.
project_config: ../paper.yaml   # relative to this file
training_scenario: randomised
algorithm: td3
total_timesteps: 500000
n_envs: 16
vectorization: batched
seed: 0
normalize_observations: true
normalize_rewards: false
checkpoint_every_steps: 50000
eval: {scenario: randomised, seeds: 8, every_steps: 50000, baseline: "feedforward:sensed"}
torch_threads: 2
hyperparameters:
  learning_rate: 0.001
  buffer_size: 500000
  learning_starts: 5000
  batch_size: 256
  gamma: 0.98
  train_freq: 1
  gradient_steps: 4
policy_kwargs:
  net_arch: [64, 64]
