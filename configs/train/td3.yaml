# Pure TD3 (Fujimoto et al. 2018) from scratch on the light block, over the RL study's
# perturbations (as configs/train/sac.yaml, with TD3's deterministic actor and
# Gaussian exploration noise). Loaded into agents.rl.train.TrainConfig; unknown keys
# are refused by name.
algo: td3
policy: MlpPolicy
n_timesteps: 300000
n_envs: 1
seed: 0
normalize: {norm_obs: true, norm_reward: false}
policy_kwargs:
  net_arch: [256, 256]
action_noise: {type: normal, std: 0.1}   # of the [-1, 1] action range
hyperparams:
  learning_rate: 1.0e-3
  buffer_size: 300000
  batch_size: 256
  learning_starts: 2000
  gamma: 0.98              # 80-step episodes
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
env:
  id: suction_gym/BlockTilt-v0
  kwargs: {task: light}
  randomize:
    cup_stiffness_scale: [0.5, 1.5]
    table_z_offset: [-0.003, 0.003]          # m
    mass_scale: [0.926, 11.11]               # 0.1-1.2 kg for the 0.108 kg light block
    friction: [0.5, 1.0]
    ft_bias: [[-0.3, -0.3, -0.3, -0.005, -0.005, -0.005], [0.3, 0.3, 0.3, 0.005, 0.005, 0.005]]  # N, N m
eval:
  freq: 10000
  n_episodes: 10
checkpoint_freq: 20000
