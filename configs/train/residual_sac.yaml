# Residual SAC (Silver et al. 2018) on top of the robust QP agent (qp_robust, docs/robust_qp.md):
# the executed action is clip(a_base + alpha * a_res, -1, 1); the actor's last layer starts at
# zero (the untrained agent is exactly the base agent); for burn_in_steps only the critic learns,
# on transitions of the base agent plus the untrained residual's zero-mean exploration
# (burn_in_explore; false executes the base agent alone: the critic then sees one action per
# state and, in a one-seed pilot, the first actor updates were unstable). Trained over the RL
# study's low_friction distribution (friction 0.2-0.5, below the 0.4 the robust agent is told),
# where the base slips; on the study's original one (friction 0.5-1.0) it succeeds in 99 %.
# residual_sac_gated.yaml adds the confidence gate (agents.rl.gate). Settings and their pilots:
# docs/rl_study.md. Loaded into agents.rl.train.TrainConfig; unknown keys are refused by name.
algo: sac
policy: ZeroInitMlpPolicy
n_timesteps: 100000
n_envs: 1
seed: 0
normalize: {norm_obs: true, norm_reward: false}
policy_kwargs:
  net_arch: [256, 256]
  initial_log_std: -1.0    # residual exploration std exp(-1) = 0.37 before tanh, times alpha
hyperparams:
  learning_rate: 1.0e-4     # 3e-4 let the first actor updates undo the QP agent (one-seed pilot)
  buffer_size: 100000
  batch_size: 256
  learning_starts: 1000
  gamma: 0.98
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto_0.01       # SB3's auto starts at 1.0, large against the ~1/step reward (one-seed pilot: worse)
residual:
  base: qp_robust          # or qp (the paper's agent), scripted
  alpha: 0.03              # correction up to 0.15 mm / 0.003 rad per step; 0.1 collapsed on qp_robust (docs/rl_study.md)
  burn_in_steps: 5000
  burn_in_explore: true
env:
  id: suction_gym/BlockTilt-v0
  kwargs: {task: light}
  randomize:
    cup_stiffness_scale: [0.5, 1.5]
    table_z_offset: [-0.003, 0.003]          # m
    mass_scale: [0.926, 11.11]               # 0.1-1.2 kg for the 0.108 kg light block
    friction: [0.2, 0.5]                     # the study's low_friction
    ft_bias: [[-0.3, -0.3, -0.3, -0.005, -0.005, -0.005], [0.3, 0.3, 0.3, 0.005, 0.005, 0.005]]  # N, N m
eval:
  freq: 5000
  n_episodes: 10
checkpoint_freq: 10000
