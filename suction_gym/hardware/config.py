"""Rig configs: frozen dataclasses that refuse unknown keys by name.

The ``twin`` preset ships in ``suction_gym/presets/real``; ``configs/real/irb120.yaml`` is
the template a user copies for a physical rig.

A :class:`RealRigConfig` says where the controller and the F/T box are and how to talk to
them, how the wrench is compensated, the safety limits, how an episode starts and
ends, and (for ``twin.yaml``) how the loopback digital twin behaves. Units are SI
except where a key's name says otherwise (``*_deg``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from suction_gym.config import ConfigError, find_preset, from_dict, is_yaml_path, load_yaml, merge, preset_names
from suction_gym.hardware.drivers.egm import EgmConfig
from suction_gym.hardware.drivers.netft import RDT_PORT, NetFTCalibration
from suction_gym.hardware.drivers.rws import RwsConfig
from suction_gym.hardware.real.safety import SafetyConfig
from suction_gym.hardware.real.wrench_pipeline import WrenchConfig

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable

#: Where the rig presets are shipped: ``suction_gym/presets/real/*.yaml`` (package data).
RIG_PRESETS = ("suction_gym", "presets/real")


@dataclasses.dataclass(frozen=True)
class NetFTConfig:
    """The Net F/T box: RDT and HTTP addresses, and the calibration if not read from the box."""

    host: str = "192.168.1.1"
    rdt_port: int = RDT_PORT
    local_host: str = "0.0.0.0"  # the interface to receive RDT on (the box answers to the requester's address)
    http_port: int = 80
    counts_per_force: float | None = None  # None: read /netftapi2.xml
    counts_per_torque: float | None = None
    force_unit: str = "N"
    torque_unit: str = "N-m"
    http_timeout: float = 1.0
    buffer_size: int = 256
    start_timeout: float = 1.0  # s to wait for the first record

    def calibration(self) -> NetFTCalibration | None:
        if self.counts_per_force is None and self.counts_per_torque is None:
            return None
        if self.counts_per_force is None or self.counts_per_torque is None:
            raise ConfigError("netft: give both counts_per_force and counts_per_torque, or neither")
        return NetFTCalibration(self.counts_per_force, self.counts_per_torque, self.force_unit, self.torque_unit)


@dataclasses.dataclass(frozen=True)
class EpisodeConfig:
    """How an episode starts and how the env shuts down.

    Reset: (if not at the start already) vacuum off, back off by ``approach_height``,
    have the scene reset (``reset_url`` POSTed, or the operator asked on stdin), move
    above the start pose, bias if commanded, vacuum on, descend, settle.
    """

    approach_height: float = 0.01  # m above the start pose
    approach_speed: float = 0.02  # m/s for reset motions
    settle_time: float = 0.2  # s still before the first observation
    bias_on_reset: bool = False  # bias the F/T above the block at every reset
    use_vacuum: bool = True  # switch the vacuum valve over RWS
    vacuum_on_close: str = "off"  # "off", "on" or "keep"
    motors_on: bool = True  # switch the motors on over RWS when connecting
    start_rapid: bool = True  # start the EGM RAPID program when connecting
    stop_rapid_on_close: bool = True
    egm_start_timeout: float = 5.0  # s for the EGM stream to come up
    reset_url: str | None = None  # POSTed to reset the scene between episodes (the twin's /twin/reset-scene)
    operator_prompt: bool = False  # ask the operator on stdin to reset the block
    motion_fraction: float = 0.8  # share of the control period the wrist moves in
    poll_interval: float = 0.002  # s between safety checks while a step runs
    sigint_handler: bool = True  # shut down cleanly on Ctrl-C

    def __post_init__(self) -> None:
        if self.vacuum_on_close not in ("off", "on", "keep"):
            raise ConfigError(f"episode.vacuum_on_close must be 'off', 'on' or 'keep', got {self.vacuum_on_close!r}")
        if not 0.0 < self.motion_fraction <= 1.0:
            raise ConfigError(f"episode.motion_fraction must lie in (0, 1], got {self.motion_fraction}")


@dataclasses.dataclass(frozen=True)
class TwinFaultConfig:
    """Faults the twin injects (all off by default); probabilities per datagram."""

    egm_loss: float = 0.0
    egm_reorder: float = 0.0
    egm_delay: float = 0.0  # s added to every EgmRobot
    egm_silence: bool = False  # no EgmRobot at all
    egm_garbage: float = 0.0  # EgmRobot replaced by random bytes
    egm_missing: str = ""  # a bad copy of each EgmRobot first, without these fields (e.g. "feedBack.cartesian.pos.z")
    egm_jump: tuple[float, ...] = (0.0, 0.0, 0.0)  # a bad copy first, its feedback position moved this far (m, EGM)
    egm_bad_then_genuine: bool = True  # each bad copy followed by the genuine EgmRobot (same seqno)
    egm_foreign: bool = False  # a stranger on this host sends each EgmRobot first, the wrist 3 cm higher
    rdt_loss: float = 0.0
    rdt_reorder: float = 0.0
    rdt_delay: float = 0.0
    rdt_silence: bool = False
    rdt_garbage: float = 0.0
    rdt_status: int = 0  # OR-ed into every record's status word
    rdt_status_once: int = 0  # OR-ed into the next record's status word only (once per change of the faults)
    rdt_foreign: bool = False  # a stranger on this host sends each record first, 50 N more along the sensor's z
    rws_auth_failure: bool = False  # every RWS call gets 401
    rws_delay: float = 0.0  # s before every RWS answer
    wrench_offset: tuple[float, ...] = (0.0,) * 6  # added to the true wrench (tool frame), e.g. to trip limits
    feedback_offset: tuple[float, ...] = (0.0, 0.0, 0.0)  # m added to the EGM feedback position (EGM frame)
    # calibration faults (suction_gym.calibration.real_rig): the one-shot ones clear themselves once applied
    seal_loss: bool = False  # one-shot: the seal lets go at the next cycle (a leak, a torn lip)
    cup_slip: tuple[float, ...] = (0.0, 0.0, 0.0)  # one-shot: the lip slides this far on its seat (m, pad frame)
    ft_drift: tuple[float, ...] = (0.0,) * 6  # an offset growing this fast from when it is set (N/s, N m/s, tool)


@dataclasses.dataclass(frozen=True)
class TwinConfig:
    """The loopback digital twin (``scripts/twin.py``); ports None take the rig's."""

    host: str = "127.0.0.1"
    egm_client_port: int | None = None  # where EgmRobot goes (None: the rig's egm.port)
    rdt_port: int | None = None
    http_port: int | None = None
    rws_port: int | None = None
    rdt_rate: float = 1000.0  # records per second
    egm_from_world: tuple[float, ...] | None = None  # sim world in the EGM frame (None: the rig's belief)
    sensor_in_tool: tuple[float, ...] | None = None  # None: the rig's wrench.sensor_in_tool
    sensor_offset: tuple[float, ...] = (0.0,) * 6  # the box's zero offset, sensor frame
    counts_per_force: float = 1_000_000.0
    counts_per_torque: float = 1_000.0
    force_unit: str = "N"
    torque_unit: str = "N-mm"
    robot_lag_cycles: int = 1  # cycles between an EgmSensor and the robot reaching it
    robot_max_speed: float = 0.25  # m/s
    robot_max_angular_speed: float = 2.0  # rad/s
    seal_engage_distance: float = 0.0005  # m: the vacuum seals when the lip is this close to its seat
    seal_signal: str | None = None  # a digital input that reads 1 while the cup is sealed (a vacuum switch)
    motors_on: bool = False
    rapid_running: bool = False
    vacuum_on: bool = True
    realtime_priority: int | None = 10  # SCHED_FIFO of the twin's controller thread
    seed: int = 0
    perturbation: dict[str, Any] = dataclasses.field(default_factory=dict)
    tls_cert: str | None = None  # RW7: certificate and key (None: a self-signed pair is made)
    tls_key: str | None = None
    faults: TwinFaultConfig = dataclasses.field(default_factory=TwinFaultConfig)


@dataclasses.dataclass(frozen=True)
class RealRigConfig:
    """A rig: task, drivers, wrench pipeline, safety, episode handling (and the twin's settings)."""

    name: str = "rig"
    task: str = "light"
    finger_offset: float | None = None
    tilt_direction: str = "cw"
    target_angle_deg: float = 60.0
    max_episode_steps: int | None = None
    dry_run: bool = False
    log_dir: str | None = None  # replay logs go to a time-stamped folder under it
    egm_from_task: tuple[float, ...] = (0.3, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0)  # task frame in the EGM frame
    egm: EgmConfig = dataclasses.field(default_factory=EgmConfig)
    netft: NetFTConfig = dataclasses.field(default_factory=NetFTConfig)
    rws: RwsConfig = dataclasses.field(default_factory=RwsConfig)
    wrench: WrenchConfig = dataclasses.field(default_factory=WrenchConfig)
    safety: SafetyConfig = dataclasses.field(default_factory=SafetyConfig)
    episode: EpisodeConfig = dataclasses.field(default_factory=EpisodeConfig)
    twin: TwinConfig = dataclasses.field(default_factory=TwinConfig)


def available_rigs() -> list[str]:
    """Names of the shipped rig presets."""
    return preset_names(*RIG_PRESETS)


def rig_path(config: str | Path) -> Path | Traversable:
    """A rig preset name (``twin``) or a YAML path to the file to read (a path or a packaged preset)."""
    return Path(config) if is_yaml_path(config) else find_preset(*RIG_PRESETS, str(config), "rig")


def load_rig_config(config: str | Path | RealRigConfig | Mapping[str, Any],
                    overrides: Mapping[str, Any] | None = None) -> RealRigConfig:
    """A rig config by name, path, mapping or as given, with nested ``overrides`` merged in."""
    if isinstance(config, RealRigConfig):
        if not overrides:
            return config
        data: dict[str, Any] = rig_to_dict(config)
        where = f"rig {config.name}"
    elif isinstance(config, Mapping):
        data, where = dict(config), "rig config"
    else:
        path = rig_path(config)
        data, where = load_yaml(path), str(path)
    if overrides:
        data = merge(data, overrides)
    try:
        return from_dict(RealRigConfig, data, where=where)
    except (TypeError, ValueError) as error:
        if isinstance(error, ConfigError):
            raise
        raise ConfigError(f"{where}: {error}") from error


def rig_to_dict(config: RealRigConfig) -> dict[str, Any]:
    """A rig config as plain YAML/JSON values (tuples as lists); :func:`load_rig_config` reads it back."""

    def plain(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, tuple):
            return list(value)
        return value

    return plain(dataclasses.asdict(config))
