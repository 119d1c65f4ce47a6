# PPO hyperparameters in rl-zoo3's format (one top-level key per env id).
# n_envs, n_timesteps, policy and normalize are read by agents/ppo/trainer.py; the rest goes to
# stable_baselines3.PPO. policy_kwargs is a Python expression string, as in rl-zoo3 (parsed by
# agents.ppo.hyperparams.parse_policy_kwargs: dict(...), lists, numbers, strings, nn.<activation>;
# never eval'd). The task side of the recipe (action repeat, current observation, layouts,
# random starts, success-radius curriculum, distance penalty, pre-training, intervention
# penalty) is in agents/ppo/settings.py's TrainSettings defaults.
#
# Why these values (README, "PPO behind the filter", gives the ablation):
# * n_timesteps counts 0.05 s control steps (all envs together); with the action repeat of 5
#   PPO sees a fifth as many decisions. 1.6M: 1.2M without the filter (~3 min here), then
#   0.4M behind it (~3.5 min); the pre-training on solid obstacles needs the longer phase to
#   keep out of them alone, and the filtered phase's success is still rising after 0.2M
#   (docs/safe-rl.md). With the velocity action and the goal direction, 0.4M of
#   pre-training already reached B in 22 of 23 probe episodes; the thrust action needed
#   3.3M for the default scenario alone (docs/ppo/README.md).
# * n_steps 256 decisions x 4 envs = 1024 decisions (5120 control steps, ~3 training
#   episodes per env) per update: more updates per sample than 512, which the short budget
#   needs.
# * gamma 0.995 per 0.25 s decision: a 50 s horizon, about the time to B at the filter's
#   0.2 m/s; gamma 0.99 at 0.05 s decisions (a 5 s horizon) did not see B.
# * log_std_init -1 (std 0.37 of the normalised action): exploration noise of std 1 would
#   saturate the thrusters and keep the safety filter intervening on every step.
# * normalize: VecNormalize on observations and rewards (its statistics are saved with the
#   model and carried from pre-training into the filtered phase).
AUVObstacle-v0:
  n_envs: 4
  n_timesteps: 1600000
  policy: MlpPolicy
  normalize: true
  n_steps: 256
  batch_size: 256
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  ent_coef: 0.0
  clip_range: 0.2
  n_epochs: 10
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
