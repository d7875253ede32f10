"""Real-hardware drivers and env: ABB EGM and RWS, ATI Net F/T, wrench pipeline, safety, digital twin.

Each driver speaks the device's own wire protocol (no ROS). :func:`register_real`
registers ``suction_gym/BlockTiltReal-v0`` with Gymnasium; importing this package
does not import the drivers, so ``suction_gym`` stays light.
"""

from __future__ import annotations

REAL_ENV_ID = "suction_gym/BlockTiltReal-v0"


def register_real() -> None:
    """Register ``suction_gym/BlockTiltReal-v0`` (idempotent)."""
    from gymnasium.envs.registration import register, registry

    if REAL_ENV_ID not in registry:
        register(id=REAL_ENV_ID, entry_point="suction_gym.hardware.real_env:BlockTiltRealEnv")


__all__ = ["REAL_ENV_ID", "register_real"]
