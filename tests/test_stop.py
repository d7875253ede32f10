"""The cup's compression stop: the bellows go solid and the rigid mount bears on the object."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import suction_gym  # noqa: F401  (registers the environments)

ENV_ID = "suction_gym/BlockTilt-v0"


def test_pressing_past_the_stop_keeps_the_lip_below_the_mount_and_the_force_climbs() -> None:
    env = gym.make(ENV_ID, perturbation={"ft_noise_std": [0.0, 0.0]})
    env.reset(seed=0)
    u = env.unwrapped
    cup = u.config.cup
    stroke = cup.neutral_length - cup.solid_length
    forces, compressions = [], []
    for _ in range(8):  # 8 mm down, about 3.3 mm past the stop
        _, _, _, _, info = env.step(np.array([0.0, 0.0, -0.2, 0.0, 0.0, 0.0]))
        compressions.append(u.scene.cup_displacement()[2] + cup.neutral_length)
        forces.append(info["contact_wrench"][2])
    assert max(compressions) <= stroke + 3e-4, "the lip never passes the solid height"
    assert max(compressions) > stroke - 3e-4, "the stop was reached"
    # beyond the stop the push climbs far above the law's force at the stop
    at_stop = float(u.cup_law.contact_wrench(np.array([0, 0, -cup.solid_length, 0, 0, 0]))[2])
    assert forces[-1] > 2.0 * at_stop
    assert info["sealed"], "pushing never breaks the seal"
