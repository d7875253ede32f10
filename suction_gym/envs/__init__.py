"""Environments of suction_gym, one versioned class per file."""

from suction_gym.envs.block_tilt_v0 import BlockTiltEnv

__all__ = ["BlockTiltEnv"]
