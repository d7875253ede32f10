"""Conventions both sides of the simulator may know: rotations, cup kinematics, seal limits, contact wrenches.

The environment (``suction_gym.sim``, ``suction_gym.envs``), the nominal task
(``suction_gym.tasks``), the hardware drivers and the agents all import from here;
this package imports none of them (only numpy), so the arrows of the tree point one
way: agents and simulator both depend on these conventions, not on each other.

* :mod:`~suction_gym.mechanics.rotations`: quaternions (w, x, y, z), rotation vectors,
  rotation matrices, SO(3) Jacobians.
* :mod:`~suction_gym.mechanics.cup_kinematics`: the cup's joint coordinates against
  its displacement ``X``.
* :mod:`~suction_gym.mechanics.seal`: the ring-of-contacts seal limits ``A W <= b``.
* :mod:`~suction_gym.mechanics.contact`: the paper's octagon directions (eq. 9) and
  the tool-frame F/T reading turned into the contact wrench.
"""
