# SAC from scratch on the light block over the RL study's distribution, in rl-baselines3-zoo's format:
#   python -m rl_zoo3.train --algo sac --env suction_gym/BlockTilt-v0 --gym-packages suction_gym \
#       --conf-file configs/train/zoo/sac.yml
# The same run as configs/train/sac.yaml (agents.rl.train); needs pip install -e ".[zoo]".
suction_gym/BlockTilt-v0:
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  learning_rate: !!float 3e-4
  buffer_size: 300000
  batch_size: 256
  learning_starts: 2000
  gamma: 0.98
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
  policy_kwargs: "dict(net_arch=[256, 256])"
  env_kwargs:
    task: light
    randomize:
      cup_stiffness_scale: [0.5, 1.5]
      table_z_offset: [-0.003, 0.003]
      mass_scale: [0.926, 11.11]
      friction: [0.5, 1.0]
      ft_bias: [[-0.3, -0.3, -0.3, -0.005, -0.005, -0.005], [0.3, 0.3, 0.3, 0.005, 0.005, 0.005]]
