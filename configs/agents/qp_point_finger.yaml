# The QP agent with a rigid point finger on the wrist (env effector="point_finger"; Sec. 7.4's
# comparison, docs/point_finger.md). Loaded into agents.qp.config.QPAgentConfig; every key not
# given here takes configs' defaults (the finger needs no cup model: no calibration is run).
effector: point_finger
calibration:
  progress: false
point_finger:
  friction: null           # the finger's cone (eq. 9): friction_scale x the task's finger friction
  friction_scale: 0.9
  min_normal_force: 0.0    # eq. 10 at the finger: push only
  stiffness: null          # eq. 14's tip stiffness: the task's
  contact_force: 0.2       # N: below it the finger is off the block and the estimate holds
  preload_tolerance: 0.05  # the tilt waits until the finger force is within 5 % of its plan (a flat block lifts
  preload_angle_deg: 0.5   # only once loaded); after 0.5 deg of tilt it waits only when 50 % off (contact lost)
  reload_tolerance: 0.5
controller:
  friction: 1.0            # the edge's cones (eq. 9), as for the cup
  normal_force: 4.0        # eq. 10, per pivot-edge end
  late_normal_force: 1.5
  late_angle_deg: 40.0
  rotation_weight: 0.3
  rotation_follow: 0.7
