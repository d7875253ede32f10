"""Environment speed beside raw physics and beside Gymnasium's Pusher-v5, measured in the same run.

Two tables, every figure measured interleaved with the others (the machine is shared):

* **overhead**: one ``env.step`` against the ``frame_skip`` raw ``mj_step`` calls it
  contains, from the same state, for the scene's one-call stepping
  (``stepping="rollout"``, the default) and for the chunk-by-chunk Python loop it
  replaced (``stepping="python"``). Two raw references: the wrist still
  (``mj_step(m, d, nstep=frame_skip)``, the figure the issue quotes) and the wrist
  moving through the same set-points (a ``mj_step`` per set-point chunk, no seal
  check, no observation): a moving wrist costs the solver more than a still one, and
  that share is physics, not overhead. The two envs run the same actions in lockstep
  (their trajectories are bitwise the same); resets are not timed. The goal: the
  environment adds at most 20 %. Measured at the preset's timestep and at each
  ``--timestep``.
* **throughput**: env steps per second, resets included, as
  ``gymnasium.utils.performance.benchmark_step`` counts them, for BlockTilt-v0 and for
  Gymnasium's ``Pusher-v5`` (also 50 ms of simulated time per step), for BlockTilt-v0
  at other physics timesteps given by ``--timestep`` (set-points and seal checks kept
  at the preset's times, e.g. every 10 ms), and for BlockTilt-v0 as it stepped when
  issue 16 was filed (``stepping="python"``, the chunk-by-chunk loop, at a 1 ms
  timestep): the default's env steps/s over that is item 6's figure (goal >= 2).

Times are the thread's CPU time (``time.thread_time``): waiting for a core shared with
other processes is not counted; cache and memory contention still is. Each repeat
prints its ratios; the summary gives the median and the range over repeats.

``--cup-law PATH ...`` adds the preset's task with other cup laws to the throughput
table (e.g. a refitted law beside the committed one, in the same run).

    python scripts/bench_env.py [--steps 400] [--repeats 5] [--timestep 0.001 ...] [--cup-law PATH ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import gymnasium as gym
import mujoco
import numpy as np

import suction_gym  # noqa: F401
from suction_gym.tasks import TaskConfig, load_task_config


def _config(args: argparse.Namespace, timestep: float | None = None) -> TaskConfig:
    config = load_task_config(args.task)
    changes = {}
    if args.interpolate_every:
        changes["interpolate_every"] = args.interpolate_every
    if args.seal_check_every:
        changes["seal_check_every"] = args.seal_check_every
    if timestep is not None:  # the same set-point and seal-check times (s) at another physics timestep
        control = config.control
        changes["timestep"] = timestep
        for key in ("interpolate_every", "seal_check_every"):
            seconds = changes.get(key, getattr(control, key)) * control.timestep
            changes[key] = max(1, round(seconds / timestep))
    return dataclasses.replace(config, control=dataclasses.replace(config.control, **changes))


def _setpoints(env: gym.Env, data: mujoco.MjData, action: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """The env's wrist set-points of ``action`` from ``data``'s mocap pose: (position, quaternion, physics steps)."""
    scene = env.scene
    control = scene.config.control
    world_from_task = np.asarray(env.task.world_from_task)
    twist = action * env.task.action_scale
    delta_position, delta_rotvec = world_from_task @ twist[:3], world_from_task @ twist[3:]
    angle = float(np.linalg.norm(delta_rotvec))
    axis = delta_rotvec / angle if angle > 0 else np.array([1.0, 0.0, 0.0])
    mocap = env.ids.wrist_mocap
    start_pos, start_quat = data.mocap_pos[mocap].copy(), data.mocap_quat[mocap].copy()
    every = scene.effector.interpolate_every
    n_move = max(1, int(round(control.motion_fraction * env.frame_skip)))
    quat_step = np.zeros(4)
    setpoints = []
    done = 0
    while done < n_move:
        chunk = min(every, n_move - done)
        fraction = (done + chunk) / n_move
        if control.motion_profile == "smoothstep":
            fraction = fraction * fraction * (3.0 - 2.0 * fraction)
        quat = np.zeros(4)
        mujoco.mju_axisAngle2Quat(quat_step, axis, fraction * angle)
        mujoco.mju_mulQuat(quat, quat_step, start_quat)
        setpoints.append((start_pos + fraction * delta_position, quat, chunk))
        done += chunk
    if env.frame_skip > done:
        setpoints.append((setpoints[-1][0], setpoints[-1][1], env.frame_skip - done))
    return setpoints


def _moving_raw(model: mujoco.MjModel, data: mujoco.MjData, mocap: int,
                setpoints: list[tuple[np.ndarray, np.ndarray, int]]) -> None:
    """Raw physics through precomputed set-points: the mocap wrist written, a ``mj_step`` per chunk."""
    mocap_pos, mocap_quat = data.mocap_pos[mocap], data.mocap_quat[mocap]
    for position, quat, steps in setpoints:
        mocap_pos[:] = position
        mocap_quat[:] = quat
        mujoco.mj_step(model, data, nstep=steps)


STEPPINGS = ("compiled", "rollout", "python")
ISSUE_START_TIMESTEP = 0.001  # s: the physics timestep when issue 16 was filed (its 654 env steps/s)


def _overhead(args: argparse.Namespace, actions: np.ndarray, timestep: float | None = None) -> dict[str, float]:
    """Each stepping's env.step and the raw moving wrist over the raw still wrist, resets untimed."""
    config = _config(args, timestep)
    envs = {stepping: gym.make("suction_gym/BlockTilt-v0", task=config).unwrapped for stepping in STEPPINGS}
    for stepping, env in envs.items():
        env.scene.stepping = stepping
        env.reset(seed=0)
    first = envs[STEPPINGS[0]]
    model, data = first.model, first.data
    raw_data = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(model, spec))
    clock = time.thread_time
    times = dict.fromkeys(("raw", "moving", *STEPPINGS), 0.0)
    for action in actions:
        mujoco.mj_getState(model, data, state, spec)
        mujoco.mj_setState(model, raw_data, state, spec)
        start = clock()
        mujoco.mj_step(model, raw_data, nstep=first.frame_skip)
        times["raw"] += clock() - start
        mujoco.mj_setState(model, raw_data, state, spec)
        setpoints = _setpoints(first, raw_data, np.clip(action, -1.0, 1.0))  # not timed: not physics
        start = clock()
        _moving_raw(model, raw_data, first.ids.wrist_mocap, setpoints)
        times["moving"] += clock() - start
        done = False
        for stepping, env in envs.items():  # in lockstep: the same trajectory, bit for bit
            start = clock()
            _, _, terminated, truncated, _ = env.step(action)
            times[stepping] += clock() - start
            done = terminated or truncated
        if done:
            for env in envs.values():
                env.reset(seed=0)
    ratios = {key: value / times["raw"] for key, value in times.items() if key != "raw"}
    ratios["raw_us"] = times["raw"] / len(actions) * 1e6  # raw mj_step x frame_skip, wrist still, us per env step
    return ratios


def _throughput(env: gym.Env, actions: np.ndarray) -> float:
    """Env steps per CPU second over ``actions``, resets included (as ``benchmark_step``)."""
    clock = time.thread_time
    start = clock()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return len(actions) / (clock() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=400, help="env steps per measurement")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--task", default="light")
    parser.add_argument("--interpolate-every", type=int, default=None,
                        help="physics steps between wrist set-points (default: the preset's)")
    parser.add_argument("--seal-check-every", type=int, default=None,
                        help="physics steps between seal checks (default: the preset's)")
    parser.add_argument("--timestep", type=float, nargs="*", default=[],
                        help="further physics timesteps (s) whose throughput to measure beside the preset's")
    parser.add_argument("--no-issue-start", action="store_true",
                        help="leave out BlockTilt-v0 as issue 16 measured it (Python loop, 1 ms)")
    parser.add_argument("--no-pusher", action="store_true", help="leave out Gymnasium's Pusher-v5")
    parser.add_argument("--cup-law", type=str, nargs="*", default=[], metavar="PATH",
                        help="further cup-law JSON files whose throughput to measure beside the committed law's")
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.05, 0.05, size=(args.steps, 6))
    preset = _config(args)
    envs = {f"BlockTilt-v0 dt {preset.control.timestep * 1e3:g} ms":
            gym.make("suction_gym/BlockTilt-v0", task=preset).unwrapped}
    for dt in args.timestep:
        config = _config(args, dt)
        envs[f"BlockTilt-v0 dt {dt * 1e3:g} ms"] = gym.make("suction_gym/BlockTilt-v0", task=config).unwrapped
    issue_start = "BlockTilt-v0 issue's start"  # the Python loop at 1 ms: the stepping the issue measured
    if not args.no_issue_start:
        envs[issue_start] = gym.make("suction_gym/BlockTilt-v0", task=_config(args, ISSUE_START_TIMESTEP)).unwrapped
        envs[issue_start].scene.stepping = "python"
    for path in args.cup_law:  # the same task with another cup law: its cost beside the committed one
        envs[f"BlockTilt-v0 law {path}"] = gym.make("suction_gym/BlockTilt-v0", task=preset, cup_law=path).unwrapped
    pusher_actions = None
    if not args.no_pusher:
        pusher = gym.make("Pusher-v5").unwrapped
        pusher.action_space.seed(0)
        pusher_actions = np.array([pusher.action_space.sample() for _ in range(args.steps * 4)])
        envs["Pusher-v5 (Gymnasium)"] = pusher
    for env in envs.values():
        env.reset(seed=0)

    u = next(iter(envs.values()))
    control = preset.control
    print(f"task {args.task}: frame_skip {u.frame_skip}, timestep {control.timestep * 1e3:g} ms, wrist set-point "
          f"every {u.scene.effector.interpolate_every}, seal check every {u.scene.check_every} steps; "
          f"{args.steps} steps x {args.repeats} repeats, thread CPU time")
    timesteps = [None, *args.timestep]
    label = {dt: f"dt {(preset.control.timestep if dt is None else dt) * 1e3:g} ms" for dt in timesteps}
    ratios: dict[float | None, list[dict[str, float]]] = {dt: [] for dt in timesteps}
    rates: dict[str, list[float]] = {name: [] for name in envs}
    for repeat in range(args.repeats):  # interleaved: every figure sees the same machine load
        line = []
        for dt in timesteps:
            ratios[dt].append(_overhead(args, actions, dt))
            line.append(f"{label[dt]}: env/raw still " + ", ".join(f"{key} {value:.3f}" for key, value
                                                                   in ratios[dt][-1].items() if key != "raw_us"))
        for name, env in envs.items():
            rates[name].append(_throughput(env, pusher_actions if name.startswith("Pusher") else actions))
        print(f"repeat {repeat}: " + "; ".join(line) + "; " + ", ".join(f"{name} {rates[name][-1]:.0f}/s"
                                                                     for name in envs))

    def summary(values: list[float], fmt: str) -> str:
        return f"{np.median(values):{fmt}} [{min(values):{fmt}}, {max(values):{fmt}}]"

    described = {"compiled": "one compiled call per period", "rollout": "one mujoco.rollout per period",
                 "python": "chunk by chunk in Python"}
    for dt in timesteps:
        column = {key: np.array([r[key] for r in ratios[dt]]) for key in ratios[dt][0]}
        moving = column["moving"]
        print(f"\noverhead at {label[dt]}: env.step / (raw mj_step x frame_skip), median [range]"
              "          wrist still             same set-points")
        for stepping in STEPPINGS:
            goal = "   (goal <= 1.20)" if stepping == STEPPINGS[0] else ""
            print(f"  stepping={stepping!r:10s} ({described[stepping]:30s})  {summary(list(column[stepping]), '.3f')}"
                  f"  {summary(list(column[stepping] / moving), '.3f')}{goal}")
        print(f"  raw, wrist moving through the set-points                {summary(list(moving), '.3f')}")
        if dt is not None:  # the physics alone bounds the throughput ratio: raw per env step at dt over the preset's
            raw = column["raw_us"] / np.array([r["raw_us"] for r in ratios[None]])
            print(f"  raw mj_step per env step, over the preset's timestep's  {summary(list(raw), '.3f')}")
        for stepping in STEPPINGS[1:]:
            relative = summary(list(column[stepping] / column["compiled"]), ".3f")
            print(f"  env.step {stepping} / compiled {'':30s}{relative}")
    print("\nthroughput: env steps per CPU second, resets included, median [range]")
    reference = rates[next(iter(envs))]
    for name, values in rates.items():
        relative = np.median(np.array(values) / np.array(reference))
        print(f"  {name:28s} {summary(values, '.0f')}   x{relative:.2f} of the preset's")
    if issue_start in rates:
        gain = summary(list(np.array(reference) / np.array(rates[issue_start])), ".2f")
        print(f"  the preset's env steps/s over the issue's start (python loop, 1 ms): {gain}   (goal >= 2)")


if __name__ == "__main__":
    main()
