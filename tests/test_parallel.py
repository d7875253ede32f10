"""Tasks serially and on Ray (suction_gym.evaluation.parallel): the same results, none lost or counted twice.

The Ray tests run on a local Ray with 2 workers and are skipped where ray is not
installed (it is the optional extra ``pip install -e ".[cluster]"``).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agents.experiments import paper, rl_study
from suction_gym.evaluation.parallel import LOOPBACK, RayUnavailableError, describe, ray_available, run_tasks

#: Ray's tests start a local Ray (half a minute on a loaded 2-core machine): slow, and skipped without ray.
slow_ray = pytest.mark.slow
needs_ray = pytest.mark.skipif(not ray_available(), reason='ray is not installed (pip install -e ".[cluster]")')
#: An episode's fields that are wall-clock times, not outcomes.
TIMES = ("act_time_median_ms", "act_time_p95_ms", "planning_time_s")


def _negate(x: int) -> int:
    return -x


def test_serial_tasks_keep_their_order_and_report_each_result_once() -> None:
    seen: list[tuple[int, int]] = []
    assert run_tasks(_negate, [3, 1, 2], on_result=lambda i, r: seen.append((i, r))) == [-3, -1, -2]
    assert seen == [(0, -3), (1, -1), (2, -2)]
    with pytest.raises(ValueError, match="2 weights for 3 tasks"):
        run_tasks(_negate, [3, 1, 2], weights=[1, 1])


def test_tasks_in_local_processes_keep_their_order_and_report_each_result_once() -> None:
    """Without Ray, ``workers`` > 1 runs the tasks in spawned processes: the serial list, each result once."""
    seen: list[tuple[int, int]] = []
    assert run_tasks(_negate, list(range(6)), workers=2, on_result=lambda i, r: seen.append((i, r))) == [
        0, -1, -2, -3, -4, -5]
    assert sorted(seen) == [(i, -i) for i in range(6)]
    assert describe(None, 2) == "processes (2)" and describe(None, 1) == "serial"


@pytest.mark.skipif(ray_available(), reason="ray is installed")
def test_ray_asked_for_without_ray_installed_says_how_to_install_it() -> None:
    with pytest.raises(RayUnavailableError, match=r"\[cluster\]"):
        run_tasks(_negate, [1], ray="local", workers=2)


def _outcome(episode: dict[str, Any]) -> dict[str, Any]:
    """An episode without its wall-clock times (its trace's act() times included)."""
    out = {k: v for k, v in episode.items() if k not in TIMES and k != "trace"}
    out["trace"] = {k: v for k, v in episode["trace"].items() if k != "act_time"}
    return out


def _suite_tasks() -> list[paper.EpisodeTask]:
    scenarios = [s for s in paper.paper_suite() if s[0] in ("light, table +1 mm", "light, finger +7.68 mm ccw")]
    baselines = [b for b in paper.baseline_suite() if b.name == "open loop, light"]
    return paper.suite_tasks(scenarios, baselines, "qp", None, 2, 0, 60.0)


def _descendants(pid: int) -> list[int]:
    """The processes started by ``pid``, their children and so on (from /proc)."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        try:
            parents[int(entry.name)] = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (ValueError, OSError, IndexError):
            continue
    found, frontier = [], [pid]
    while frontier:
        children = [p for p, parent in parents.items() if parent in frontier]
        found += children
        frontier = children
    return found


@pytest.fixture(scope="module")
def local_ray():
    """A local Ray with 2 worker CPUs for the module's tests (run_tasks uses it and leaves it running).

    Ray's raylet gives its agents 15 s to start (ray issue 65983), which a niced test
    run on a loaded machine misses: where permitted, Ray starts at normal priority and
    its processes are reniced to the test's priority right after.
    """
    import ray

    nice = os.getpriority(os.PRIO_PROCESS, 0)
    try:
        os.setpriority(os.PRIO_PROCESS, 0, 0)
    except PermissionError:
        pass
    try:
        ray.init(num_cpus=2, include_dashboard=False, configure_logging=False, _node_ip_address=LOOPBACK)
    finally:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
        for pid in _descendants(os.getpid()):
            try:
                os.setpriority(os.PRIO_PROCESS, pid, nice)
            except OSError:
                pass
    yield ray
    ray.shutdown()


@slow_ray
@needs_ray
def test_the_paper_suite_on_two_ray_workers_is_the_serial_run_bit_for_bit(local_ray: Any) -> None:
    tasks = _suite_tasks()
    serial = run_tasks(paper.run_episode_task, tasks)
    remote = run_tasks(paper.run_episode_task, tasks, ray="local", workers=2)
    assert len(remote) == len(serial) == 6
    assert [e["seed"] for e in remote] == [t.seed for t in tasks]
    assert json.dumps([_outcome(e) for e in remote]) == json.dumps([_outcome(e) for e in serial])
    assert np.unique([e["final_angle_deg"] for e in serial]).size > 1  # distinct episodes, not one repeated


def _die_once(args: tuple[paper.EpisodeTask, str]) -> dict[str, Any]:
    """The episode of the task; the first attempt at the marked one kills its worker process instead."""
    task, marker = args
    if task.seed == 1 and task.scenario == "light, table +1 mm":
        try:
            os.close(os.open(marker, os.O_CREAT | os.O_EXCL))
        except FileExistsError:
            pass  # the retry: run it
        else:
            os._exit(1)  # the worker dies mid-task, as a killed or crashed process would
    return paper.run_episode_task(task)


@slow_ray
@needs_ray
def test_a_task_whose_worker_dies_is_retried_and_counted_once(local_ray: Any, tmp_path: Path) -> None:
    from ray import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this test module
    tasks = _suite_tasks()[:3]
    marker = str(tmp_path / "died")
    finished: list[int] = []
    remote = run_tasks(_die_once, [(t, marker) for t in tasks], ray="local", workers=2,
                       on_result=lambda i, _: finished.append(i))
    assert Path(marker).exists()  # a worker did die
    assert sorted(finished) == [0, 1, 2]  # every task once
    serial = run_tasks(paper.run_episode_task, tasks)
    assert json.dumps([_outcome(e) for e in remote]) == json.dumps([_outcome(e) for e in serial])


@slow_ray
@needs_ray
def test_the_rl_study_on_two_ray_workers_gives_the_serial_raw_results(local_ray: Any, tmp_path: Path) -> None:
    from test_rl_study import MICRO  # noqa: I001  (tests/ is on the path)

    def micro(name: str, **extra: Any) -> dict[str, Any]:
        return rl_study.study_settings(**{**MICRO, "seeds": [0, 1], "runs_dir": str(tmp_path / f"runs_{name}"),
                                          **extra})

    rl_study.run_study(micro("serial"), tmp_path / "serial", methods=["residual"], allow_dirty=True)
    rl_study.run_study(micro("ray", ray="local", workers=2), tmp_path / "ray", methods=["residual"],
                       allow_dirty=True)
    for name in ("rl_study.json", "rl_study_raw/base.json", "rl_study_raw/residual_s0.json",
                 "rl_study_raw/residual_s1.json"):
        assert (tmp_path / "ray" / name).read_bytes() == (tmp_path / "serial" / name).read_bytes(), name
    manifest = json.loads((tmp_path / "ray/rl_study_raw/manifest.json").read_text())
    assert manifest["runtime"]["backend"] == "ray local (2 CPUs)"
