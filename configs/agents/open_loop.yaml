# The paper's open-loop baseline (Sec. 7.4; agents/baselines/open_loop.py): contact forces planned
# offline over the whole reference for the largest margins to the contacts' limits, the wrist motion
# derived through the QP agent's calibrated cup model, executed blind. SI units.
qp_config: null          # the QP agent's config (configs/agents/qp.yaml): the same calibration and cup model
calibration:
  progress: false
edge_friction: 1.0       # eq. 9 at the pivot edge, as the QP agent's controller
normal_force: 4.0        # eq. 10 per edge end, N (hard), then late_normal_force after late_angle_deg
late_normal_force: 1.5
late_angle_deg: 40.0
max_push_force: 20.0     # N: the cup's push limit (the reward's crush threshold)
smoothness_weight: 1.0   # the forces' change between steps, per vacuum force squared (eq. 16's spirit)
force_weight: 0.1        # the forces' magnitude against the margin (eq. 17's Q_lambda: no crushing); margins ~4 N
torque_length: 0.01245   # m: torques count as forces at the lip's radius in the penalties
fixed_torsion: true      # the cup is 5-D compliant (Sec. 7.1)
wrench_quantile: 0.02    # the cup wrench within the calibration data's 2-98 % range per axis (the model's domain)
solver: CLARABEL
