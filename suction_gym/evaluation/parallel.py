"""Independent tasks run in this process or as Ray tasks, their results in task order.

The evaluation suites and the RL study cut their work into tasks that depend on their
arguments alone (a scenario's episode, a study's training run), so where a task runs
does not change what it returns: :func:`run_tasks` gives the same list serially and on
any number of Ray workers. Ray is optional (``pip install -e ".[cluster]"``):

- ``ray=None``: serial, in this process; with ``workers`` > 1, in that many fresh
  (spawned) processes of this machine, no Ray needed;
- ``ray="local"``: start a Ray on this machine (on its loopback address) with
  ``workers`` CPUs (all by default) for the call, and shut it down after;
- ``ray="HOST:PORT"`` (or ``"auto"``): join a running cluster (``ray start --head`` on
  one node, ``ray start --address=HOST:PORT`` on the others, the project installed on
  every node) and leave it running.

A task whose worker process dies (a killed or crashed worker, a lost node) is run again
by Ray, up to ``max_retries`` times; its result is taken once, from the attempt that
finished, so no episode is lost or counted twice. An exception raised by the task
itself is not retried: it is the caller's error and propagates. A progress bar counts
finished work across all workers (each task's ``weight``, e.g. its episodes).
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from tqdm import tqdm

T = TypeVar("T")
R = TypeVar("R")

#: Retries of a task whose worker died (Ray's own default is 3 as well).
MAX_RETRIES = 3
#: ``ray=`` value that starts a local Ray for the call.
LOCAL = "local"
#: The address a local Ray binds to: this machine's loopback, never a network interface.
LOOPBACK = "127.0.0.1"


class RayUnavailableError(RuntimeError):
    """Ray was asked for but is not installed (``pip install -e ".[cluster]"``)."""


def ray_available() -> bool:
    """Whether the ``ray`` package is importable."""
    return importlib.util.find_spec("ray") is not None


def _import_ray() -> Any:
    if not ray_available():
        raise RayUnavailableError('--ray needs the ray package: pip install -e ".[cluster]"')
    import ray

    return ray


def describe(ray: str | None, workers: int | None) -> str:
    """Where tasks run, for logs and records: ``serial``, ``processes (N)``, ``ray local (N CPUs)``, ``ray ADDRESS``."""
    if ray is None:
        return f"processes ({workers})" if (workers or 1) > 1 else "serial"
    if ray == LOCAL:
        return f"ray local ({workers or 'all'} CPUs)"
    return f"ray {ray}"


class RayConnection:
    """A Ray session for the duration of a ``with`` block: a local one started and stopped, or a cluster joined.

    An already initialised Ray (the caller's own) is used as it is and left running.
    """

    def __init__(self, address: str, workers: int | None = None) -> None:
        if address != LOCAL and not address:
            raise ValueError("a Ray address must be 'local', 'auto' or HOST:PORT")
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self.address, self.workers = address, workers
        self.ray = _import_ray()
        self._started = False

    def __enter__(self) -> Any:
        ray = self.ray
        if not ray.is_initialized():
            if self.address == LOCAL:
                ray.init(num_cpus=self.workers, include_dashboard=False, log_to_driver=True,
                         configure_logging=False, _node_ip_address=LOOPBACK)
            else:
                ray.init(address=self.address, log_to_driver=True, configure_logging=False)
            self._started = True
        return ray

    def __exit__(self, *exc: Any) -> None:
        if self._started:
            self.ray.shutdown()


def run_tasks(fn: Callable[[T], R], tasks: Sequence[T], ray: str | None = None, workers: int | None = None,
              weights: Sequence[int] | None = None, desc: str = "tasks", unit: str = "task",
              on_result: Callable[[int, R], None] | None = None, max_retries: int = MAX_RETRIES) -> list[R]:
    """``[fn(task) for task in tasks]``, serially or as Ray tasks (see the module docstring).

    Args:
        fn: a module-level function (Ray ships it to the workers by reference or by value).
        tasks: its arguments, one per task; each must be picklable.
        ray: None (this machine, no Ray), ``"local"`` or a cluster address.
        workers: CPUs of a local Ray (None: all of this machine's), one task per CPU; without
            Ray, local processes (None or 1: serial, in this process).
        weights: each task's share of the progress bar (default 1 each).
        desc, unit: the progress bar's label and unit.
        on_result: called as ``on_result(index, result)`` as each task finishes (in
            completion order with Ray), e.g. to write it to disk at once.
        max_retries: re-runs of a task whose worker process died.

    Returns:
        The results in the order of ``tasks``.
    """
    weights = list(weights) if weights is not None else [1] * len(tasks)
    if len(weights) != len(tasks):
        raise ValueError(f"{len(weights)} weights for {len(tasks)} tasks")
    results: list[Any] = [None] * len(tasks)
    with _Progress(sum(weights), f"{desc} [{describe(ray, workers)}]", unit) as progress:
        if ray is None and (workers or 1) > 1:
            _run_in_processes(fn, tasks, workers, results, on_result, lambda index: progress.update(weights[index]))
            return results
        if ray is None:
            for index, task in enumerate(tasks):
                results[index] = fn(task)
                if on_result is not None:
                    on_result(index, results[index])
                progress.update(weights[index])
            return results
        with RayConnection(ray, workers) as ray_module:
            remote = ray_module.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=False)(fn)
            index_of = {remote.remote(task): index for index, task in enumerate(tasks)}
            pending = list(index_of)
            while pending:
                done, pending = ray_module.wait(pending, num_returns=1)
                for ref in done:
                    index = index_of[ref]
                    results[index] = ray_module.get(ref)
                    if on_result is not None:
                        on_result(index, results[index])
                    progress.update(weights[index])
    return results


def _run_in_processes(fn: Callable[[T], R], tasks: Sequence[T], workers: int, results: list[Any],
                      on_result: Callable[[int, R], None] | None, done: Callable[[int], None]) -> None:
    """``fn`` of every task in ``workers`` spawned processes, into ``results`` by index (see :func:`run_tasks`)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    context = multiprocessing.get_context("spawn")  # a fresh interpreter: no state forked from the caller
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        index_of = {pool.submit(fn, task): index for index, task in enumerate(tasks)}
        for future in as_completed(index_of):
            index = index_of[future]
            results[index] = future.result()
            if on_result is not None:
                on_result(index, results[index])
            done(index)


class _Progress:
    """A tqdm bar on a terminal; on a file or a pipe a line at every tenth of the work instead."""

    def __init__(self, total: int, desc: str, unit: str) -> None:
        self.bar = tqdm(total=total, desc=desc, unit=unit, disable=None, dynamic_ncols=True)
        self.total, self.desc, self.unit, self.done, self._next_line = total, desc, unit, 0, 0.1

    def __enter__(self) -> _Progress:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.bar.close()

    def update(self, n: int) -> None:
        self.bar.update(n)
        self.done += n
        if self.bar.disable and self.total and self.done / self.total >= self._next_line - 1e-9:
            print(f"{self.desc}: {self.done}/{self.total} {self.unit}s done", flush=True)
            while self._next_line <= self.done / self.total + 1e-9:
                self._next_line += 0.1
