# SAC hyperparameters in rl-zoo3's format (one top-level key per env id), read by
# agents/ppo/trainer.py when TrainSettings.algorithm is "sac" (auv-safe train --algorithm sac).
# n_envs, n_timesteps, policy and normalize are read by the trainer; the rest goes to
# stable_baselines3.SAC. policy_kwargs is a Python expression string, as in rl-zoo3 (parsed by
# agents.ppo.hyperparams.parse_policy_kwargs, never eval'd). The task side (action repeat,
# curriculum, pre-training without the filter, ...) is TrainSettings', as for PPO.
#
# Why these values:
# * n_timesteps counts 0.05 s control steps (all envs together), as for PPO: 1M at the action
#   repeat of 5 is 200k decisions. The replay buffer (300k) holds all of them, the
#   pre-training's included: set_env carries it into the filtered phase.
# * Speed on one CPU core is set by the gradient steps, not the env: a gradient step of
#   batch 256 on [64, 64] nets took 6.8 ms here (15 ms on [256, 256]; most of it is the
#   fixed cost of SB3's three optimiser steps, batch 64 still took 5.3 ms). train_freq 8
#   vector steps x 4 envs = 32 decisions, then 8 gradient steps: 0.25 per decision, 50k in
#   all, about 6 minutes, beside the env's 4-5 minutes for 1M steps.
# * gamma 0.995 per 0.25 s decision: PPO's 50 s horizon (about the time to B).
# * ent_coef auto from 0.1: the rewards are normalised (VecNormalize), so an entropy weight
#   of 1 (SB3's start) would outweigh them for the first ~15k gradient steps.
# * learning_starts 5000 decisions (2.5 % of the budget) of uniform random actions first.
AUVObstacle-v0:
  n_envs: 4
  n_timesteps: 1000000
  policy: MlpPolicy
  normalize: true
  learning_rate: 3.0e-4
  buffer_size: 300000
  learning_starts: 5000
  batch_size: 256
  tau: 0.005
  gamma: 0.995
  train_freq: 8
  gradient_steps: 8
  ent_coef: auto_0.1
  policy_kwargs: "dict(net_arch=[64, 64])"
