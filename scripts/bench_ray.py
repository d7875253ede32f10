"""Scaling of the paper suite's episodes on a local Ray: 1 worker against 2, in one run.

Runs the same episodes (``--only`` scenarios of ``--suite paper``, ``--episodes`` each)
as Ray tasks on a local Ray with 1 CPU, then on one with 2 CPUs, checks that both give
the same outcomes, and prints the wall time of each and the speed-up, twice: cold (the
first pass, in which each worker process starts, imports the project and builds its
agent, as on a fresh cluster) and warm (the same episodes again on the same workers).
Ray's own start-up is left out. Needs ``pip install -e ".[cluster]"``.

    python scripts/bench_ray.py [--episodes 4] [--only "light, table"] [--agent qp] [--record docs/rl_study_raw]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import sys
import time

from agents.experiments.paper import baseline_suite, paper_suite, run_episode_task, suite_tasks
from suction_gym.evaluation.parallel import RayConnection, run_tasks

#: An episode's fields that are wall-clock times, not outcomes.
TIMES = ("act_time_median_ms", "act_time_p95_ms", "planning_time_s", "trace")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=4, help="episodes per scenario")
    parser.add_argument("--only", default="light, table", help="scenarios of --suite paper (regular expression)")
    parser.add_argument("--agent", default="qp")
    parser.add_argument("--record", default=None, metavar="RAW_DIR",
                        help="also record the figures for the RL study's page (e.g. docs/rl_study_raw)")
    args = parser.parse_args()
    only = re.compile(args.only)
    scenarios = [s for s in paper_suite() if only.search(s[0])]
    baselines = [b for b in baseline_suite() if only.search(b.name)]
    tasks = suite_tasks(scenarios, baselines, args.agent, None, args.episodes, 0, 60.0)
    if not tasks:
        raise SystemExit(f"--only {args.only!r} matches no scenario")
    times: dict[tuple[str, int], float] = {}
    outcomes = []
    for workers in (1, 2):
        with RayConnection("local", workers):
            for kind in ("cold", "warm"):
                start = time.perf_counter()
                episodes = run_tasks(run_episode_task, tasks, ray="local", workers=workers,
                                     desc=f"{workers} worker(s), {kind}", unit="episode")
                times[kind, workers] = time.perf_counter() - start
                outcomes.append(json.dumps([{k: v for k, v in e.items() if k not in TIMES} for e in episodes]))
    same = len(set(outcomes)) == 1
    lines = [f"- {len(tasks)} episodes ({len(scenarios) + len(baselines)} scenarios x {args.episodes}, agent "
             f"{args.agent}) on a local Ray, {kind}: 1 worker {times[kind, 1]:.1f} s, 2 workers "
             f"{times[kind, 2]:.1f} s: speed-up **{times[kind, 1] / times[kind, 2]:.2f}x**"
             for kind in ("cold", "warm")]
    lines.append(f"- The same outcomes in all four passes: {'yes' if same else 'NO'}; load average "
                 f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (shared with other sessions).")
    print("\n".join(lines))
    if args.record:
        from agents.experiments.rl_study import record_measurement

        command = "python scripts/bench_ray.py " + shlex.join(sys.argv[1:])
        print(f"recorded in {record_measurement(args.record, 'ray_scaling', 'Ray scaling', command, lines)}")


if __name__ == "__main__":
    main()
