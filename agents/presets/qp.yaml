# The paper's QP agent (agents/qp): state estimation (Sec. 5) and robust control (Sec. 6).
# Loaded into agents.qp.config.QPAgentConfig, whose defaults are the paper's agent: a preset
# holds only what differs from them; unknown keys are refused by name. SI units.
controller:
  friction: 1.0          # the paper's controller value (eq. 9); the dataclass's null takes the task's
