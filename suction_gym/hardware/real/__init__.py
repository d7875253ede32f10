"""The block-tilt task on a real rig: :class:`~.env.BlockTiltRealEnv` with its safety checks and wrench pipeline.

Importing this package does not import the env (and its drivers); Gymnasium does
that on ``gymnasium.make("suction_gym/BlockTiltReal-v0")``.
"""
