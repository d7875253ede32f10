# The QP agent with a rigid point finger on the wrist (env effector="point_finger"; Sec. 7.4's
# comparison, docs/point_finger.md). Loaded into agents.qp.config.QPAgentConfig; every key not
# given here takes the dataclass defaults (the finger needs no cup model: no calibration is run).
effector: point_finger
calibration:
  progress: false
controller:
  friction: 1.0            # the edge's cones (eq. 9), as for the cup
