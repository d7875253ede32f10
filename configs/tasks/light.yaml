# The paper's light block: a 76.8 mm wooden cube of 0.108 kg (Sec. 7.4).
# Every key not given here takes the default of suction_gym.tasks.TaskConfig.
name: light
block:
  size: [0.0768, 0.0768, 0.0768]   # m: along the tilt, along the pivot edge, height
  mass: 0.108                       # kg
  default_finger_offset: 0.02304    # m, from the centre towards the pivot edge
  rgba: [0.72, 0.53, 0.32, 1.0]
