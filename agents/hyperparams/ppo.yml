# PPO hyperparameters in rl-zoo3's format (one top-level key per env id).
# n_envs, n_timesteps, policy and normalize are read by agents/train_ppo.py; the rest goes to
# stable_baselines3.PPO. policy_kwargs is a Python expression string, as in rl-zoo3.
#
# Why these values (see agents/train_ppo.py for the task settings):
# * n_steps 512 x 4 envs = 2048 samples per update: ~1/2 of a training episode per env,
#   enough for GAE with gamma 0.99 (a 5 s horizon at 0.05 s per step) and dense progress reward.
# * log_std_init -1 (std 0.37 of the normalised action): exploration noise of std 1 would
#   saturate the thrusters and keep the safety filter intervening on every step.
# * normalize: VecNormalize on observations and rewards (its statistics are saved with the model).
AUVObstacle-v0:
  n_envs: 4
  n_timesteps: 100000
  policy: MlpPolicy
  normalize: true
  n_steps: 512
  batch_size: 256
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  ent_coef: 0.0
  clip_range: 0.2
  n_epochs: 10
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
