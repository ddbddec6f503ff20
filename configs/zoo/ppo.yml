# rl-baselines3-zoo hyperparameters for the semi-active ankle (README, "rl-baselines3-zoo").
# The same PPO settings as configs/train/ppo.yaml, on the zoo's DummyVecEnv of single
# environments (the zoo does not use the batched environment, so it runs ~20x slower than
# `ankle train`). SemiActiveAnkleRandomised-v0 is the training distribution (paper.yaml under
# the randomised scenario set); SemiActiveAnkle-v0 is the fixed paper subject.
SemiActiveAnkleRandomised-v0: &ankle
  policy: MlpPolicy
  n_envs: 8
  n_timesteps: !!float 2e6
  normalize: true               # VecNormalize over observations and rewards, as ankle train
  learning_rate: !!float 3e-4
  n_steps: 2048                 # x 8 envs = 16384 steps per update, as ankle train's 256 x 64
  batch_size: 2048
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=[64, 64])"

SemiActiveAnkle-v0: *ankle
