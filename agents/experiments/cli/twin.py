"""The rig's digital twin on loopback: fake Net F/T box, EGM controller and RWS server on MuJoCo.

Serves the addresses of a rig config (the shipped ``twin`` preset) so that the real env
runs unchanged against it, in another shell or another program::

    python scripts/twin.py --config twin
    python scripts/twin.py --fault egm_loss=0.05 --fault rdt_status=0x20000 --duration 60

Faults can also be changed while it runs: ``POST /twin/faults`` on the RWS port with
``name=value`` pairs; ``GET /twin/state`` and ``/twin/stats`` give the ground truth and the
counters (EGM reply latency percentiles included). ``--demo AGENT`` runs the real env and
an agent (``scripted`` or ``qp``) against the twin in this process and prints the result.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import time
from collections.abc import Sequence
from typing import Any

from suction_gym.cli import UsageError, run
from suction_gym.hardware.config import load_rig_config
from suction_gym.hardware.twin import Twin


def _parse_faults(pairs: Sequence[str]) -> dict[str, Any]:
    """``name=value`` pairs into twin faults (the values as text: the twin parses each fault's type)."""
    faults: dict[str, Any] = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep or not name.strip():
            raise UsageError(f"--fault expects name=value, got {pair!r}")
        faults[name.strip()] = value.strip()
    return faults


def _demo(twin: Twin, agent_name: str, episodes: int) -> None:
    import gymnasium as gym

    import suction_gym  # noqa: F401  (registers the env)

    if agent_name == "qp":
        from agents.qp.agent import QPAgent

        agent: Any = QPAgent()
        estimator = lambda obs: agent.info.get("estimated_angle")  # noqa: E731
    else:
        from agents.scripted import ScriptedTiltAgent

        agent, estimator = ScriptedTiltAgent(), None
    env = gym.make("suction_gym/BlockTiltReal-v0", config=twin.rig, overrides=twin.rig_overrides(),
                   angle_estimator=estimator)
    try:
        for episode in range(episodes):
            if hasattr(agent, "prepare"):
                agent.prepare(env)  # compile before the reset engages the rig (QPAgent.prepare)
            obs, info = env.reset(seed=episode)
            agent.reset(env)
            done, steps, start = False, 0, time.monotonic()
            while not done:
                obs, _, terminated, truncated, info = env.step(agent.act(obs))
                done, steps = terminated or truncated, steps + 1
            print(f"episode {episode}: {steps} steps in {time.monotonic() - start:.1f} s, block at "
                  f"{math.degrees(twin.object_angle()):.1f} deg, fault {info['fault']}, "
                  f"estimate {math.degrees(info['object_angle']):.1f} deg")
    finally:
        env.close()


def main(argv: Sequence[str] | None = None) -> int:
    """Serve the twin (or run ``--demo``); raises on bad input (see :func:`cli`)."""
    parser = argparse.ArgumentParser(prog="twin", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="twin", help="rig preset name or a YAML path")
    parser.add_argument("--fault", action="append", default=[], metavar="NAME=VALUE",
                        help="a twin fault, e.g. egm_loss=0.05, rdt_silence=true (repeatable)")
    parser.add_argument("--duration", type=float, default=None, help="s to run (default: until Ctrl-C)")
    parser.add_argument("--log-dir", default=None, help="log the twin's datagrams here")
    parser.add_argument("--print-every", type=float, default=5.0, help="s between status lines (0: quiet)")
    parser.add_argument("--demo", choices=["scripted", "qp"], default=None,
                        help="run the real env and this agent against the twin, then exit")
    parser.add_argument("--episodes", type=int, default=1, help="episodes of --demo")
    args = parser.parse_args(argv)

    rig = load_rig_config(args.config)
    faults = _parse_faults(args.fault)
    twin = Twin(rig, args.log_dir)
    try:
        twin.faults.update(**faults)
    except (KeyError, ValueError) as error:  # an unknown fault or a value of the wrong type
        raise UsageError(f"--fault: {error.args[0] if error.args else error}") from error
    twin.start()
    print(f"twin of rig {rig.name!r}: EGM -> {twin.egm_client[0]}:{twin.egm_client[1]}, RDT udp:{twin.rdt_port}, "
          f"netftapi2.xml http:{twin.http_port}, RWS {twin.rws_url} (RobotWare {twin.rws_version})", flush=True)
    stopping = False

    def on_signal(signum: int, frame: Any) -> None:
        nonlocal stopping
        stopping = True

    try:
        if args.demo:
            _demo(twin, args.demo, args.episodes)
            print(json.dumps(twin.stats()))
            return 0
        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        start = last = time.monotonic()
        while not stopping and (args.duration is None or time.monotonic() - start < args.duration):
            time.sleep(0.1)
            if args.print_every and time.monotonic() - last >= args.print_every:
                last = time.monotonic()
                state, stats = twin.state(), twin.stats()
                print(f"t={last - start:6.1f} s angle={math.degrees(state['object_angle']):5.1f} deg "
                      f"sealed={state['sealed']} rapid={state['rapid_running']} egm {stats['egm_sent']}/"
                      f"{stats['egm_replies']} p99={stats['latency_p99_ms']:.3f} ms rdt {stats['rdt_sent']}",
                      flush=True)
    finally:
        twin.stop()
    return 0



def cli(argv: Sequence[str] | None = None) -> int:
    """The ``suction-gym-twin`` entry point: :func:`main`, a user error as one line and exit status 2."""
    return run(main, argv)
