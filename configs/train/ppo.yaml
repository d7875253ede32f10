# Pure PPO from scratch (Schulman et al. 2017) on the light block, over the RL study's
# perturbation distribution. Loaded into agents.rl.train.TrainConfig.
algo: ppo
policy: MlpPolicy
n_timesteps: 1000000
n_envs: 2
vec_env: subproc
seed: 0
normalize: {norm_obs: true, norm_reward: true}
policy_kwargs:
  net_arch: {pi: [128, 128], vf: [128, 128]}
  activation_fn: tanh
  log_std_init: -1.0
hyperparams:
  learning_rate: lin_3.0e-4
  n_steps: 1024            # per env: 2048 steps (25.6 episodes) per update
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
env:
  id: suction_gym/BlockTilt-v0
  kwargs: {task: light}
  randomize:
    cup_stiffness_scale: [0.5, 1.5]
    table_z_offset: [-0.003, 0.003]
    mass_scale: [0.926, 11.11]
    friction: [0.5, 1.0]
    ft_bias: [[-0.3, -0.3, -0.3, -0.005, -0.005, -0.005], [0.3, 0.3, 0.3, 0.005, 0.005, 0.005]]
eval:
  freq: 20000
  n_episodes: 10
checkpoint_freq: 50000
