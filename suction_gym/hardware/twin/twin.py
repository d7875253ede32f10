"""The digital twin: the rig's devices on one MuJoCo scene, each speaking its real protocol on loopback.

:class:`Twin` puts together

- the robot and scene (:mod:`.robot`): the controller's state, the wrist following the
  set-point, physics in real time, the vacuum seal;
- the EGM controller (:mod:`.egm_controller`): ``EgmRobot`` every 4 ms, ``EgmSensor``
  answers taken as the set-point;
- the Net F/T box (:mod:`.netft_box`): the RDT stream and ``/netftapi2.xml``;
- the RWS server (:mod:`.rws_server`): RobotWare 6 or 7, controller state, RAPID, signals;
- the faults (:mod:`.faults`), changeable while it runs,

serves them on the rig config's addresses (or free ports, :func:`loopback_rig_config`),
and gives ground truth and control to tests and scripts: the methods here, and the
twin-only HTTP endpoints on the RWS port (``/twin/state``, ``/twin/stats``,
``/twin/faults``, ``/twin/motors``, ``/twin/reset-scene``, ``/twin/egm-client``).
"""

from __future__ import annotations

import socket
import tempfile
import threading
from pathlib import Path
from typing import Any

import numpy as np

from suction_gym.hardware.config import RealRigConfig, TwinConfig
from suction_gym.hardware.geometry import Pose, matrix_to_quat
from suction_gym.hardware.log import DatagramLog
from suction_gym.hardware.twin.egm_controller import EgmController
from suction_gym.hardware.twin.faults import TwinFaults
from suction_gym.hardware.twin.http import (
    HttpRequest,
    HttpResponse,
    make_server,
    self_signed_certificate,
    server_tls_context,
)
from suction_gym.hardware.twin.netft_box import NetFTBox
from suction_gym.hardware.twin.robot import TwinRobot
from suction_gym.hardware.twin.rws_server import RwsServer


class Twin:
    """The digital twin (see the module docstring).

    Args:
        rig: the rig config whose addresses the twin serves (``rig.twin`` configures it).
        log_dir: folder for the twin's own datagram logs (None: no logs).
    """

    def __init__(self, rig: RealRigConfig, log_dir: str | Path | None = None) -> None:
        self.rig = rig
        self.config: TwinConfig = rig.twin
        cfg = self.config
        host = cfg.host
        self.faults = TwinFaults(cfg.faults)
        self.robot = TwinRobot(rig)
        self.robot.faults = self.faults
        task = self.robot.task
        if cfg.egm_from_world is not None:
            egm_from_world = Pose.from_values(cfg.egm_from_world)
        else:  # the rig's belief is the truth: egm_from_world = egm_from_task * task_from_world
            world_from_task = Pose(np.zeros(3), matrix_to_quat(task.world_from_task))
            egm_from_world = Pose.from_values(rig.egm_from_task) * world_from_task.inverse()
        folder = Path(log_dir) if log_dir is not None else None
        self.egm_log = DatagramLog(folder / "twin_egm.bin" if folder else None)
        self.rdt_log = DatagramLog(folder / "twin_rdt.bin" if folder else None)
        client_port = cfg.egm_client_port if cfg.egm_client_port is not None else rig.egm.port
        self.egm = EgmController(self.robot, self.faults, egm_from_world, host, (host, int(client_port)),
                                 cfg.realtime_priority, self.egm_log, np.random.default_rng(cfg.seed + 1))
        sensor_in_tool = Pose.from_values(cfg.sensor_in_tool if cfg.sensor_in_tool is not None
                                          else rig.wrench.sensor_in_tool)
        self.box = NetFTBox(self.robot, self.faults, cfg, sensor_in_tool, host,
                            cfg.rdt_port if cfg.rdt_port is not None else rig.netft.rdt_port, self.rdt_log,
                            np.random.default_rng(cfg.seed))
        self.rws = RwsServer(self.robot, self.faults, rig.rws, self.answer_twin)
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        self.tls_cert: str | None = None
        tls = None
        if rig.rws.version == 7:
            cert, key = cfg.tls_cert, cfg.tls_key
            if cert is None or key is None:
                self._tmp = tempfile.TemporaryDirectory(prefix="suction_twin_")
                cert, key = self_signed_certificate(Path(self._tmp.name))
            tls, self.tls_cert = server_tls_context(cert, key), cert
        self._http = make_server(host, int(cfg.http_port if cfg.http_port is not None else rig.netft.http_port),
                                 self.box)
        self._rws_http = make_server(host, int(cfg.rws_port if cfg.rws_port is not None else
                                               (rig.rws.port or (80 if rig.rws.version == 6 else 443))),
                                     self.rws, tls)
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> Twin:
        """Start the controller, RDT and HTTP threads."""
        self._stop.clear()
        for name, target, args in (("twin-egm", self.egm.run, (self._stop,)), ("twin-rdt", self.box.run, (self._stop,)),
                                   ("twin-http", self._http.serve_forever, ()),
                                   ("twin-rws", self._rws_http.serve_forever, ())):
            thread = threading.Thread(target=target, args=args, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        return self

    def stop(self) -> None:
        """Stop every thread and close the sockets."""
        self._stop.set()
        self._http.shutdown()
        self._rws_http.shutdown()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._threads.clear()
        self._http.server_close()
        self._rws_http.server_close()
        self.egm.close()
        self.box.close()
        self.egm_log.close()
        self.rdt_log.close()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> Twin:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ addresses
    @property
    def rdt_port(self) -> int:
        return self.box.port

    @property
    def http_port(self) -> int:
        return int(self._http.server_address[1])

    @property
    def rws_port(self) -> int:
        return int(self._rws_http.server_address[1])

    @property
    def rws_version(self) -> int:
        return self.rws.version

    @property
    def rws_url(self) -> str:
        scheme = "https" if self.rws_version == 7 else "http"
        return f"{scheme}://{self.config.host}:{self.rws_port}"

    @property
    def egm_client(self) -> tuple[str, int]:
        """Where the EgmRobot datagrams go."""
        return self.egm.client

    def rig_overrides(self) -> dict[str, Any]:
        """Overrides that point a rig config at this twin's (possibly ephemeral) ports."""
        rws: dict[str, Any] = {"host": self.config.host, "port": self.rws_port}
        if self.rws_version == 7 and self.tls_cert:
            rws["ca_file"] = self.tls_cert
        return {"netft": {"host": self.config.host, "rdt_port": self.rdt_port, "http_port": self.http_port},
                "rws": rws,
                "episode": {"reset_url": f"{self.rws_url}/twin/reset-scene"}}

    # ------------------------------------------------------------------ ground truth and control
    def object_angle(self) -> float:
        return self.robot.object_angle()

    @property
    def sealed(self) -> bool:
        return self.robot.sealed

    @property
    def vacuum_on(self) -> bool:
        return self.robot.vacuum_on

    def robot_pose_task(self) -> tuple[np.ndarray, np.ndarray]:
        """The robot's wrist pose in the task frame (as the sim's observation has it)."""
        return self.robot.wrist_pose_task()

    def true_wrench(self) -> np.ndarray:
        """The sim's noise-free compensated reading (what the observation should approximate)."""
        return self.robot.true_wrench()

    def reset_faults(self) -> None:
        """All faults off."""
        self.faults.reset()

    def set_motors(self, on: bool) -> None:
        self.robot.set_motors(on)

    def reset_scene(self) -> None:
        """Put the block back flat on the table and the cup at rest, the wrist where it is."""
        self.robot.reset_scene()

    def state(self) -> dict[str, Any]:
        """Ground truth as plain values (``/twin/state``)."""
        robot = self.robot
        with robot.lock:
            p, q = robot.wrist_pose_task()
            return {"object_angle": robot.object_angle(), "sealed": robot.sealed, "vacuum": robot.vacuum_on,
                    "wrist_position": p.tolist(), "wrist_quat": q.tolist(), "ctrl_state": robot.ctrl_state,
                    "rapid_running": robot.rapid_running, "sim_time": robot.sim_time,
                    "true_wrench": robot.true_wrench().tolist()}

    def stats(self) -> dict[str, Any]:
        """Counters and the EGM reply latency percentiles (``/twin/stats``)."""
        egm, box = self.egm, self.box
        lat = np.array(egm.latencies) if egm.latencies else np.zeros(0)
        pct = {f"latency_p{q}_ms": float(np.percentile(lat, q) * 1e3) if len(lat) else float("nan") for q in (50, 99)}
        return {"egm_sent": egm.sent, "egm_replies": egm.replies, "egm_malformed": egm.malformed,
                "egm_late_replies": egm.late_replies, "rdt_sent": box.sent, "rdt_malformed": box.malformed,
                "rdt_commands": list(box.commands), "rws_calls": len(self.rws.calls),
                "cycle_overruns": egm.cycle_overruns,
                "latency_max_ms": float(lat.max() * 1e3) if len(lat) else float("nan"), **pct}

    def answer_twin(self, request: HttpRequest) -> HttpResponse:
        """The twin-only control endpoints (``/twin/...`` on the RWS port)."""
        method, path, form = request.method, request.path, request.form
        if path == "/twin/state" and method == "GET":
            return HttpResponse.json(200, self.state())
        if path == "/twin/stats" and method == "GET":
            return HttpResponse.json(200, self.stats())
        if path == "/twin/reset-scene" and method == "POST":
            self.reset_scene()
            return HttpResponse(204)
        if path == "/twin/faults" and method == "POST":
            try:
                self.faults.update(**form)
            except (KeyError, ValueError) as error:
                return HttpResponse.json(400, {"error": str(error)})
            return HttpResponse.json(200, self.faults.as_dict())
        if path == "/twin/motors" and method == "POST":
            self.set_motors(form.get("on", "1") in ("1", "true"))
            return HttpResponse(204)
        if path == "/twin/egm-client" and method == "POST":
            try:
                address = (form.get("host", self.config.host), int(form["port"]))
            except (KeyError, ValueError) as error:
                return HttpResponse.json(400, {"error": f"egm-client needs a numeric port: {error}"})
            self.egm.set_client(address)
            return HttpResponse(204)
        return HttpResponse.json(404, {"error": f"no twin endpoint {method} {path}"})


def loopback_rig_config(config: str | Path | RealRigConfig = "twin", overrides: dict[str, Any] | None = None,
                        ) -> RealRigConfig:
    """A rig config for a twin on loopback with free ports: tests and benchmarks run side by side.

    The EGM port is picked free now (the controller must know it before the client
    starts); the twin's RDT, HTTP and RWS ports are 0 (the twin's :meth:`Twin.rig_overrides`
    then tells the env where they are).
    """
    from suction_gym.config import merge
    from suction_gym.hardware.config import load_rig_config

    base = {"egm": {"host": "127.0.0.1", "port": free_udp_port()}, "netft": {"rdt_port": 0, "http_port": 0},
            "rws": {"port": 0}, "twin": {"rdt_port": 0, "http_port": 0, "rws_port": 0}}
    return load_rig_config(config, merge(base, overrides or {}))


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port free right now (bind to 0, read it, close)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])
