# The QP agent keeping the wrist's orientation (Sec. 7.4's large deformation): a strong C_rot
# (eq. 15) towards the initial orientation, so that the cup, not the wrist, turns with the block
# and bends past 40 deg. Run it on the heavy block (scripts/evaluate.py --suite paper): past its
# balance angle the bent cup's restoring torque holds it. Loaded into agents.qp.config.QPAgentConfig;
# keys not given take the dataclass defaults.
calibration:
  rig:
    max_bend_deg: 60.0   # calibrate the large bends this scenario visits (the default rig stops near 19 deg)
    move_time: 0.3       # s per rig move: a fast large bend breaks the seal through the cup's damping
controller:
  friction: 1.0          # the paper's controller value (eq. 9)
  rotation_weight: 30.0  # eq. 15's Q_w: a hundred times the default...
  rotation_follow: 0.0   # ...the expected w_r follows none of the block's rotation...
  rotation_gain: 0.5     # ...and undoes half of the wrist's turn from its start per step
  seal_margin: 0.7       # eq. 8: A W <= 0.3 b. At 40 deg of bend and 20 N of push a 0.7 deg error of the
                         # estimated tilt moves the lip 1 mm, 20 N mm of torque: the margin covers it
  max_push_force: 20.0   # N: rather than pressing ever harder to hold a larger bend, the wrist turns
  planar_wrist: true     # the tilt is planar; the sparse out-of-plane data at large bends would steer sideways
