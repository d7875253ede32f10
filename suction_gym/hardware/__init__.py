"""The real rig and its loopback digital twin, in three rooms.

- :mod:`.drivers`: wire drivers (ABB EGM and RWS, ATI Net F/T) and their shared network
  helpers; they know nothing of the task;
- :mod:`.real`: ``suction_gym/BlockTiltReal-v0`` (:class:`~.real.env.BlockTiltRealEnv`),
  its safety checks and its wrench pipeline;
- :mod:`.twin`: the digital twin, one fake device per module (robot and scene, EGM
  controller, Net F/T box, RWS server, faults), speaking the real protocols on loopback.

Shared by all three: :mod:`.config` (the rig YAML, :class:`~.config.RealRigConfig`),
:mod:`.geometry` (poses and quaternions) and :mod:`.log` (replay logs). ``import
suction_gym`` registers the env; importing this package imports none of the drivers,
so ``suction_gym`` stays light.
"""

from __future__ import annotations

REAL_ENV_ID = "suction_gym/BlockTiltReal-v0"

__all__ = ["REAL_ENV_ID"]
