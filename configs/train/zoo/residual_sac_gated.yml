# Gated residual SAC on the robust QP agent, in rl-baselines3-zoo's format:
#   python -m rl_zoo3.train --algo sac --env suction_gym/BlockTilt-v0 --gym-packages suction_gym \
#       --conf-file configs/train/zoo/residual_sac_gated.yml
# The same run as configs/train/residual_sac_gated.yaml (agents.rl.train): residual_sac.yml with the
# confidence gate (agents.rl.gate): where the gate is closed the agent is qp_robust bit for bit. The env
# is wrapped so that the action is clip(a_base + alpha a_res, -1, 1) with qp_robust's action in the observation, the actor's
# last layer starts at zero (ZeroInitSACPolicy: the untrained agent is exactly the base agent) and for
# burn_in_steps only the critic learns (CriticBurnIn). Needs pip install -e ".[zoo]".
suction_gym/BlockTilt-v0:
  n_timesteps: !!float 1e5
  policy: 'agents.rl.policies.ZeroInitSACPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  learning_rate: !!float 1e-4
  buffer_size: 100000
  batch_size: 256
  learning_starts: 1000
  gamma: 0.98
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto_0.01'
  policy_kwargs: "dict(net_arch=[256, 256], initial_log_std=-1.0)"
  env_wrapper:
    - agents.rl.residual.ResidualWrapper:
        base: qp_robust
        alpha: 0.03
        gate: {kind: degradation, open_on: [step, trust, soft_cone, hold], while_reference: true}
  callback:
    - agents.rl.policies.CriticBurnIn:
        burn_in_steps: 5000
        explore: true
  env_kwargs:
    task: light
    randomize:
      cup_stiffness_scale: [0.5, 1.5]
      table_z_offset: [-0.003, 0.003]
      mass_scale: [0.926, 11.11]
      friction: [0.2, 0.5]
      ft_bias: [[-0.3, -0.3, -0.3, -0.005, -0.005, -0.005], [0.3, 0.3, 0.3, 0.005, 0.005, 0.005]]
