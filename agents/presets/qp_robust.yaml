# The QP agent for a rig whose block-table friction is low or not known well (issue 12,
# docs/robust_qp.md): the paper's agent (the qp preset) with the named switches below moved off
# the paper's choice. Loaded into agents.qp.config.QPAgentConfig, whose defaults are the paper's
# agent: keys not given keep the paper's choice.
tare: free_space             # the F/T less its free-space reading at the start's tare (a rig operator's bias)
controller:
  friction: 0.4              # the friction the agent is told (eq. 9): the low end of wood, plastic or
                             # metal on a table
  friction_margin: 0.15      # the cones at 0.85 x 0.4: the cup model's errors move the realised forces
  normal_force: 1.5          # eq. 10 per edge end, N: pressing the pivot costs friction (the paper's 4 N)
  late_normal_force: 1.0     # (the paper's 1.5 N)
  threshold_relaxation: [0.5]   # infeasible: retry with eq. 10's threshold halved (not below min_normal_force)
  step_fractions: [0.5, 0.0] # still infeasible: half the tilt step, then hold the tilt
  preload_weight: 1.0        # still infeasible on the flat block: its QP unloads the far edge first (J per N)
  displacement_step: [0.0003, 0.01]   # m, rad: the cup's displacement moves at most this per step (eq. 14's
                             # local model holds near where it was taken: a foam pad, a softer or stiffer cup)
  preload_displacement_step: [0.001, 0.03]  # m, rad: looser on the flat block, which both bottom edges hold
  max_goal_step_deg: 2.0     # eq. 1's goal clipped at 2 deg per step (the paper's 1): catch up after the preload
  displacement_step_relaxation: [3.0, 10.0]  # all else infeasible: widen that bound, rather than hold for good
  cone_slack_weight: 1.0     # still infeasible: the plan that violates the told cones least (J per N of slack),
                             # rather than hold for good where the true friction carries more than the told
  cone_slack_angle_deg: 3.0  # ... once the block is tilted: on a flat block (the estimate drifts a degree while the
                             # cup pulls) they ask for the wrench change that breaks the seal (heavy, finger +5 mm)
  drop_unliftable_margin: true  # a block that cannot be lifted within 0.85 x 0.4 and 80 % of the seal with a push the
                             # cup's data reach (the heavy block, cup 5 mm off its centre: 86 N) but can at 0.4 (4 N):
                             # the cones at the told 0.4 itself for the episode, not held flat for good
estimator:
  start_height: table        # where the wrist stopped at the preload, against the believed top, says how high the
                             # block's top is: the table's share (the rest a pad) believed from the first observation
  pad_range: [0.0, 0.008]    # m: the pad the rig may have (the paper's 8 mm foam); the table within +-3 mm
  table_lean: 0.25           # a top a pad could explain: the table believed a quarter of the way to the highest
                             # allowed (a high table taken for a pad overshoots; the estimate ends short by itself)
  max_rate_deg: 3.0          # the estimate changes by at most 3 deg per step: the wrench read at a wrong estimate
                             # throws it further (a limit cycle 0 -> 76 deg, the block at rest at 9 deg)
  preload_stiffness: true    # the cup's bending stiffness from the flat block's steps (the measured torque change against
                             # the model's for the wrist's): eq. 14 with it; a cup stiffer than calibrated otherwise
                             # realises more than planned and a heavy block's plans break the seal at lift-off
  rest_angle_deg: 5.0        # ... learnt until the estimate first passes 5 deg
