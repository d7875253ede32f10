"""EGM reply latency on loopback: the EGM client against a bare UDP echo, in the same run.

The goal is the 250 Hz cycle: p99 of the time from an ``EgmRobot`` leaving the
controller to its ``EgmSensor`` answer arriving, at most 1 ms on loopback. Rows:

- ``udp echo``: a bare echo process answering the same datagrams (the floor: the OS
  and Python's socket calls);
- ``egm worker, idle``: the real env's EGM worker process holding still;
- ``egm worker, env + AGENT``: the digital twin in its own process, the real env and
  the agent running episodes in this one (the twin measures the latency);
- with ``--load``, the first two rows are repeated with this process busy (numpy).

Each probe is its own process, at the same scheduling priority as the thing measured
(SCHED_FIFO where the OS allows it). Example::

    python scripts/bench_egm.py --cycles 2500 --episodes 1 --agent scripted
"""

from __future__ import annotations

import argparse
import contextlib
import math
import multiprocessing as mp
import socket
import time
from typing import Any

import numpy as np

from suction_gym.hardware.drivers import egm_pb
from suction_gym.hardware.drivers.egm import (
    EGM_CYCLE,
    EgmClient,
    EgmConfig,
    encode_robot,
)
from suction_gym.hardware.drivers.netutil import enable_rx_timestamps, recv_timestamped, set_realtime
from suction_gym.hardware.geometry import Pose
from suction_gym.hardware.real.safety import SafetyConfig


def _probe(address: tuple[str, int], cycles: int, priority: int | None, out: Any) -> None:
    """Play the controller: an EgmRobot every 4 ms, time each answer."""
    set_realtime(priority)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(EGM_CYCLE)
    enable_rx_timestamps(sock)
    latencies, lost = [], 0
    start = time.monotonic()
    pose = Pose.from_values([0.35, -0.05, 0.23, 0.0, 0.7071, 0.7071, 0.0])
    for k in range(cycles):
        due = start + k * EGM_CYCLE
        time.sleep(max(0.0, due - time.monotonic()))
        data = encode_robot(k + 1, k * 4, pose.position, pose.quat, pose.position, pose.quat, 1, 3, 2)
        t0 = time.time()
        sock.sendto(data, address)
        tm = k * 4
        while True:  # the answer to this datagram (its header echoes tm), not a late one to an earlier
            try:
                answer, _, t_rx = recv_timestamped(sock)
            except TimeoutError:
                lost += 1
                break
            with contextlib.suppress(Exception):
                if egm_pb.EgmSensor.FromString(answer).header.tm == tm:
                    latencies.append(t_rx - t0)
                    break
    sock.close()
    out.send((latencies, lost))


def _echo(ready: Any, stop: Any, priority: int | None) -> None:
    set_realtime(priority)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    ready.send(sock.getsockname()[1])
    while not stop.is_set():
        try:
            data, address = sock.recvfrom(4096)
        except TimeoutError:
            continue
        sock.sendto(data, address)


def _measure(address: tuple[str, int], cycles: int, priority: int | None, load: bool) -> tuple[list[float], int]:
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe(duplex=False)
    process = ctx.Process(target=_probe, args=(address, cycles, priority, child), daemon=True)
    process.start()
    matrix = np.random.default_rng(0).random((24, 24))
    deadline = time.monotonic() + cycles * EGM_CYCLE * 3 + 30
    while not parent.poll(0.0 if load else 0.05):
        if load:  # keep this process busy with small numpy work, like an agent's QP step
            for _ in range(50):
                np.linalg.solve(matrix + 24 * np.eye(24), matrix[0])
        if time.monotonic() > deadline:
            process.kill()
            raise RuntimeError("the probe did not finish")
    result = parent.recv()
    process.join(5)
    return result


def _row(name: str, latencies: list[float] | np.ndarray, lost: int) -> str:
    lat = np.asarray(latencies) * 1e3
    if len(lat) == 0:
        return f"| {name} | 0 | {lost} | - | - | - |"
    p50, p99, worst = np.percentile(lat, 50), np.percentile(lat, 99), lat.max()
    return f"| {name} | {len(lat)} | {lost} | {p50:.3f} | {p99:.3f} | {worst:.3f} |"


def _env_row(args: argparse.Namespace) -> tuple[str, dict[str, Any]]:
    """The twin in its own process, the real env and an agent here."""
    import gymnasium as gym

    import suction_gym  # noqa: F401  (registers the env)
    from suction_gym.hardware.config import load_rig_config
    from suction_gym.hardware.twin import TwinProcess, free_udp_port

    port = free_udp_port()
    rig = load_rig_config(args.config, {"egm": {"port": port, "realtime_priority": args.priority},
                                        "netft": {"rdt_port": 0, "http_port": 0}, "rws": {"port": 0},
                                        "twin": {"realtime_priority": args.priority}})
    twin = TwinProcess(rig).start()
    env = None
    try:
        env = gym.make("suction_gym/BlockTiltReal-v0", config=rig, overrides=twin.rig_overrides())
        agent = _agent(args.agent)
        angles = []
        for episode in range(args.episodes):
            if hasattr(agent, "prepare"):
                agent.prepare(env)  # compile before the reset engages the rig (QPAgent.prepare)
            obs, _ = env.reset(seed=episode)
            agent.reset(env)
            done = False
            while not done:
                obs, _, terminated, truncated, step_info = env.step(agent.act(obs))
                done = terminated or truncated
            angles.append(twin.object_angle())
        stats = twin.stats()
        stats["final_angles_deg"] = [math.degrees(a) for a in angles]
        stats["fault"] = step_info["fault"]
        return args.agent, stats
    finally:
        if env is not None:
            env.close()
        twin.stop()


def _agent(name: str) -> Any:
    if name == "qp":
        from agents.qp.agent import QPAgent

        return QPAgent()
    from agents.scripted import ScriptedTiltAgent

    return ScriptedTiltAgent()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cycles", type=int, default=2500, help="EgmRobot datagrams per probe (4 ms apart)")
    parser.add_argument("--priority", type=int, default=10, help="SCHED_FIFO priority (0: normal scheduling)")
    parser.add_argument("--load", action="store_true", help="repeat the probes with this process busy")
    parser.add_argument("--episodes", type=int, default=1, help="episodes of the env row (0: skip it)")
    parser.add_argument("--agent", default="scripted", choices=["scripted", "qp"])
    parser.add_argument("--config", default="twin")
    args = parser.parse_args(argv)
    priority = args.priority or None

    ctx = mp.get_context("spawn")
    rows = ["| setup | answers | lost | p50 (ms) | p99 (ms) | max (ms) |", "|---|---|---|---|---|---|"]
    ready_parent, ready_child = ctx.Pipe(duplex=False)
    stop = ctx.Event()
    echo = ctx.Process(target=_echo, args=(ready_child, stop, priority), daemon=True)
    echo.start()
    echo_address = ("127.0.0.1", ready_parent.recv())
    client = EgmClient(EgmConfig(host="127.0.0.1", port=0, realtime_priority=priority), SafetyConfig(),
                       Pose.from_values([0.35, -0.05, 0.12, 0.7071067811865476, 0, 0, 0.7071067811865476]))
    client.start()
    try:
        for load in (False, True) if args.load else (False,):
            suffix = ", busy main process" if load else ""
            rows.append(_row(f"udp echo (baseline){suffix}", *_measure(echo_address, args.cycles, priority, load)))
            rows.append(_row(f"egm worker, idle{suffix}", *_measure(client.address, args.cycles, priority, load)))
    finally:
        client.stop()
        stop.set()
        echo.join(2)
    extra = ""
    if args.episodes > 0:
        agent, stats = _env_row(args)
        rows.append(f"| egm worker, env + {agent} agent ({args.episodes} episode(s)) | {stats['egm_replies']} | "
                    f"{stats['egm_sent'] - stats['egm_replies']} | {stats['latency_p50_ms']:.3f} | "
                    f"{stats['latency_p99_ms']:.3f} | {stats['latency_max_ms']:.3f} |")
        extra = (f"\nenv run: final angles {', '.join(f'{a:.1f}' for a in stats['final_angles_deg'])} deg, "
                 f"last fault {stats['fault']}, twin cycle overruns {stats['cycle_overruns']}")
    print(f"EGM reply latency on loopback, {args.cycles} cycles of {EGM_CYCLE * 1e3:.0f} ms per probe, "
          f"scheduling {client.scheduling}\n")
    print("\n".join(rows) + extra)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
