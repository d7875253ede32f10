"""Training on a mixture that includes the nominal task, so a residual does not unlearn where the base is good.

A residual agent trained only on a mis-modelled distribution may trade the base agent's
nominal behaviour for gains elsewhere (the RL study measured residual agents that fail
the nominal tilt the QP agent always succeeds at). Residual-RL practice keeps the
nominal task in the training distribution: :class:`NominalMixture` draws, per episode,
the nominal task with probability ``fraction`` and the randomised distribution
otherwise, from two environments it holds. The draw comes from its own generator,
seeded by ``reset(seed=...)``, so a run is as reproducible as with one env.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np


class NominalMixture(gym.Env):
    """Per episode the ``nominal`` env with probability ``fraction``, else the ``randomized`` one.

    Args:
        randomized: the env over the training distribution.
        nominal: the same env without the randomisation (the task the base agent knows).
        fraction: the share of nominal episodes, in [0, 1).

    ``unwrapped`` is the active env's (its task, its truth), ``info["nominal_episode"]``
    says which one runs. Both envs must have the same spaces.
    """

    metadata = {"render_modes": []}

    def __init__(self, randomized: gym.Env, nominal: gym.Env, fraction: float) -> None:
        if not 0.0 <= fraction < 1.0:
            raise ValueError(f"the nominal fraction must be in [0, 1), got {fraction}")
        if randomized.observation_space != nominal.observation_space or \
                randomized.action_space != nominal.action_space:
            raise ValueError("the randomised and the nominal env must have the same spaces")
        self.envs = (randomized, nominal)
        self.fraction = float(fraction)
        self.observation_space = randomized.observation_space
        self.action_space = randomized.action_space
        self._rng = np.random.default_rng()
        self._pending_seeds: dict[int, int] = {}
        self._active = randomized
        self.nominal_episode = False

    @property
    def unwrapped(self) -> gym.Env:  # type: ignore[override]
        return self._active.unwrapped

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            self._pending_seeds = {0: seed, 1: seed + 1}  # each env seeded on its first episode after this
        self.nominal_episode = bool(self._rng.random() < self.fraction)
        index = int(self.nominal_episode)
        self._active = self.envs[index]
        obs, info = self._active.reset(seed=self._pending_seeds.pop(index, None), options=options)
        info["nominal_episode"] = self.nominal_episode
        return obs, info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self._active.step(action)
        info["nominal_episode"] = self.nominal_episode
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        for env in self.envs:
            env.close()
