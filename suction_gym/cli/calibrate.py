"""Collect a cup calibration data set (paper Sec. 7.2): on the simulated rig, or on a real rig through its drivers.

Examples::

    python scripts/calibrate.py --samples 2000 --seed 0 --out outputs/calibration/rig.npz
    python scripts/calibrate.py --samples 500 --task heavy --rig-config my_rig.yaml
    python scripts/calibrate.py --samples 500 --cup-law my_cup_law.json   # a cup of your own on the simulated rig

On a real rig (``--env real``, :mod:`suction_gym.calibration.real_rig`) the same
sampling plan runs through ``BlockTiltReal-v0``'s drivers and safety layer, after the
operator's confirmation (``--yes`` to give it on the command line); ``--twin`` serves the
rig's loopback twin in this process, its block made a fixture. An interrupted run
resumes from its journal (``<out>.journal.jsonl``) with the same command::

    python scripts/calibrate.py --env real --config twin --twin --yes --samples 30 --out outputs/calibration/twin.npz
    python scripts/calibrate.py --env real --config my_rig.yaml --samples 500 --out outputs/calibration/my_cup.npz

Writes a :class:`~suction_gym.calibration.dataset.CalibrationDataset` (``.npz``) and
prints the acceptance counts.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from suction_gym.cli import UsageError, run


def parser() -> argparse.ArgumentParser:
    """The command line's options."""
    p = argparse.ArgumentParser(prog="calibrate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--samples", type=int, default=2000, help="accepted samples to collect")
    p.add_argument("--seed", type=int, default=0, help="seeds the pose sampling and sensor noise")
    p.add_argument("--out", type=Path, default=Path("outputs/calibration/rig.npz"), help="output .npz")
    p.add_argument("--task", default="light", help="task preset whose cup, seal and sensor to use")
    p.add_argument("--rig-config", type=Path, default=None, help="YAML of RigConfig fields")
    p.add_argument("--cup-law", type=Path, default=None,
                   help="the simulated cup's law file (scripts/fit_cup_law.py --out); default: the shipped law")
    p.add_argument("--cup-stiffness-scale", type=float, default=None,
                   help="every stiffness of the cup law times this (a perturbed cup)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--env", default="sim", choices=["sim", "real"],
                   help="sim: the simulated rig; real: BlockTiltReal-v0 on the rig of --config")
    p.add_argument("--config", default=None, help="with --env real: rig preset name or YAML path")
    p.add_argument("--twin", action="store_true",
                   help="with --env real: serve the rig's loopback twin in this process (its block a fixture)")
    p.add_argument("--yes", action="store_true", help="with --env real: the operator's confirmation, given now")
    p.add_argument("--seal-signal", default=None,
                   help="with --env real: the controller's vacuum-switch input, read over RWS between samples")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Collect and write; raises on bad input (see :func:`cli`)."""
    from suction_gym.calibration.rig import CalibrationRig, RigConfig
    from suction_gym.sim.cup_law import resolve_cup_law

    args = parser().parse_args(argv)
    if args.samples < 1:
        raise UsageError(f"--samples must be >= 1, got {args.samples}")
    if args.env == "real":
        return _real(args)
    if args.config is not None or args.twin or args.yes or args.seal_signal is not None:
        raise UsageError("--config, --twin, --yes and --seal-signal apply to --env real only")
    base = RigConfig.from_yaml(args.rig_config) if args.rig_config else RigConfig()
    law = resolve_cup_law(args.cup_law)
    if args.cup_stiffness_scale is not None:
        if not args.cup_stiffness_scale > 0.0:
            raise UsageError(f"--cup-stiffness-scale must be > 0, got {args.cup_stiffness_scale}")
        law = law.stiffness_scaled(args.cup_stiffness_scale)
    rig = CalibrationRig(args.task, law, config=dataclasses.replace(base, n_samples=args.samples, seed=args.seed))
    dataset = rig.collect(progress=not args.no_progress)
    path = dataset.save(args.out)
    meta = dataset.metadata
    print(
        f"wrote {len(dataset)} samples to {path} in {meta['wall_time_s']:.1f} s: "
        f"{meta['n_attempts']} attempts, {meta['n_discarded_slip']} slips, "
        f"{meta['n_discarded_seal']} seal breaks (fingerprint {meta['fingerprint']})"
    )
    return 0


def confirm(rig: Any, samples: int, out: Path, given: bool) -> None:
    """The operator's go before the robot moves: typed ``yes`` on a terminal, or ``--yes``."""
    print(f"calibration on rig {rig.name!r}: the robot will move the sealed cup through up to "
          f"{samples} sampled poses inside the workspace box and tilt cone, switching the vacuum over RWS "
          f"between re-engagements; samples go to {out}.", file=sys.stderr)
    if given:
        return
    if not sys.stdin.isatty():
        raise UsageError("the robot would move: confirm on a terminal, or pass --yes")
    answer = input("Clear the workspace; type yes to start: ").strip().lower()
    if answer != "yes":
        raise UsageError(f"not confirmed ({answer!r}): nothing moved")


def _real(args: argparse.Namespace) -> int:
    """``--env real``: the plan through the real env's drivers and safety layer (``calibration.real_rig``)."""
    import gymnasium as gym

    import suction_gym  # noqa: F401  (registers the environments)
    from suction_gym.calibration.real_rig import (
        CalibrationAborted,
        RealRigCalibration,
        RealRigProcedure,
        journal_path,
        twin_fixture_overrides,
    )
    from suction_gym.calibration.rig import RigConfig
    from suction_gym.config import merge
    from suction_gym.hardware.config import load_rig_config
    from suction_gym.hardware.first_contact import check_rig_addresses, explained_connection_errors

    if args.cup_law is not None or args.cup_stiffness_scale is not None or args.task != "light":
        raise UsageError("--cup-law, --cup-stiffness-scale and --task apply to the simulated rig (--env sim) only")
    if args.config is None:
        raise UsageError("--env real needs --config (a rig preset name or YAML path)")
    base = RigConfig.from_yaml(args.rig_config) if args.rig_config else RigConfig()
    plan = dataclasses.replace(base, n_samples=args.samples, seed=args.seed)
    overrides: dict[str, Any] = {"max_episode_steps": 10**9, "episode": {"sigint_handler": True}}
    twin = None
    if args.twin:
        from suction_gym.hardware.twin import TwinProcess, loopback_rig_config

        rig = loopback_rig_config(args.config, merge(twin_fixture_overrides(), overrides))
        twin = TwinProcess(rig).start()  # its own process, as a rig's controller is its own computer
        overrides = merge(overrides, twin.rig_overrides())
    else:
        rig = load_rig_config(args.config, overrides)
    check_rig_addresses(rig, where=str(args.config))
    if rig.dry_run:
        raise UsageError(f"{args.config}: dry_run is true; calibration moves the robot and switches the vacuum: "
                         "set dry_run: false once a dry run went well")
    try:
        confirm(rig, args.samples, args.out, args.yes)
        with explained_connection_errors(rig):
            env = gym.make("suction_gym/BlockTiltReal-v0", config=rig, overrides=overrides)
        try:
            with explained_connection_errors(rig):
                run = RealRigCalibration(env, plan, RealRigProcedure(seal_signal=args.seal_signal))
                try:
                    dataset = run.collect(args.out, progress=not args.no_progress)
                except CalibrationAborted as error:  # the rig's state, not a bug: one line, the journal kept
                    raise UsageError(f"calibration stopped: {error}") from error
                except KeyboardInterrupt:  # the env has held and shut the rig down
                    print(f"calibrate: interrupted; the samples so far are in {journal_path(args.out)}: run the "
                          "same command to resume", file=sys.stderr)
                    return 130
        finally:
            env.close()
    finally:
        if twin is not None:
            twin.stop()
    meta = dataset.metadata
    print(f"wrote {len(dataset)} samples to {args.out}: {meta['n_attempts']} attempts, {meta['n_discarded_slip']} "
          f"slips, {meta['n_discarded_seal']} seal losses, {meta['n_discarded_fault']} safety faults "
          f"(rig {meta['rig']}, config {meta['config_hash']})")
    return 0


def cli(argv: Sequence[str] | None = None) -> int:
    """The ``suction-gym-calibrate`` entry point: :func:`main`, a user error as one line and exit status 2."""
    return run(main, argv)
