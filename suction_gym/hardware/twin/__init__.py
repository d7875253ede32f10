"""A loopback digital twin of the rig: Net F/T box, EGM controller and RWS server on a MuJoCo scene.

Each fake device speaks the real protocol on 127.0.0.1, so the real env's drivers run
unchanged against it. One module per device (:mod:`.robot`, :mod:`.egm_controller`,
:mod:`.netft_box`, :mod:`.rws_server`), the faults they apply (:mod:`.faults`), the
HTTP plumbing (:mod:`.http`), and :class:`~.twin.Twin`, which puts them together.
"""

from __future__ import annotations

from suction_gym.hardware.twin.faults import TwinFaults
from suction_gym.hardware.twin.twin import Twin, free_udp_port, loopback_rig_config, start_twin_process

__all__ = ["Twin", "TwinFaults", "free_udp_port", "loopback_rig_config", "start_twin_process"]
