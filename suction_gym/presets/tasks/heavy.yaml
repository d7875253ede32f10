# The paper's heavy metal block: 54.5 x 62 x 50 mm, 0.978 kg (Sec. 7.4). The cup cannot
# lift it off its centre of mass: the seal's bending limit breaks first.
# Every key not given here takes the default of suction_gym.tasks.TaskConfig.
name: heavy
block:
  size: [0.0545, 0.062, 0.050]      # m: along the tilt, along the pivot edge, height
  mass: 0.978                       # kg
  default_finger_offset: 0.01       # m, from the centre towards the pivot edge
  rgba: [0.55, 0.57, 0.6, 1.0]
