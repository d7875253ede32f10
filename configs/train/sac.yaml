# Pure SAC from scratch (Haarnoja et al. 2018) on the light block, trained over the
# perturbations the QP agent's model does not know (the RL study's distribution).
# Loaded into agents.rl.train.TrainConfig; unknown keys are refused by name.
algo: sac
policy: MlpPolicy
n_timesteps: 300000
n_envs: 1
seed: 0
normalize: {norm_obs: true, norm_reward: false}
policy_kwargs:
  net_arch: [256, 256]
hyperparams:
  learning_rate: 3.0e-4
  buffer_size: 300000
  batch_size: 256
  learning_starts: 2000
  gamma: 0.98              # 80-step episodes
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto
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
