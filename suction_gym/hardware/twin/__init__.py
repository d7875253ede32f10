"""A loopback digital twin of the rig: Net F/T box, EGM controller and RWS server on a MuJoCo scene.

Each fake device speaks the real protocol on 127.0.0.1, so the real env's drivers run
unchanged against it. One module per device (:mod:`.robot`, :mod:`.egm_controller`,
:mod:`.netft_box`, :mod:`.rws_server`), the faults they apply (:mod:`.faults`), the
HTTP plumbing (:mod:`.http`), :class:`~.twin.Twin`, which puts them together, and
:class:`~.process.TwinProcess`, the same twin in its own process (what tests and the CLIs use).
"""

from __future__ import annotations

from suction_gym.hardware.twin.faults import TwinFaults
from suction_gym.hardware.twin.process import TwinProcess
from suction_gym.hardware.twin.twin import Twin, free_udp_port, loopback_rig_config

__all__ = ["Twin", "TwinFaults", "TwinProcess", "free_udp_port", "loopback_rig_config"]
