# The paper's open-loop baseline (Sec. 7.4; agents/baselines/open_loop.py): contact forces planned
# offline over the whole reference for the largest margins to the contacts' limits, the wrist motion
# derived through the QP agent's calibrated cup model (the qp preset's), executed blind. Loaded into
# agents.baselines.open_loop.OpenLoopConfig, whose defaults are the paper's baseline: a preset holds
# only what differs from them.
calibration:
  progress: false
