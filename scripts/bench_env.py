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
  Gymnasium's ``Pusher-v5`` (also 50 ms of simulated time per step), and for
  BlockTilt-v0 at other physics timesteps given by ``--timestep`` (set-points and
  seal checks kept at the preset's times, e.g. every 10 ms).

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


def _moving_raw(env: gym.Env, data: mujoco.MjData, action: np.ndarray) -> None:
    """The env's set-points of ``action`` written into ``data``'s mocap wrist, a ``mj_step`` per chunk."""
    scene, model = env.scene, env.model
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
    quat_step, quat = np.zeros(4), np.zeros(4)
    done = 0
    while done < n_move:
        chunk = min(every, n_move - done)
        fraction = (done + chunk) / n_move
        data.mocap_pos[mocap] = start_pos + fraction * delta_position
        mujoco.mju_axisAngle2Quat(quat_step, axis, fraction * angle)
        mujoco.mju_mulQuat(quat, quat_step, start_quat)
        data.mocap_quat[mocap] = quat
        mujoco.mj_step(model, data, nstep=chunk)
        done += chunk
    if env.frame_skip > done:
        mujoco.mj_step(model, data, nstep=env.frame_skip - done)


def _overhead(args: argparse.Namespace, actions: np.ndarray,
              timestep: float | None = None) -> tuple[float, float, float]:
    """(new env.step / raw still, python env.step / raw still, raw moving / raw still), resets untimed."""
    config = _config(args, timestep)
    new, old = (gym.make("suction_gym/BlockTilt-v0", task=config).unwrapped for _ in range(2))
    old.scene.stepping = "python"
    model, data = new.model, new.data
    raw_data = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(model, spec))
    clock = time.thread_time
    t_new = t_old = t_raw = t_moving = 0.0
    new.reset(seed=0)
    old.reset(seed=0)
    for action in actions:
        mujoco.mj_getState(model, data, state, spec)
        mujoco.mj_setState(model, raw_data, state, spec)
        start = clock()
        mujoco.mj_step(model, raw_data, nstep=new.frame_skip)
        t_raw += clock() - start
        mujoco.mj_setState(model, raw_data, state, spec)
        start = clock()
        _moving_raw(new, raw_data, np.clip(action, -1.0, 1.0))
        t_moving += clock() - start
        start = clock()
        _, _, terminated, truncated, _ = new.step(action)
        t_new += clock() - start
        start = clock()
        old.step(action)
        t_old += clock() - start
        if terminated or truncated:
            new.reset(seed=0)
            old.reset(seed=0)
    return t_new / t_raw, t_old / t_raw, t_moving / t_raw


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
    ratios: dict[float | None, list[tuple[float, float, float]]] = {dt: [] for dt in timesteps}
    rates: dict[str, list[float]] = {name: [] for name in envs}
    for repeat in range(args.repeats):  # interleaved: every figure sees the same machine load
        line = []
        for dt in timesteps:
            ratios[dt].append(_overhead(args, actions, dt))
            r_new, r_old, r_moving = ratios[dt][-1]
            line.append(f"{label[dt]}: env/raw still rollout {r_new:.3f}, python {r_old:.3f}, "
                        f"raw moving {r_moving:.3f}")
        for name, env in envs.items():
            rates[name].append(_throughput(env, pusher_actions if name.startswith("Pusher") else actions))
        print(f"repeat {repeat}: " + "; ".join(line) + "; " + ", ".join(f"{name} {rates[name][-1]:.0f}/s"
                                                                     for name in envs))

    def summary(values: list[float], fmt: str) -> str:
        return f"{np.median(values):{fmt}} [{min(values):{fmt}}, {max(values):{fmt}}]"

    for dt in timesteps:
        new, old, moving = (np.array(column) for column in zip(*ratios[dt], strict=True))
        print(f"\noverhead at {label[dt]}: env.step / (raw mj_step x frame_skip), median [range]"
              "    wrist still     same set-points")
        print(f"  stepping='rollout' (one MuJoCo call per period)  {summary(list(new), '.3f')}  "
              f"{summary(list(new / moving), '.3f')}   (goal <= 1.20)")
        print(f"  stepping='python'  (chunk by chunk, before)      {summary(list(old), '.3f')}  "
              f"{summary(list(old / moving), '.3f')}")
        print(f"  raw, wrist moving through the set-points         {summary(list(moving), '.3f')}")
        print(f"  env.step python / rollout                        {summary(list(old / new), '.3f')}")
    print("\nthroughput: env steps per CPU second, resets included, median [range]")
    reference = rates[next(iter(envs))]
    for name, values in rates.items():
        relative = np.median(np.array(values) / np.array(reference))
        print(f"  {name:28s} {summary(values, '.0f')}   x{relative:.2f} of the preset's")


if __name__ == "__main__":
    main()
