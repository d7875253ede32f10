"""Self-supervised cup calibration on a real rig (paper Sec. 7.2), through the real env's drivers and safety layer.

The cup is sealed to a fixed surface at the task's contact point (on the twin: the
heavy block made 20 times heavier, :func:`twin_fixture_overrides`). The procedure is
the simulated rig's (:class:`~suction_gym.calibration.rig.CalibrationRig`), with the same
sampling plan (:func:`~suction_gym.calibration.rig.sample_displacements` of a
:class:`~suction_gym.calibration.rig.RigConfig`), but every motion is a step of
``suction_gym/BlockTiltReal-v0``: EGM motion within the workspace box and tilt cone,
the wrench limits and the watchdogs; the vacuum switched over RWS by the env's reset.
Per attempt:

1. from the neutral pose (a stretch along the contact z axis) move in steps to the
   sampled displacement X, settle, average the F/T wrench; back to the neutral pose,
   settle, average again;
2. seal loss: the vacuum switch (``seal_signal`` read over RWS, when the rig has one)
   or the neutral pull lost (``|Fz|`` below ``seal_force_ratio`` of the engaged one);
3. slip (or drift): the neutral wrench changed by more than the plan's slip thresholds
   across the attempt;
4. a safety fault of the env (a wrench hold, the tilt cone) or a wrist that did not reach
   the commanded pose (EGM feedback) ends the attempt too.

A discarded attempt is counted by its reason and the cup re-engaged (the env's reset:
vacuum off, back off, the scene reset, approach, vacuum on, descend). Accepted samples
are the commanded X and the contact-frame wrench from the reading
(:func:`~suction_gym.mechanics.contact.tool_wrench_to_contact`), as on the simulated rig.

Every attempt's outcome is appended to a journal (JSON lines, flushed and fsynced one
by one) beside the output; a run that stops (Ctrl-C, a fault, a power cut) resumes
from it with the plan's next attempt, losing no accepted sample. The data set is
written at the end (atomically, :meth:`CalibrationDataset.save`) with metadata: the
rig, the config's hash, the plan and the discard counts.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from suction_gym.calibration.dataset import CalibrationDataError, CalibrationDataset
from suction_gym.calibration.rig import RigConfig, sample_displacements
from suction_gym.config import ConfigError
from suction_gym.mechanics.contact import tool_wrench_to_contact
from suction_gym.mechanics.rotations import (
    matrix_to_quat,
    quat_angle,
    quat_conj,
    quat_mul,
    quat_to_rotvec,
    rotvec_to_matrix,
)
from suction_gym.spaces import OBS_SLICES

Array = NDArray[np.float64]
#: Format of the journal and of the data set's metadata.
REAL_RIG_VERSION = 1
#: Outcomes of an attempt, as the journal and the metadata count them.
OUTCOMES = ("accepted", "seal", "slip", "fault")


@dataclass(frozen=True)
class RealRigProcedure:
    """How the real rig moves, settles, reads and checks (the plan itself is a :class:`RigConfig`).

    Attributes:
        step_fraction: share of the env's per-step bounds (5 mm, 0.1 rad) a move uses per step.
        settle_steps: control steps held still before a reading.
        measure_steps: control steps whose (averaged) wrench observations are averaged.
        seal_signal: the controller's digital input of the vacuum switch (None: the rig has none).
        seal_force_ratio: the seal counts as lost when the neutral pull falls below this share
            of the engaged one.
        max_reengagements: give up after this many re-engagements in a run.
        engage_tries: resets tried per (re-)engagement before the run stops.
        position_tolerance / angle_tolerance_deg: the measured wrist pose (EGM feedback) must
            be this close to the commanded one when a reading is taken, else the attempt is a
            fault (``pose_not_reached``): the sample's X is the commanded pose.
    """

    step_fraction: float = 0.5
    settle_steps: int = 2
    measure_steps: int = 3
    seal_signal: str | None = None
    seal_force_ratio: float = 0.5
    max_reengagements: int = 50
    engage_tries: int = 3
    position_tolerance: float = 0.0005
    angle_tolerance_deg: float = 0.5

    def __post_init__(self) -> None:
        if not 0.0 < self.step_fraction <= 1.0:
            raise ConfigError(f"real rig step_fraction must lie in (0, 1], got {self.step_fraction}")
        if self.settle_steps < 0 or self.measure_steps < 1 or self.max_reengagements < 0 or self.engage_tries < 1:
            raise ConfigError("real rig settle_steps >= 0, measure_steps >= 1, max_reengagements >= 0 and "
                              "engage_tries >= 1")
        if not 0.0 < self.seal_force_ratio < 1.0:
            raise ConfigError(f"real rig seal_force_ratio must lie in (0, 1), got {self.seal_force_ratio}")


class CalibrationAborted(RuntimeError):
    """The run stopped before collecting every sample (too many re-engagements); the journal keeps what it got."""


def twin_fixture_overrides() -> dict[str, Any]:
    """Rig overrides that make the twin's scene a calibration fixture: the cup sealed on a block that cannot move.

    The heavy block (54.5 mm, 0.978 kg) made 20 times heavier: tipping it takes about
    5 N·m, sliding it about 190 N, far beyond what the cup can exert.
    """
    return {"task": "heavy", "twin": {"perturbation": {"mass_scale": 20.0}}}


def config_hash(rig: Any) -> str:
    """A short hash of the rig config the data were collected with.

    Every key counts but the ports, the scene-reset URL and the twin's own section: a
    twin on loopback takes free ports at every start, and none of them changes the data.
    """
    from suction_gym.hardware.config import rig_to_dict

    def kept(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: kept(v) for k, v in value.items() if not (k.endswith("port") or k in ("reset_url", "twin"))}
        return value

    text = json.dumps(kept(rig_to_dict(rig)), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class Journal:
    """The append-only record of a run: one JSON line per attempt, each flushed and fsynced.

    The first line is the run's header (plan, rig hash); a resumed run must match it.
    A torn last line (a crash mid-write) is ignored.
    """

    def __init__(self, path: Path) -> None:
        self.path = path

    def read(self) -> tuple[dict[str, Any] | None, list[dict[str, Any]]]:
        """(header, attempt records) of an existing journal; (None, []) when there is none."""
        if not self.path.is_file():
            return None, []
        header, records = None, []
        lines = self.path.read_text().splitlines()
        for i, line in enumerate(lines):
            try:
                entry = json.loads(line)
            except json.JSONDecodeError as error:
                if i == len(lines) - 1:
                    break  # torn by a crash: that attempt is simply redone
                raise CalibrationDataError(f"{self.path}: line {i + 1} is not JSON: {error}") from error
            if i == 0:
                header = entry
            else:
                records.append(entry)
        return header, records

    def append(self, entry: dict[str, Any]) -> None:
        """Append one line durably (flush, fsync)."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a") as stream:
            stream.write(json.dumps(entry, allow_nan=False) + "\n")
            stream.flush()
            os.fsync(stream.fileno())

    def truncate_torn_tail(self) -> None:
        """Drop a torn last line so that appends start on a fresh line."""
        if not self.path.is_file():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            keep = data[: data.rfind(b"\n") + 1]
            with self.path.open("wb") as stream:
                stream.write(keep)
                stream.flush()
                os.fsync(stream.fileno())


class Progress:
    """Accepted samples, discards and an ETA: a tqdm bar on a terminal, plain lines otherwise (no cursor codes)."""

    def __init__(self, total: int, done: int, stream: Any = None, every: int = 5) -> None:
        self.total, self.done, self.every = total, done, max(1, every)
        self.stream = stream or sys.stderr
        self.started, self.start_done = time.monotonic(), done
        self.bar = None
        if getattr(self.stream, "isatty", lambda: False)():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, desc="real-rig calibration", unit="sample", file=self.stream)

    def eta(self) -> float | None:
        """Seconds left at this run's rate so far (None before the first sample of this run)."""
        new = self.done - self.start_done
        if new <= 0:
            return None
        return (time.monotonic() - self.started) / new * (self.total - self.done)

    def update(self, accepted: bool, counts: dict[str, int]) -> None:
        if accepted:
            self.done += 1
        discarded = sum(v for k, v in counts.items() if k != "accepted")
        if self.bar is not None:
            self.bar.n = self.done
            self.bar.set_postfix(discarded=discarded, refresh=False)
            self.bar.refresh()
        elif accepted and (self.done % self.every == 0 or self.done == self.total):
            eta = self.eta()
            eta_text = "?" if eta is None else f"{eta:.0f} s"
            print(f"real-rig calibration: {self.done}/{self.total} samples, {discarded} discarded, ETA {eta_text}",
                  file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class RealRigCalibration:
    """Collects a :class:`CalibrationDataset` through a ``BlockTiltReal-v0`` env (see the module docstring).

    Args:
        env: the real env (``gymnasium.make("suction_gym/BlockTiltReal-v0", ...)``), not in dry run.
        plan: the sampling plan and slip thresholds (the simulated rig's :class:`RigConfig`).
        procedure: how the rig moves and checks.
        on_attempt: called with the attempt's index before it starts (tests inject faults there).
    """

    def __init__(self, env: Any, plan: RigConfig | None = None, procedure: RealRigProcedure | None = None,
                 on_attempt: Callable[[int], None] | None = None) -> None:
        self.env = env
        self.real = env.unwrapped
        if getattr(self.real, "dry_run", False):
            raise ConfigError("calibration moves the robot and switches the vacuum: the rig is in dry run "
                              "(set dry_run: false in its config once a dry run went well)")
        self.plan = plan or RigConfig()
        self.procedure = procedure or RealRigProcedure()
        self.on_attempt = on_attempt
        task = self.real.task
        self.task = task
        height = float(task.block_size[2])
        #: the contact frame in the task frame: on the top face at the finger offset, z down into the surface
        self.contact_position = np.array([task.finger_offset, 0.0, height])
        self.contact_rotation = np.diag([1.0, -1.0, -1.0])
        self.tool_from_rigid_end = np.asarray(task.tool_from_rigid_end, dtype=np.float64)
        self.neutral = np.array([0.0, 0.0, self.plan.neutral_pz, 0.0, 0.0, 0.0])
        self.counts = dict.fromkeys(OUTCOMES, 0)
        self.reengagements = 0
        self._commanded: tuple[Array, Array] | None = None
        self._engaged_pull = math.nan

    # ------------------------------------------------------------------ geometry
    def wrist_pose(self, X: Array) -> tuple[Array, Array]:
        """The tool frame's pose in the task frame (position, rotation matrix) that puts the rigid end at X."""
        x = np.asarray(X, dtype=np.float64)
        rotation = self.contact_rotation @ rotvec_to_matrix(x[3:])
        position = self.contact_position + self.contact_rotation @ x[:3] - rotation @ self.tool_from_rigid_end
        return position, rotation

    # ------------------------------------------------------------------ motion and readings through the env
    def _step(self, action: Array) -> tuple[Array, dict[str, Any], str | None]:
        obs, _, terminated, truncated, info = self.env.step(action.astype(np.float32))
        self._commanded = (np.asarray(info["commanded_position"]), np.asarray(info["commanded_quat"]))
        fault = info.get("fault")
        if terminated and fault is None:
            fault = "terminated"
        if truncated and fault is None:
            fault = "truncated"
        return obs, info, fault

    def _move_to(self, X: Array) -> str | None:
        """Steps of the env from the commanded pose to the wrist pose of X; a fault ends it."""
        assert self._commanded is not None
        start_p, start_q = self._commanded
        goal_p, goal_R = self.wrist_pose(X)
        goal_q = matrix_to_quat(goal_R)
        if np.dot(goal_q, start_q) < 0.0:
            goal_q = -goal_q
        dp = goal_p - start_p
        dr = quat_to_rotvec(quat_mul(goal_q, quat_conj(start_q)))  # the rotation in the task frame
        scale = self.task.action_scale * self.procedure.step_fraction
        n = max(1, int(math.ceil(max(np.max(np.abs(dp) / scale[:3]), np.max(np.abs(dr) / scale[3:])) - 1e-9)))
        action = np.concatenate([dp, dr]) / n / self.task.action_scale
        for _ in range(n):
            _, _, fault = self._step(action)
            if fault is not None:
                return fault
        return None

    def _measure(self) -> tuple[Array | None, str | None]:
        """Hold still ``settle_steps``, then the mean of ``measure_steps`` wrench observations (tool frame)."""
        hold = np.zeros(6)
        for _ in range(self.procedure.settle_steps):
            _, _, fault = self._step(hold)
            if fault is not None:
                return None, fault
        readings = []
        for _ in range(self.procedure.measure_steps):
            obs, info, fault = self._step(hold)
            if fault is not None:
                return None, fault
            readings.append(obs[OBS_SLICES["wrench"]])
        # the sample's X is the commanded pose: the robot must be there (EGM may drop a motion under load)
        error_p = float(np.linalg.norm(obs[OBS_SLICES["wrist_pos"]] - info["commanded_position"]))
        error_r = quat_angle(obs[OBS_SLICES["wrist_quat"]], info["commanded_quat"])
        if error_p > self.procedure.position_tolerance or error_r > math.radians(self.procedure.angle_tolerance_deg):
            return None, f"pose_not_reached ({error_p * 1e3:.2f} mm, {math.degrees(error_r):.2f} deg)"
        return np.mean(readings, axis=0), None

    def _sealed_signal(self) -> bool | None:
        """The vacuum switch over RWS (None when the rig has none)."""
        if self.procedure.seal_signal is None:
            return None
        return bool(self.real.rws.read_signal(self.procedure.seal_signal))

    def engage(self) -> Array:
        """(Re-)engage through the env's reset (vacuum off, back off, scene reset, vacuum on), then neutral.

        A safety fault on the way (a watchdog, a hold) is retried, ``engage_tries`` times in all.
        """
        problem, tries = "", self.procedure.engage_tries
        for _ in range(tries):
            try:
                obs, info = self.env.reset()
            except RuntimeError as error:  # the env shut the rig down safely: this run cannot go on
                if "HardwareError" not in type(error).__name__:
                    raise
                raise CalibrationAborted(f"the rig's reset failed ({error}); the journal keeps the samples so "
                                         "far: resume with the same command") from error
            self._commanded = (np.asarray(info["commanded_position"]), np.asarray(info["commanded_quat"]))
            fault = self._move_to(self.neutral)
            reading = None
            if fault is None:
                reading, fault = self._measure()
            if fault is not None or reading is None:
                problem = f"a fault at the neutral pose: {fault}"
                continue
            if self._sealed_signal() is False:
                problem = "the vacuum switch reads no seal"
                continue
            self._engaged_pull = abs(float(reading[2]))
            return reading
        raise CalibrationAborted(f"could not engage the cup in {tries} tries ({problem}); the journal keeps the "
                                 "samples so far: resume with the same command")

    def _seal_lost(self, reading: Array) -> bool:
        signal = self._sealed_signal()
        if signal is False:
            return True
        return abs(float(reading[2])) < self.procedure.seal_force_ratio * self._engaged_pull

    def _slipped(self, before: Array, after: Array) -> bool:
        change = np.abs(after - before)
        return bool((change[:3] > np.asarray(self.plan.slip_force_threshold)).any()
                    or (change[3:] > np.asarray(self.plan.slip_torque_threshold)).any())

    def attempt(self, X: Array, before: Array) -> tuple[str, Array | None, Array | None, str | None]:
        """One attempt from the neutral pose: (outcome, reading at X, reading back at neutral, the fault if any)."""
        fault = self._move_to(X)
        if fault is not None:
            return "fault", None, None, fault
        reading, fault = self._measure()
        if fault is None:
            fault = self._move_to(self.neutral)
        if fault is not None:
            return "fault", None, None, fault
        after, fault = self._measure()
        if fault is not None or after is None:
            return "fault", None, None, fault
        if self._seal_lost(after):
            return "seal", reading, after, None
        if self._slipped(before, after):
            return "slip", reading, after, None
        return "accepted", reading, after, None

    # ------------------------------------------------------------------ the run
    def header(self) -> dict[str, Any]:
        """What a journal's first line records; a resumed run must match it."""
        rig = self.real.rig
        header = {"format": "suction_gym.real_rig_journal", "version": REAL_RIG_VERSION, "rig": rig.name,
                  "config_hash": config_hash(rig), "plan": dataclasses.asdict(self.plan),
                  "procedure": dataclasses.asdict(self.procedure), "task": self.task.name,
                  "finger_offset": self.task.finger_offset}
        return json.loads(json.dumps(header))  # as a journal gives it back (tuples as lists)

    def collect(self, out: str | Path, progress: bool | Any = True) -> CalibrationDataset:
        """Run (or resume) the plan until ``plan.n_samples`` are accepted; write and return the data set.

        The journal ``<out>.journal.jsonl`` is kept; a run with it present resumes.

        Raises:
            CalibrationDataError: the journal belongs to another plan or rig (the message says which).
            CalibrationAborted: too many re-engagements (the journal keeps the samples).
        """
        out = Path(out)
        journal = Journal(journal_path(out))
        header, records = journal.read()
        expected = self.header()
        if header is None:
            journal.truncate_torn_tail()
            if journal.path.exists():
                journal.path.unlink()  # a torn header only: nothing was collected
            journal.append(expected)
        else:
            differ = sorted(k for k in expected if header.get(k) != expected[k])
            if differ:
                raise CalibrationDataError(
                    f"{journal.path}: the journal was written for another run (it differs in {', '.join(differ)}); "
                    "move it away or give another --out")
            journal.truncate_torn_tail()
        for record in records:
            self.counts[record["outcome"]] += 1
        self.reengagements = sum(1 for r in records if r["outcome"] != "accepted")
        accepted = [r for r in records if r["outcome"] == "accepted"]
        n = self.plan.n_samples
        bar = progress if not isinstance(progress, bool) else (Progress(n, len(accepted)) if progress else None)
        started = time.monotonic()
        try:
            if len(accepted) < n:
                before = self.engage()
                for index, X in self._plan_from(len(records)):
                    if len(accepted) >= n:
                        break
                    if self.on_attempt is not None:
                        self.on_attempt(index)
                    outcome, reading, after, fault = self.attempt(X, before)
                    record: dict[str, Any] = {"attempt": index, "outcome": outcome, "X": X.tolist()}
                    if fault is not None:
                        record["fault"] = fault
                    if outcome == "accepted":
                        assert reading is not None and after is not None
                        record["W"] = tool_wrench_to_contact(reading, X, self.tool_from_rigid_end).tolist()
                        record["reading"] = reading.tolist()
                    journal.append(record)
                    self.counts[outcome] += 1
                    if bar is not None:
                        bar.update(outcome == "accepted", self.counts)
                    if outcome == "accepted":
                        accepted.append(record)
                        assert after is not None
                        before = after
                        continue
                    self.reengagements += 1
                    if self.reengagements > self.procedure.max_reengagements:
                        raise CalibrationAborted(
                            f"{self.reengagements} re-engagements ({self._count_text()}); {len(accepted)} of {n} "
                            f"samples kept in {journal.path}: resume with the same command")
                    before = self.engage()
        finally:
            if bar is not None:
                bar.close()
        X = np.array([r["X"] for r in accepted[:n]])
        W = np.array([r["W"] for r in accepted[:n]])
        dataset = CalibrationDataset(X, W, self._metadata(n, time.monotonic() - started))
        dataset.save(out)
        return dataset

    def _plan_from(self, start: int) -> Iterator[tuple[int, Array]]:
        """The plan's attempts from index ``start`` on: the same draws as a fresh run, one X per attempt."""
        rng = np.random.default_rng(self.plan.seed)
        index = 0
        while True:
            X = sample_displacements(self.plan, 1, rng)[0]
            if index >= start:
                yield index, X
            index += 1

    def _count_text(self) -> str:
        return ", ".join(f"{k} {v}" for k, v in self.counts.items())

    def _metadata(self, n: int, seconds: float) -> dict[str, Any]:
        rig = self.real.rig
        return {
            "source": "real_rig",
            "real_rig_version": REAL_RIG_VERSION,
            "rig": rig.name,
            "config_hash": config_hash(rig),
            "task_preset": self.task.name,
            "finger_offset_m": self.task.finger_offset,
            "seed": self.plan.seed,
            "n_samples": n,
            "n_attempts": sum(self.counts.values()),
            "n_discarded": sum(v for k, v in self.counts.items() if k != "accepted"),
            "n_discarded_slip": self.counts["slip"],
            "n_discarded_seal": self.counts["seal"],
            "n_discarded_fault": self.counts["fault"],
            "n_reengagements": self.reengagements,
            "plan": dataclasses.asdict(self.plan),
            "procedure": dataclasses.asdict(self.procedure),
            "tool_from_rigid_end_m": self.tool_from_rigid_end.tolist(),
            "wall_time_s_last_run": round(seconds, 3),
        }


def journal_path(out: str | Path) -> Path:
    """The journal beside a data set's path: ``<out>.journal.jsonl``."""
    out = Path(out)
    return out.with_name(out.name + ".journal.jsonl")


__all__ = ["OUTCOMES", "CalibrationAborted", "Journal", "Progress", "RealRigCalibration", "RealRigProcedure",
           "config_hash", "journal_path", "twin_fixture_overrides"]
