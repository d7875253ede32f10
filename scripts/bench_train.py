"""Residual-SAC training throughput: one env against several subprocess envs, in one run.

Trains the RL study's residual SAC (``configs/train/residual_sac.yaml`` with the study's
network, batch and distribution) for ``--steps`` env steps in each setting and prints
the env steps per wall-clock second after ``learning_starts`` (when every step also
trains), with the gradient steps per env step that decide sample efficiency:

- ``n_envs 1, train_freq 1, gradient_steps 1``: today's setting (the baseline);
- ``n_envs N (subprocess envs, each with its own base agent), train_freq 1,
  gradient_steps N``: the same one gradient step per env step, the envs and base
  agents stepping in parallel;
- ``n_envs 1, train_freq 4, gradient_steps 4``: the same ratio in fewer, larger rounds.

    python scripts/bench_train.py [--steps 1500] [--n-envs 2] [--base qp] [--record docs/rl_study_raw]
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from agents.experiments.rl_study import record_measurement, study_config, study_settings
from agents.rl.train import train


class _Clock(BaseCallback):
    """The wall time and env steps from the first step past ``start`` to the end of training."""

    def __init__(self, start: int) -> None:
        super().__init__()
        self.start = start
        self.t0: float | None = None
        self.steps0 = 0
        self.elapsed, self.steps = 0.0, 0

    def _on_step(self) -> bool:
        if self.t0 is None and self.num_timesteps >= self.start:
            self.t0, self.steps0 = time.perf_counter(), self.num_timesteps
        return True

    def _on_training_end(self) -> None:
        if self.t0 is not None:
            self.elapsed, self.steps = time.perf_counter() - self.t0, self.num_timesteps - self.steps0


def measure(settings: dict[str, Any], steps: int, folder: Path, name: str) -> float:
    """Env steps per second of one residual-SAC run of ``settings`` after learning starts."""
    config = study_config("residual", 0, {**settings, "residual_steps": steps})
    clock = _Clock(settings["learning_starts"])
    train(config, folder / name, progress=False, callbacks=[clock])
    return clock.steps / clock.elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=1500, help="env steps per setting")
    parser.add_argument("--n-envs", type=int, default=2)
    parser.add_argument("--base", default="qp", choices=["qp", "scripted"])
    parser.add_argument("--record", default=None, metavar="RAW_DIR",
                        help="also record the figures for the RL study's page (e.g. docs/rl_study_raw)")
    args = parser.parse_args()
    import torch as th

    th.set_num_threads(1)
    n = args.n_envs
    variants = [("n_envs 1, train_freq 1, gradient_steps 1 (baseline)", {}),
                (f"n_envs {n} (subprocess), train_freq 1, gradient_steps {n}", {"n_envs": n, "gradient_steps": n}),
                ("n_envs 1, train_freq 4, gradient_steps 4", {"train_freq": 4, "gradient_steps": 4})]
    rates = []
    with tempfile.TemporaryDirectory() as folder:
        for index, (label, extra) in enumerate(variants):
            settings = study_settings(base=args.base, learning_starts=500, burn_in_steps=500, **extra)
            rates.append(measure(settings, args.steps, Path(folder), f"run{index}"))
            print(f"{label}: {rates[-1]:.1f} env steps/s", flush=True)
    lines = [f"- {label}: **{rate:.0f}** env steps/s ({rate / rates[0]:.2f}x the baseline)"
             for (label, _), rate in zip(variants, rates, strict=True)]
    lines.append(f"- All at one gradient step per env step (batch 128, net [64, 64]), base `{args.base}`, "
                 f"{args.steps} env steps each, timed after learning_starts 500; load average "
                 f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores.")
    print("\n".join(lines))
    if args.record:
        command = "python scripts/bench_train.py " + shlex.join(sys.argv[1:])
        path = record_measurement(args.record, "train_throughput", "Training throughput", command, lines)
        print(f"recorded in {path}")


if __name__ == "__main__":
    main()
