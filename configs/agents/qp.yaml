# The paper's QP agent (agents/qp): state estimation (Sec. 5) and robust control (Sec. 6).
# Loaded into agents.qp.config.QPAgentConfig; unknown keys are refused by name. SI units;
# cost weights in J per unit squared.
backend: daqp            # the compiled QPs' matrices solved by DAQP; or clarabel, cvxopt, osqp (cvxpy)
fallback: clarabel       # tried when the backend fails
crosscheck: false        # also solve each control QP with the fallback and record the gap
calibration:
  n_samples: 2000        # the simulated rig's run (Sec. 7.2), cached under ~/.cache/suction_gym
  seed: 0
  progress: true
model:
  method: llr            # agents.qp.cup_model.LocallyLinearCupModel
  options: {}
estimator:
  regularization: [1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4]   # Q_v of eq. 7 on (v_o, w_o)
  inverse: model         # displacement of the measured wrench: the cup model's inverse query
  iterations: 1
  max_angle_deg: 120.0
  slope: stiffness       # eq. 2's K for the energy Hessian and eq. 14 (agents/qp/local_model.py)
  linearise_at: predicted   # linearise the cup model at the last estimate with the current wrist pose
  estimate_contact_offset: true   # Sec. 3.3: the contact frame's location along the face normal
  max_contact_offset: 0.012
  offset_regularization: 10.0
controller:
  friction: 1.0          # the paper's controller value (eq. 9)
  relaxed_friction: null
  normal_force: 4.0      # eq. 10, per pivot-edge end, N
  late_normal_force: 1.5 # late in the tilt pressing costs friction: beyond the pivot it topples the block
  late_angle_deg: 40.0
  seal_margin: 0.2       # eq. 8: A W <= 0.8 b
  velocity_bound_fraction: 0.95   # eq. 12
  max_goal_step_deg: 1.0 # eq. 1: the tilt goal per step is clipped to this
  rotation_weight: 0.3   # eq. 15's Q_w
  rotation_gain: 0.0     # share of the wrist's rotation from its start undone per step
  rotation_follow: 0.7   # share of the block's rotation the wrist is expected to follow
  force_change_weight: [1.0e-4, 1.0e-3, 1.0]   # eq. 16: edge forces, cup force, cup torque
  velocity_weight: [10.0, 0.05]                # eq. 17's Q_vc: wrist linear, angular
  force_weight: [1.0e-6, 1.0e-6, 1.0e-4]       # eq. 17's Q_lambda: edge, cup force, cup torque
  fixed_torsion: true    # the cup is 5-D compliant (Sec. 7.1)
  linearise_at: shared   # reuse the estimator's linearisation (one cup-model query per step)
