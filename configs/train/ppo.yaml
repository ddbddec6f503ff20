# PPO from scratch on the batched environment, randomised subjects: `ankle train`'s default
# configuration. The headline's method (a clone of the oracle, then a PPO fine-tune) is
# configs/train/headline.yaml (`make headline`).
project_config: ../paper.yaml   # relative to this file
overrides: []
training_scenario: randomised     # configs/scenarios/randomised.yaml: its ranges randomise the env
algorithm: ppo
total_timesteps: 40000000        # ~20 min on 2 cores
n_envs: 64
vectorization: batched            # or dummy: SB3's DummyVecEnv over single environments
seed: 0
normalize_observations: true
normalize_rewards: true
checkpoint_every_steps: 1000000
eval:
  scenario: randomised            # held-out stays unseen until the final comparison
  seeds: 8
  every_steps: 1000000
  baseline: feedforward:sensed
torch_threads: 2
hyperparameters:
  learning_rate: 0.0003
  n_steps: 256                    # x 64 envs = 16384 steps per update (~50 strides of each env)
  batch_size: 2048
  n_epochs: 5
  gamma: 0.98                     # horizon ~50 steps = half a stride
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
policy_kwargs:
  net_arch: [64, 64]
