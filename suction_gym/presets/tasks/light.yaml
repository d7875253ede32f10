# The paper's light block: a 76.8 mm wooden cube of 0.108 kg (Sec. 7.4).
# The defaults of suction_gym.tasks.TaskConfig are this task: a preset holds only what differs
# from them (and its name, which the calibration cache and the agents key on).
name: light
