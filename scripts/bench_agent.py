"""Time the QP agent's act(): the floors (its two QP solves), the numpy path and the compiled steps.

In one process, on one task and agent preset, four agents side by side:

* the **numpy path** (``kernels: numpy``, the implementation before the compiled step, kept as
  the reference);
* the compiled step on the **full** QPs (``kernels: compiled``, :mod:`agents.qp.fused_step`, with DAQP on
  cvxpy's full problems: ``FusedCupStep.condense(False)``);
* the **condensed** compiled step: the same kernels, the two QPs condensed (:mod:`agents.qp.condensed`:
  the estimation QP solved exactly, the control QP by DAQP on 7 or 9 variables), a dozen calls per step
  (``FusedCupStep.whole(False)``);
* the **whole** step (the default, :mod:`agents.qp.whole_step`): the same functions on the same numbers in
  one kernel call from the observation to the action, DAQP called inside it, when the first control problem
  is feasible (the retries as the condensed step takes them).

1. **live**: closed-loop episodes, alternating the agents; act() is timed inside the rollout,
   between physics steps, as a rollout sees it;
2. **replayed**: the first episode's observations replayed through the agents, interleaved
   (warm caches);
3. the **floor**: the full problems' two DAQP solves alone (estimation + control, ``daqp.solve`` on
   the full problems with the parameters act() just used), re-solved right after each act(); and the
   **condensed floor**: the condensed step's two solves alone, on the problems it just solved (the
   condensed and the whole step's).

Times are the calling thread's CPU time (``time.thread_time_ns``): the machine is shared, and
ratios taken in the same run hold better than times. It prints the medians, their ratios
(whole / condensed, each / its floor), the largest difference between the paths' planned velocities,
how many of the condensed step's replayed actions are the full QPs' bit for bit and of the whole step's
the condensed step's, and the load average.
Then, as before, the replay through every QP backend
(DAQP on the compiled problems, Clarabel and CVXOPT through ``prob.solve``; wall times of
``info``). Examples::

    nice -n 15 python scripts/bench_agent.py
    nice -n 15 python scripts/bench_agent.py --preset qp_robust --task heavy --episodes 3 --repeats 5
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time
from pathlib import Path

import daqp
import gymnasium as gym
import numpy as np

import suction_gym  # noqa: F401  (registers the environments)
from agents.qp import condensed, cup_kernels, step_kernels, whole_step
from agents.qp.agent import QPAgent

BACKENDS = ("daqp", "clarabel", "cvxopt")
#: the numpy path (the reference), the compiled step on the full QPs, on the condensed QPs, the whole step
PATHS = ("numpy", "full", "condensed", "whole")
QUIET = {"progress": False}


def floor_ns(agent: QPAgent) -> int:
    """CPU time of the step's two DAQP solves alone, on today's (full) problems with the parameters act() left."""
    total = 0
    for qp in (agent.estimator.qp, agent.controller.qp):
        if qp.kernels:
            qp.matrices()  # the condensed step does not build the full problem's data: build it, untimed
        problem = qp.daqp_problem()
        begin = time.thread_time_ns()
        daqp.solve(*problem)
        total += time.thread_time_ns() - begin
    return total


def new_floor_ns(agent: QPAgent) -> int:
    """CPU time of the condensed step's two solves alone (agents/qp/condensed.py), on the problems act() solved."""
    fused = agent.effector_qp.fused
    estimation, control = (None, None) if fused is None else fused.condensed_problems()
    if estimation is None or control is None:
        return -1
    begin = time.thread_time_ns()
    condensed.estimation_solve(*estimation)
    daqp.solve(*control)
    return time.thread_time_ns() - begin


def timed_act(agent: QPAgent, obs: np.ndarray, out: dict[str, list]) -> np.ndarray:
    begin = time.thread_time_ns()
    action = agent.act(obs)
    out["act"].append(time.thread_time_ns() - begin)
    out["floor"].append(floor_ns(agent))
    out["new_floor"].append(new_floor_ns(agent))
    v = agent.info["planned_velocity"]
    out["velocity"].append(np.full(12, np.nan) if v is None else v)
    out["action"].append(action)
    return action


def live_and_replayed(preset: str, task: str, seed: int, episodes: int, repeats: int) -> dict:
    """act() and floor CPU times (ns) per path, live and replayed; the episode's observations and outcome."""
    env = gym.make("suction_gym/BlockTilt-v0", task=task)
    agents = {path: QPAgent(preset, calibration=QUIET, kernels="numpy" if path == "numpy" else "compiled")
              for path in PATHS}
    obs, _ = env.reset(seed=seed)
    agents["full"].reset(env)
    agents["full"].effector_qp.fused.condense(False)  # the compiled step on cvxpy's full problems
    agents["full"].effector_qp.fused.whole(False)
    agents["condensed"].reset(env)
    agents["condensed"].effector_qp.fused.whole(False)  # the condensed step in its dozen calls
    live = {path: {"act": [], "floor": [], "new_floor": [], "velocity": [], "action": []} for path in PATHS}
    observations: list[np.ndarray] = []
    final = float("nan")
    for episode in range(episodes):
        for path, agent in agents.items():
            obs, _ = env.reset(seed=seed)
            agent.reset(env)
            terminated = truncated = False
            info: dict = {}
            while not (terminated or truncated):
                if episode == 0 and path == PATHS[0]:
                    observations.append(obs)
                obs, _, terminated, truncated, info = env.step(timed_act(agent, obs, live[path]))
            final = float(np.rad2deg(info["object_angle"]))
    replayed = {path: {"act": [], "floor": [], "new_floor": [], "velocity": [], "action": []} for path in PATHS}
    for _ in range(repeats):
        for path, agent in agents.items():
            env.reset(seed=seed)
            agent.reset(env)
            for obs in observations:
                timed_act(agent, obs, replayed[path])
    env.close()
    return {"live": live, "replayed": replayed, "observations": observations, "final_angle_deg": final}


def summary(runs: dict[str, dict[str, list]]) -> dict[str, float]:
    """Medians (µs) and ratios of one mode (live or replayed)."""
    us = {path: float(np.median(runs[path]["act"]) / 1e3) for path in PATHS}
    floor = float(np.median(sum((runs[path]["floor"] for path in PATHS), [])) / 1e3)
    new_floor = float(np.median(runs["condensed"]["new_floor"] + runs["whole"]["new_floor"]) / 1e3)
    gap = {path: float(np.nanmax(np.abs(np.array(runs[path]["velocity"]) - np.array(runs["numpy"]["velocity"]))))
           for path in ("full", "condensed", "whole")}
    full, new = np.array(runs["full"]["action"]), np.array(runs["condensed"]["action"])
    same = int(np.sum(np.all(full == new, axis=1))) if full.shape == new.shape else -1
    whole = np.array(runs["whole"]["action"])
    whole_same = int(np.sum(np.all(whole == new, axis=1))) if whole.shape == new.shape else -1
    return {"floor_us": floor, "new_floor_us": new_floor, "numpy_us": us["numpy"], "full_us": us["full"],
            "condensed_us": us["condensed"], "whole_us": us["whole"], "full_over_numpy": us["full"] / us["numpy"],
            "condensed_over_numpy": us["condensed"] / us["numpy"], "condensed_over_full": us["condensed"] / us["full"],
            "whole_over_condensed": us["whole"] / us["condensed"], "whole_over_numpy": us["whole"] / us["numpy"],
            "full_over_floor": us["full"] / floor, "condensed_over_floor": us["condensed"] / floor,
            "condensed_over_new_floor": us["condensed"] / new_floor, "whole_over_new_floor": us["whole"] / new_floor,
            "steps": len(runs["numpy"]["act"]),
            "largest_velocity_gap_full": gap["full"], "largest_velocity_gap_condensed": gap["condensed"],
            "largest_velocity_gap_whole": gap["whole"],
            "actions_as_today": same, "largest_action_change": float(np.max(np.abs(full - new), initial=0.0))
            if same >= 0 else float("nan"), "whole_actions_as_condensed": whole_same}


def _page_faults() -> int:
    """Minor page faults of the calling thread so far (Linux), else of the process."""
    return resource.getrusage(getattr(resource, "RUSAGE_THREAD", resource.RUSAGE_SELF)).ru_minflt


def _piece_loops() -> dict[str, object]:
    """Compiled loops that run one piece of the whole step over recorded per-step inputs (no dispatch per call)."""
    from numba import njit

    @njit(nogil=True)
    def stiffness(xs, inv_scale, k1, edge, points, points_t, index, nodes, boxes, counts, field, q, weights, idx,
                  out, repeats):
        for _ in range(repeats):
            for i in range(xs.shape[0]):
                cup_kernels.stiffness_query(xs[i], inv_scale, k1, edge, points, points_t, index, nodes, boxes,
                                            counts, field, q, weights, idx, out)

    @njit(nogil=True)
    def displacement(ws_, inv_scale, k1, edge, points, points_t, index, nodes, boxes, moment_rows, reg, q, weights,
                     idx, moments, beta, prediction, repeats):
        for _ in range(repeats):
            for i in range(ws_.shape[0]):
                cup_kernels.affine_query(ws_[i], inv_scale, k1, edge, points, points_t, index, nodes, boxes,
                                         moment_rows, reg, q, weights, idx, moments, beta, prediction)

    @njit(nogil=True)
    def search(qs, points, points_t, index, nodes, boxes, k1, repeats):
        for _ in range(repeats):
            for i in range(qs.shape[0]):
                cup_kernels.search(points, points_t, index, nodes, boxes, qs[i], k1)

    @njit(nogil=True)
    def linearise(slopes, xs, L, G, H, repeats):
        for _ in range(repeats):
            for i in range(xs.shape[0]):
                step_kernels.linearise(slopes[i], xs[i], whole_step.LENGTH, whole_step.EIG_FLOOR, L, G, H)

    @njit(nogil=True)
    def eigh(slopes, repeats):
        for _ in range(repeats):
            for i in range(slopes.shape[0]):
                np.linalg.eigh(slopes[i] + slopes[i].T)

    @njit(nogil=True)
    def condense(vecs, at, const, work, rows, repeats):
        for _ in range(repeats):
            for i in range(vecs.shape[0]):
                condensed.control_condense(vecs[i], at, const, work, rows)

    @njit(nogil=True)
    def daqp_solves(vecs, at, const, work, rows, floats, ints, repeats):
        for _ in range(repeats):
            for i in range(vecs.shape[0]):
                condensed.control_condense(vecs[i], at, const, work, rows)
                whole_step.solve_daqp(floats, ints)

    return {"stiffness": stiffness, "displacement": displacement, "search": search, "linearise": linearise,
            "eigh": eigh, "condense": condense, "daqp": daqp_solves}


def _streamed_data(b: whole_step.WholeStepBuffers, agent: QPAgent) -> list[np.ndarray]:
    """What the whole step reads in full or writes: the float buffer's head (state, scratch, results), both
    searches' points (transposed: the scan streams them) and trees' boxes, the integer buffer, the QPs' parameter
    and work vectors, DAQP's data (not the 61 rows of the stiffness field and moments each query gathers)."""
    f, i = b.floats, b.ints
    arrays = [f[:whole_step.F_HEAD], i, b.work, agent.estimator.qp.parameter_vector,
              agent.controller.qp.parameter_vector, *b.daqp_data]
    for base in (whole_step.I_FORWARD, whole_step.I_INVERSE):
        n, nt, nn = i[base + whole_step.SIDE_N], i[base + whole_step.SIDE_NT], i[base + whole_step.SIDE_NN]
        at = i[base + whole_step.SIDE_POINTS_T]
        arrays.append(f[at:at + 6 * nt])
        at = i[base + whole_step.SIDE_BOXES]
        arrays.append(f[at:at + 12 * nn])
        at = i[base + whole_step.SIDE_POINTS]
        arrays.append(f[at:at + 6 * n])
    return arrays


def breakdown(preset: str, task: str, seed: int, repeats: int) -> dict[str, float]:
    """Where the whole step's act() goes (µs, medians): live and replayed, the kernel call's wall time and the Python
    around it, minor page faults per act(), act() after 2 or 8 MB of data written (then, once, the step's streamed
    data read back: :func:`_streamed_data`) or a second env's physics step between calls, and the kernel's pieces
    in compiled loops over the episode's recorded inputs."""
    env = gym.make("suction_gym/BlockTilt-v0", task=task)
    agent = QPAgent(preset, calibration=QUIET)
    runs: dict[str, dict[str, list[float]]] = {}

    def record(mode: str, obs: np.ndarray) -> np.ndarray:
        row = runs.setdefault(mode, {"act": [], "kernel": [], "faults": []})
        faults = _page_faults()
        begin = time.thread_time_ns()
        action = agent.act(obs)
        row["act"].append((time.thread_time_ns() - begin) / 1e3)
        row["faults"].append(_page_faults() - faults)
        whole = agent.info["estimator_backend"] == "condensed" and agent.info["controller_backend"] == "daqp"
        row["kernel"].append(agent.info["estimate_time"] * 1e6 if whole else np.nan)
        return action

    observations: list[np.ndarray] = []
    inputs: dict[str, list[np.ndarray]] = {"x": [], "w": [], "slope": [], "ctl": [], "q0": [], "q1": []}
    for episode in range(max(repeats, 1)):
        obs, _ = env.reset(seed=seed)
        agent.reset(env)
        done = False
        while not done:
            if episode == 0:
                observations.append(obs)
            obs, _, terminated, truncated, _ = env.step(record("live", obs))
            done = terminated or truncated
    other = gym.make("suction_gym/BlockTilt-v0", task=task)
    other.reset(seed=seed + 1)
    data = np.ones(1 << 20)  # 8 MB
    fused = agent.effector_qp.fused
    modes = ("replayed", "replayed, 2 MB written between", "replayed, 8 MB written between",
             "replayed, 8 MB written, then the step's data read", "replayed, another env's step between")
    for mode in modes:
        for _ in range(repeats):
            env.reset(seed=seed)
            agent.reset(env)
            for obs in observations:
                if "2 MB written" in mode:
                    data[:1 << 18] += 1.0
                elif "8 MB written" in mode:
                    data += 1.0
                elif mode.endswith("step between"):
                    other.step(np.zeros(6, dtype=np.float32))
                if mode.endswith("data read") and fused is not None and fused.whole_buffers is not None:
                    for array in _streamed_data(fused.whole_buffers, agent):
                        array.sum()
                record(mode, obs)
                b = fused.whole_buffers if fused is not None else None
                if mode == "replayed" and b is not None and agent.info["estimator_backend"] == "condensed":
                    f = b.floats
                    inputs["x"].append(f[whole_step.F_XLIN:whole_step.F_XLIN + 6].copy())
                    w_at = whole_step.F_STEP + condensed.STEP_W
                    inputs["w"].append(f[w_at:w_at + 6].copy())
                    inputs["slope"].append(f[whole_step.F_SLOPE:whole_step.F_SLOPE + 36].reshape(6, 6).copy())
                    inputs["ctl"].append(agent.controller.qp.parameter_vector.copy())
                    for side, base in (("q0", whole_step.I_FORWARD), ("q1", whole_step.I_INVERSE)):
                        at = b.ints[base + whole_step.SIDE_Q]
                        inputs[side].append(f[at:at + 6].copy())
    other.close()
    env.close()
    out: dict[str, float] = {}
    for mode, row in runs.items():
        out[f"{mode}: act()"] = float(np.median(row["act"]))
        out[f"{mode}: the kernel call (wall)"] = float(np.nanmedian(row["kernel"]))
        out[f"{mode}: act() less the kernel call"] = out[f"{mode}: act()"] - out[f"{mode}: the kernel call (wall)"]
        out[f"{mode}: page faults per act(), median"] = float(np.median(row["faults"]))
        out[f"{mode}: page faults per act(), mean"] = float(np.mean(row["faults"]))
    if fused is None or fused.whole_buffers is None or not inputs["x"]:
        return out
    b = fused.whole_buffers
    loops = _piece_loops()
    stiffness_args, inverse_args = agent.effector_qp.model.query_arguments()
    arrays = {key: np.ascontiguousarray(np.array(values)) for key, values in inputs.items()}
    steps = arrays["x"].shape[0]
    ctl_at = b.ints[whole_step.I_CTL_AT:whole_step.I_CTL_AT + len(step_kernels.CONTROLLER_PARAMETERS)].copy()
    const = b.floats[b.ints[whole_step.I_CONST]:b.ints[whole_step.I_CONST] + b.ints[whole_step.I_CONST_SIZE]].copy()
    rows = int(b.ints[whole_step.I_ROWS])
    calls = {
        "stiffness query (search + blend)": ("stiffness", (arrays["x"], *stiffness_args, np.empty((6, 6)))),
        "displacement query (search + affine fit)": ("displacement", (arrays["w"], *inverse_args, np.empty(6))),
        "stiffness search alone": ("search", (arrays["q0"], *stiffness_args[3:8], stiffness_args[1])),
        "displacement search alone": ("search", (arrays["q1"], *inverse_args[3:8], inverse_args[1])),
        "linearise (its eigh too)": ("linearise", (arrays["slope"], arrays["x"], np.empty((6, 6)), np.empty((6, 6)),
                                                   np.empty((6, 6)))),
        "eigh alone": ("eigh", (arrays["slope"],)),
        "control QP condensed": ("condense", (arrays["ctl"], ctl_at, const, b.work, rows)),
        "condensed + DAQP": ("daqp", (arrays["ctl"], ctl_at, const, b.work, rows, b.floats, b.ints)),
    }
    for label, (name, args) in calls.items():
        loop = loops[name]
        loop(*args, 1)  # compile
        best = np.inf
        for _ in range(5):
            begin = time.thread_time_ns()
            loop(*args, 5)
            best = min(best, (time.thread_time_ns() - begin) / 1e3 / (5 * steps))
        out[f"piece: {label}"] = float(best)
    return out


def time_backend(env: gym.Env, observations: list[np.ndarray], preset: str, backend: str,
                 repeats: int) -> dict[str, float]:
    """Replay the observations through an agent on ``backend``; timing statistics (wall, ms) from ``info``."""
    agent = QPAgent(preset, backend=backend, fallback=None, calibration=QUIET)
    act, estimation, control, floor, failures = [], [], [], [], 0
    for _ in range(repeats):
        env.reset(seed=0)
        agent.reset(env)
        for obs in observations:
            agent.act(obs)
            act.append(agent.info["act_time"])
            estimation.append(agent.info["estimator_solve_time"])
            control.append(agent.info["controller_solve_time"])
            floor.append(estimation[-1] + control[-1])  # the two solves of this step
        failures += agent.failures
    ms = 1e3
    return {
        "act_median_ms": float(np.median(act) * ms),
        "act_p95_ms": float(np.percentile(act, 95) * ms),
        "estimation_qp_median_ms": float(np.median(estimation) * ms),
        "control_qp_median_ms": float(np.median(control) * ms),
        "floor_median_ms": float(np.median(floor) * ms),
        "steps": len(act),
        "failed_qps": failures,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="light")
    parser.add_argument("--preset", default="qp", help="agent preset (qp, qp_robust...)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=3, help="live episodes per path")
    parser.add_argument("--repeats", type=int, default=3, help="replays per path (and per backend)")
    parser.add_argument("--backends", nargs="*", default=list(BACKENDS), choices=["daqp", "clarabel", "cvxopt", "osqp"],
                        help="backends to replay through afterwards (none: skip)")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument("--breakdown", action="store_true",
                        help="only the whole step: where its act() goes (live, replayed, the kernel call, the Python "
                             "around it, page faults, caches evicted between calls, the kernel's pieces)")
    args = parser.parse_args(argv)
    if not step_kernels.COMPILED:
        raise SystemExit("numba is not installed: there is no compiled step to time (pip install numba)")
    if args.breakdown:
        load_before = os.getloadavg()
        parts = breakdown(args.preset, args.task, args.seed, args.repeats)
        load_after = os.getloadavg()
        print(f"{args.preset} on {args.task!r}, the whole step's act() (CPU time; the kernel call: its wall time from "
              f"info; medians, us); load average {load_before[0]:.1f} before, {load_after[0]:.1f} after (2 cores)")
        for key, value in parts.items():
            print(f"  {key:58s} {value:8.2f}")
        if args.json is not None:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps({"task": args.task, "preset": args.preset, "load_average": [
                load_before[0], load_after[0]], "breakdown": parts}, indent=2))
        return 0
    load_before = os.getloadavg()
    runs = live_and_replayed(args.preset, args.task, args.seed, args.episodes, args.repeats)
    load_after = os.getloadavg()
    observations = runs["observations"]
    print(f"{args.preset} on {args.task!r}: {len(observations)} steps (final angle {runs['final_angle_deg']:.2f} deg), "
          f"{args.episodes} live episodes and {args.repeats} replays per path; CPU time per call; load average "
          f"{load_before[0]:.1f} before, {load_after[0]:.1f} after (2 cores)")
    results = {mode: summary(runs[mode]) for mode in ("live", "replayed")}
    print(f"{'':34s} {'live':>9s} {'replayed':>9s}")
    rows = [("floor: the full QPs' two solves", "floor_us", "{:7.0f}us"),
            ("floor: the condensed solves", "new_floor_us", "{:7.0f}us"),
            ("act(), numpy path (reference)", "numpy_us", "{:7.0f}us"),
            ("act(), compiled, full QPs", "full_us", "{:7.0f}us"),
            ("act(), compiled, condensed", "condensed_us", "{:7.0f}us"),
            ("act(), whole step (default)", "whole_us", "{:7.0f}us"),
            ("condensed / full", "condensed_over_full", "{:8.2f}x"),
            ("whole / condensed", "whole_over_condensed", "{:8.2f}x"),
            ("whole / numpy path", "whole_over_numpy", "{:8.2f}x"),
            ("full / full's floor", "full_over_floor", "{:8.1f}x"),
            ("condensed / condensed floor", "condensed_over_new_floor", "{:8.1f}x"),
            ("whole / condensed floor", "whole_over_new_floor", "{:8.1f}x")]
    for label, key, fmt in rows:
        print(f"{label:34s} {fmt.format(results['live'][key])} {fmt.format(results['replayed'][key])}")
    gap = {path: max(results[mode][f"largest_velocity_gap_{path}"] for mode in ("live", "replayed"))
           for path in ("full", "condensed", "whole")}
    replay = results["replayed"]
    print(f"largest difference from the numpy path's planned velocities: full {gap['full']:.1e}, condensed "
          f"{gap['condensed']:.1e}, whole {gap['whole']:.1e}; replayed, the condensed actions are the full QPs' bit "
          f"for bit on {replay['actions_as_today']} of {replay['steps']} steps (largest change "
          f"{replay['largest_action_change']:.1e}), the whole step's the condensed step's on "
          f"{replay['whole_actions_as_condensed']}; goal: act() <= 150 us live")

    backends = {}
    if args.backends:
        env = gym.make("suction_gym/BlockTilt-v0", task=args.task)
        backends = {b: time_backend(env, observations, args.preset, b, args.repeats) for b in args.backends}
        env.close()
        base = backends[args.backends[0]]["act_median_ms"]
        print(f"\nevery backend, replayed (wall time from info; DAQP on the default path):\n"
              f"{'backend':10s} {'act median':>11s} {'act p95':>9s} {'ratio':>7s} {'est. QP':>9s} "
              f"{'ctrl QP':>9s} {'floor':>9s} {'act/floor':>9s} {'failed':>6s}")
        for backend, r in backends.items():
            r["ratio_to_first"] = r["act_median_ms"] / base
            print(f"{backend:10s} {r['act_median_ms']:9.3f}ms {r['act_p95_ms']:7.3f}ms {r['ratio_to_first']:6.1f}x "
                  f"{r['estimation_qp_median_ms']:7.3f}ms {r['control_qp_median_ms']:7.3f}ms "
                  f"{r['floor_median_ms']:7.3f}ms {r['act_median_ms'] / r['floor_median_ms']:8.1f}x "
                  f"{r['failed_qps']:6d}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"task": args.task, "preset": args.preset, "steps": len(observations),
                                         "final_angle_deg": runs["final_angle_deg"], "load_average": [
                                             load_before[0], load_after[0]], "paths": results,
                                         "backends": backends}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
