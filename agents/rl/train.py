"""Training runs of SB3 agents (SAC, TD3, PPO; pure or residual) on the block-tilt task.

A run is described by a YAML config in the shape rl-baselines3-zoo users know (``algo``,
``policy``, ``n_timesteps``, ``n_envs``, ``normalize``, ``policy_kwargs``,
``hyperparams``, plus ``env`` kwargs and domain-randomisation ranges, an optional
``residual`` section, evaluation and checkpoint settings), loaded into the frozen
dataclass :class:`TrainConfig`, which refuses unknown keys by name; the algorithm's
``hyperparams`` and the policy's ``policy_kwargs`` are checked by name against the SB3
signatures too. :func:`train` writes a run folder::

    RUN/config.yaml                    the resolved config
    RUN/state.json                     the latest saved model and its step count (for --resume)
    RUN/logs/                          progress CSV and TensorBoard event files (if tensorboard is installed)
    RUN/monitor/                       Monitor CSVs: return, length, success of each training episode
    RUN/checkpoints/ckpt_<N>.zip       every checkpoint_freq steps (+ _vecnormalize.pkl; with
                                       save_replay_buffer, the latest checkpoint's _replay_buffer.pkl)
    RUN/best/best_model.zip            best mean return of the EvalCallback (+ _vecnormalize.pkl)
    RUN/eval/evaluations.npz           the EvalCallback's history (returns, lengths, successes)
    RUN/final_model.zip                the model at the end (+ _vecnormalize.pkl; with
                                       save_replay_buffer, _replay_buffer.pkl)

A model ``X.zip`` keeps its VecNormalize statistics in ``X_vecnormalize.pkl``. An
off-policy run's replay buffer (SAC, TD3) is as large as ``buffer_size`` transitions
(tens of MB at the shipped sizes), so it is saved only when asked; resuming a run
without it continues with an empty buffer.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import inspect
import json
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import CSVOutputFormat, Logger, TensorBoardOutputFormat
from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecNormalize
from torch import nn
from tqdm import tqdm

import suction_gym  # noqa: F401  (registers the environments)
from agents.rl.gate import make_gate
from agents.rl.mixture import NominalMixture
from agents.rl.policies import CriticBurnIn, zero_init_policy
from agents.rl.residual import DEFAULT_BASE, ResidualWrapper, check_target, make_base_agent
from suction_gym.config import ConfigError, from_dict, load_yaml

ALGOS: dict[str, type[BaseAlgorithm]] = {"sac": SAC, "td3": TD3, "ppo": PPO}
#: The config's policy name for the zero-initialised actor (agents.rl.policies).
ZERO_INIT_POLICY = "ZeroInitMlpPolicy"
ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}
#: Algorithm arguments that the config sets elsewhere (not through ``hyperparams``).
_RESERVED = {"self", "policy", "env", "policy_kwargs", "seed", "device", "tensorboard_log", "verbose",
             "action_noise", "_init_setup_model"}


# ---------------------------------------------------------------------- config
@dataclass(frozen=True)
class EnvConfig:
    """The environment: Gymnasium id, its keyword arguments, domain-randomisation ranges.

    Attributes:
        id: Gymnasium id.
        kwargs: keyword arguments of ``gymnasium.make`` (task, finger_offset, ...).
        randomize: ``{perturbation key: [low, high]}``, drawn per episode.
        nominal_fraction: share of training episodes on the nominal task (no
            randomisation) mixed into the distribution (:class:`agents.rl.mixture.NominalMixture`).
    """

    id: str = "suction_gym/BlockTilt-v0"
    kwargs: dict[str, Any] = field(default_factory=dict)
    randomize: dict[str, Any] = field(default_factory=dict)
    nominal_fraction: float = 0.0


@dataclass(frozen=True)
class NormalizeConfig:
    """VecNormalize settings (``normalize: true`` in the YAML means obs and reward)."""

    norm_obs: bool = False
    norm_reward: bool = False
    clip_obs: float = 10.0
    clip_reward: float = 10.0

    @property
    def enabled(self) -> bool:
        return self.norm_obs or self.norm_reward


@dataclass(frozen=True)
class ResidualConfig:
    """Residual RL: base agent, residual scale, critic burn-in (see agents.rl.residual).

    Attributes:
        base: base agent name, "qp" (the paper's agent) or "scripted".
        alpha: residual scale, in units of the action range (0.1-0.3).
        burn_in_steps: env steps of base-policy transitions with only the critic
            learning (off-policy algorithms; 0 turns it off).
        burn_in_explore: during the burn-in execute the base action plus the untrained
            residual's exploration (True) or the base action alone (False); see
            :class:`~agents.rl.policies.CriticBurnIn`.
        base_kwargs: keyword arguments of the base agent's constructor.
        gate: a gate on the residual from the base agent's confidence (:mod:`agents.rl.gate`:
            ``kind``, ``open_on``, ``while_reference``), or None: the residual acts at every step.
        target: "action" (the residual corrects the base action) or "reference" (it shifts the
            reference tilt the base agent is given by ``alpha`` x 0.1 rad; no gate): see
            :mod:`agents.rl.residual`.
    """

    base: str = DEFAULT_BASE
    alpha: float = 0.2
    burn_in_steps: int = 0
    burn_in_explore: bool = False
    base_kwargs: dict[str, Any] = field(default_factory=dict)
    gate: dict[str, Any] | None = None
    target: str = "action"


@dataclass(frozen=True)
class ActionNoiseConfig:
    """Exploration noise added to the action (TD3): ``normal`` or ``ornstein-uhlenbeck``."""

    type: str = "normal"
    std: float = 0.1


@dataclass(frozen=True)
class EvalConfig:
    """The EvalCallback: every ``freq`` env steps, ``n_episodes`` deterministic episodes.

    ``randomize`` None evaluates on the training distribution; ``{}`` on the nominal task.
    ``freq`` 0 turns evaluation (and so the best model) off.
    """

    freq: int = 5000
    n_episodes: int = 5
    deterministic: bool = True
    randomize: dict[str, Any] | None = None


@dataclass(frozen=True)
class TrainConfig:
    """One training run (see the module docstring and ``configs/train/*.yaml``).

    Attributes:
        algo: "sac", "td3" or "ppo".
        n_timesteps: total env steps (over all envs).
        policy: SB3 policy name ("MlpPolicy") or "ZeroInitMlpPolicy" (actor's last layer zero).
        n_envs: parallel environments.
        vec_env: "dummy" (one process) or "subproc".
        seed: seeds the algorithm (torch, numpy, action space) and the envs (seed + rank);
            the evaluation env gets seed + 10000.
        device: torch device.
        torch_threads: ``torch.set_num_threads`` (1 is faster here for small networks).
        normalize: VecNormalize settings.
        policy_kwargs: the policy's keyword arguments (``activation_fn`` by name).
        hyperparams: the algorithm's keyword arguments (``lin_<x>`` is a linear schedule
            from x to 0, as in the zoo).
        action_noise: exploration noise, or None.
        env: the environment.
        residual: residual RL settings, or None for pure RL.
        eval: the EvalCallback.
        checkpoint_freq: env steps between checkpoints (0: none).
        log_interval: episodes (off-policy) or rollouts (PPO) between log lines.
    """

    algo: str
    n_timesteps: int
    policy: str = "MlpPolicy"
    n_envs: int = 1
    vec_env: str = "dummy"
    seed: int = 0
    device: str = "cpu"
    torch_threads: int = 1
    normalize: NormalizeConfig = field(default_factory=NormalizeConfig)
    policy_kwargs: dict[str, Any] = field(default_factory=dict)
    hyperparams: dict[str, Any] = field(default_factory=dict)
    action_noise: ActionNoiseConfig | None = None
    env: EnvConfig = field(default_factory=EnvConfig)
    residual: ResidualConfig | None = None
    eval: EvalConfig = field(default_factory=EvalConfig)
    checkpoint_freq: int = 10000
    log_interval: int = 10

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ConfigError(f"config.algo: unknown algorithm {self.algo!r}; known: {sorted(ALGOS)}")
        if self.n_timesteps < 0 or self.n_envs < 1:
            raise ConfigError(f"config: need n_timesteps >= 0 and n_envs >= 1, got {self.n_timesteps}, {self.n_envs}")
        if self.vec_env not in ("dummy", "subproc"):
            raise ConfigError(f"config.vec_env must be 'dummy' or 'subproc', got {self.vec_env!r}")
        if not 0.0 <= self.env.nominal_fraction < 1.0:
            raise ConfigError(f"config.env.nominal_fraction must be in [0, 1), got {self.env.nominal_fraction}")
        if self.action_noise is not None and self.action_noise.type not in ("normal", "ornstein-uhlenbeck"):
            raise ConfigError(f"config.action_noise.type must be 'normal' or 'ornstein-uhlenbeck', "
                              f"got {self.action_noise.type!r}")
        if self.residual is not None:
            if not 0.0 < self.residual.alpha <= 1.0:
                raise ConfigError(f"config.residual.alpha must be in (0, 1], got {self.residual.alpha}")
            if self.residual.burn_in_steps and self.algo == "ppo":
                raise ConfigError("config.residual.burn_in_steps: the critic burn-in is for SAC and TD3, not PPO")
            try:
                make_gate(self.residual.gate)
            except (TypeError, ValueError) as error:
                raise ConfigError(f"config.residual.gate: {error}") from error
            try:
                check_target(self.residual.target, self.residual.gate)
            except ValueError as error:
                raise ConfigError(f"config.residual.target: {error}") from error
        algo_cls = ALGOS[self.algo]
        _check_kwargs(self.hyperparams, _accepted_kwargs(algo_cls) - _RESERVED, "config.hyperparams",
                      f"{algo_cls.__name__}")
        _check_kwargs(self.policy_kwargs, _accepted_kwargs(policy_class(self.algo, self.policy)) - _RESERVED,
                      "config.policy_kwargs", f"{self.algo} {self.policy}")
        if "activation_fn" in self.policy_kwargs and self.policy_kwargs["activation_fn"] not in ACTIVATIONS:
            raise ConfigError(f"config.policy_kwargs.activation_fn: unknown {self.policy_kwargs['activation_fn']!r}; "
                              f"known: {sorted(ACTIVATIONS)}")

    def to_dict(self) -> dict[str, Any]:
        """Plain data, as written to the run's ``config.yaml``."""
        return dataclasses.asdict(self)


def _accepted_kwargs(cls: type) -> set[str]:
    """Keyword names the constructor of ``cls`` accepts, following ``**kwargs`` up the MRO."""
    names: set[str] = set()
    for klass in cls.__mro__:
        if "__init__" not in vars(klass):
            continue
        params = inspect.signature(klass.__init__).parameters.values()
        names |= {p.name for p in params if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}
        if not any(p.kind == p.VAR_KEYWORD for p in params):
            break
    return names


def _check_kwargs(given: Mapping[str, Any], accepted: set[str], where: str, owner: str) -> None:
    unknown = sorted(set(given) - accepted)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown} for {owner}; known keys are {sorted(accepted)}")


def policy_class(algo: str, policy: str) -> type:
    """The policy class of a config's ``algo`` and ``policy`` name."""
    if policy == ZERO_INIT_POLICY:
        return zero_init_policy(algo)
    aliases = ALGOS[algo].policy_aliases
    if policy not in aliases:
        raise ConfigError(f"config.policy: unknown policy {policy!r} for {algo}; "
                          f"known: {sorted(aliases) + [ZERO_INIT_POLICY]}")
    return aliases[policy]


def train_config_from_dict(data: Mapping[str, Any], where: str = "config") -> TrainConfig:
    """A :class:`TrainConfig` from plain data (``normalize: true/false`` allowed)."""
    data = dict(data)
    if isinstance(data.get("normalize"), bool):
        flag = data["normalize"]
        data["normalize"] = {"norm_obs": flag, "norm_reward": flag}
    return from_dict(TrainConfig, data, where)


def load_train_config(path: str | Path, overrides: Mapping[str, Any] | None = None) -> TrainConfig:
    """Read a training config YAML, with top-level ``overrides`` (e.g. n_timesteps, seed)."""
    data = load_yaml(path)
    data.update(overrides or {})
    return train_config_from_dict(data, where=str(path))


# ---------------------------------------------------------------------- building
def _schedule(value: Any) -> Any:
    """``"lin_3e-4"`` to a linear schedule from 3e-4 to 0 (the zoo's notation)."""
    if isinstance(value, str) and value.startswith("lin_"):
        return LinearSchedule(float(value[4:]), 0.0, 1.0)
    return value


def _algo_kwargs(config: TrainConfig, n_actions: int) -> dict[str, Any]:
    kwargs = {key: _schedule(value) for key, value in config.hyperparams.items()}
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    policy_kwargs = dict(config.policy_kwargs)
    if "activation_fn" in policy_kwargs:
        policy_kwargs["activation_fn"] = ACTIVATIONS[policy_kwargs["activation_fn"]]
    kwargs["policy_kwargs"] = policy_kwargs
    noise = config.action_noise
    if noise is not None:
        mean, sigma = np.zeros(n_actions), noise.std * np.ones(n_actions)
        kwargs["action_noise"] = (NormalActionNoise(mean, sigma) if noise.type == "normal"
                                  else OrnsteinUhlenbeckActionNoise(mean, sigma))
    return kwargs


def make_env(config: TrainConfig, randomize: Mapping[str, Any] | None = None) -> gym.Env:
    """One environment of the run: the task (with ``randomize``), residual-wrapped if residual.

    A training env (``randomize`` None) with ``env.nominal_fraction`` > 0 mixes nominal
    episodes into the distribution (:class:`~agents.rl.mixture.NominalMixture`).
    """
    kwargs = dict(config.env.kwargs)
    ranges = config.env.randomize if randomize is None else randomize
    if ranges:
        kwargs["randomize"] = dict(ranges)
    env = gym.make(config.env.id, **kwargs)
    if randomize is None and ranges and config.env.nominal_fraction > 0.0:
        env = NominalMixture(env, gym.make(config.env.id, **config.env.kwargs), config.env.nominal_fraction)
    if config.residual is not None:
        base = make_base_agent(config.residual.base, **config.residual.base_kwargs)
        env = ResidualWrapper(env, base, alpha=config.residual.alpha, gate=make_gate(config.residual.gate),
                              target=config.residual.target)
    return env


def make_vec(config: TrainConfig, seed: int, n_envs: int, monitor_dir: Path | None = None,
             randomize: Mapping[str, Any] | None = None) -> VecEnv:
    """The vectorised, Monitor-wrapped environments (not yet normalised)."""
    vec_cls = SubprocVecEnv if config.vec_env == "subproc" and n_envs > 1 else DummyVecEnv
    return make_vec_env(lambda: make_env(config, randomize), n_envs=n_envs, seed=seed, vec_env_cls=vec_cls,
                        monitor_dir=str(monitor_dir) if monitor_dir else None,
                        monitor_kwargs={"info_keywords": ("is_success",)})


def _normalized(venv: VecEnv, config: TrainConfig, training: bool, stats: Path | None = None) -> VecEnv:
    if not config.normalize.enabled:
        return venv
    if stats is not None:
        env = VecNormalize.load(str(stats), venv)
        env.training = training
    else:
        gamma = float(config.hyperparams.get("gamma", 0.99))
        n = config.normalize
        env = VecNormalize(venv, training=training, norm_obs=n.norm_obs, norm_reward=n.norm_reward,
                           clip_obs=n.clip_obs, clip_reward=n.clip_reward, gamma=gamma)
    if not training:
        env.norm_reward = False
    return env


def vecnormalize_path(model_path: str | Path) -> Path:
    """Where the VecNormalize statistics of the model ``X.zip`` are: ``X_vecnormalize.pkl``."""
    path = Path(model_path)
    return path.with_name(path.name.removesuffix(".zip") + "_vecnormalize.pkl")


def replay_buffer_path(model_path: str | Path) -> Path:
    """Where the replay buffer of the model ``X.zip`` is: ``X_replay_buffer.pkl``."""
    path = Path(model_path)
    return path.with_name(path.name.removesuffix(".zip") + "_replay_buffer.pkl")


def save_run_model(model: BaseAlgorithm, path: Path, replay_buffer: bool = False) -> None:
    """Save ``model`` as ``path`` (.zip) with its VecNormalize statistics and, if asked, its replay buffer."""
    path.parent.mkdir(parents=True, exist_ok=True)
    model.save(str(path))
    vecnorm = model.get_vec_normalize_env()
    if vecnorm is not None:
        vecnorm.save(str(vecnormalize_path(path)))
    if replay_buffer and isinstance(model, OffPolicyAlgorithm):
        model.save_replay_buffer(str(replay_buffer_path(path)))


# ---------------------------------------------------------------------- callbacks
class TqdmCallback(BaseCallback):
    """A tqdm progress bar over env steps (SB3's ``progress_bar=True`` needs rich; this needs tqdm only).

    Shows the latest evaluation's mean return and success rate when an EvalCallback is given.
    """

    def __init__(self, total: int, initial: int = 0, evaluation: EvalCallback | None = None,
                 desc: str = "train") -> None:
        super().__init__()
        self.total, self.initial, self.evaluation, self.desc = total, initial, evaluation, desc
        self.bar: tqdm | None = None
        self._shown = initial

    def _on_training_start(self) -> None:
        # no bar when stderr is a file or a pipe: a log gets no wall of carriage returns
        self.bar = tqdm(total=self.total, initial=self.initial, desc=self.desc, unit="step", dynamic_ncols=True,
                        disable=None)

    def _on_step(self) -> bool:
        assert self.bar is not None
        self.bar.update(self.num_timesteps - self._shown)
        self._shown = self.num_timesteps
        ev = self.evaluation
        if ev is not None and ev.n_calls % max(ev.eval_freq, 1) == 0 and ev.evaluations_timesteps:
            postfix = {"eval_return": f"{ev.last_mean_reward:.1f}"}
            if ev.evaluations_successes:
                postfix["eval_success"] = f"{np.mean(ev.evaluations_successes[-1]):.0%}"
            self.bar.set_postfix(postfix, refresh=False)
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


class CheckpointCallback(BaseCallback):
    """Every ``freq`` env steps save ``ckpt_<N>.zip`` (+ VecNormalize), ``state.json`` and, if asked, the replay buffer.

    Only the latest checkpoint keeps a replay buffer.
    """

    def __init__(self, run_dir: Path, freq: int, replay_buffer: bool = False) -> None:
        super().__init__()
        self.run_dir, self.freq, self.replay_buffer = run_dir, freq, replay_buffer
        self._last = 0

    def _on_training_start(self) -> None:
        self._last = self.num_timesteps - self.num_timesteps % self.freq

    def _on_step(self) -> bool:
        if self.num_timesteps - self._last >= self.freq:
            self._last = self.num_timesteps - self.num_timesteps % self.freq
            folder = self.run_dir / "checkpoints"
            path = folder / f"ckpt_{self.num_timesteps}.zip"
            for old in folder.glob("ckpt_*_replay_buffer.pkl"):
                old.unlink()
            save_run_model(self.model, path, replay_buffer=self.replay_buffer)
            write_state(self.run_dir, path, self.num_timesteps)
        return True


class SaveVecNormalizeOnBest(BaseCallback):
    """Called by the EvalCallback on a new best model: save the statistics beside it."""

    def __init__(self, best_model: Path) -> None:
        super().__init__()
        self.best_model = best_model

    def _on_step(self) -> bool:
        vecnorm = self.model.get_vec_normalize_env()
        if vecnorm is not None:
            vecnorm.save(str(vecnormalize_path(self.best_model)))
        return True


def write_state(run_dir: Path, model_path: Path, num_timesteps: int) -> None:
    """Record the latest saved model (relative to the run folder) for ``--resume``."""
    state = {"model": str(model_path.relative_to(run_dir)), "num_timesteps": int(num_timesteps)}
    (run_dir / "state.json").write_text(json.dumps(state, indent=2) + "\n")


def _restore_evaluations(callback: EvalCallback, path: Path) -> None:
    """Continue the EvalCallback's history (and its best return) from a previous run."""
    if not path.is_file():
        return
    data = np.load(path)
    callback.evaluations_timesteps = data["timesteps"].tolist()
    callback.evaluations_results = data["results"].tolist()
    callback.evaluations_length = data["ep_lengths"].tolist()
    if "successes" in data:
        callback.evaluations_successes = data["successes"].tolist()
    if len(callback.evaluations_results):
        callback.best_mean_reward = float(np.max(np.mean(data["results"], axis=1)))


def _logger(run_dir: Path, start: int) -> Logger:
    folder = run_dir / "logs"
    folder.mkdir(parents=True, exist_ok=True)
    formats: list[Any] = [CSVOutputFormat(str(folder / f"progress_{start}.csv"))]
    if tensorboard_available():
        formats.append(TensorBoardOutputFormat(str(folder)))
    return Logger(str(folder), formats)


def tensorboard_available() -> bool:
    """Whether the ``tensorboard`` package is installed (torch's SummaryWriter needs it)."""
    return importlib.util.find_spec("tensorboard") is not None


# ---------------------------------------------------------------------- run
def _config_diff(a: Mapping[str, Any], b: Mapping[str, Any], prefix: str = "") -> list[str]:
    keys = []
    for key in sorted(set(a) | set(b)):
        x, y = a.get(key), b.get(key)
        if isinstance(x, Mapping) and isinstance(y, Mapping):
            keys += _config_diff(x, y, f"{prefix}{key}.")
        elif x != y:
            keys.append(f"{prefix}{key}")
    return keys


def _plain(data: Any) -> Any:
    """YAML round trip (tuples to lists), so a loaded config compares equal to a fresh one."""
    return yaml.safe_load(yaml.safe_dump(data))


def build_model(config: TrainConfig, env: VecEnv) -> BaseAlgorithm:
    """A fresh SB3 model for ``config`` on ``env``."""
    algo_cls = ALGOS[config.algo]
    kwargs = _algo_kwargs(config, int(np.prod(env.action_space.shape)))
    model = algo_cls(policy_class(config.algo, config.policy), env, seed=config.seed, device=config.device,
                     verbose=0, **kwargs)
    # SB3's own default logger makes a /tmp/SB3-<date> folder for every model; train() sets a run's logger
    model.set_logger(Logger(None, []))
    return model


def train(
    config: TrainConfig,
    run_dir: str | Path,
    resume: bool = False,
    progress: bool = True,
    callbacks: Sequence[BaseCallback] = (),
    save_replay_buffer: bool = False,
) -> BaseAlgorithm:
    """Train ``config`` into ``run_dir`` (see the module docstring); returns the final model.

    Args:
        config: the run.
        run_dir: the run folder; must be empty of a previous run unless ``resume``.
        resume: continue from the run's latest saved model (``state.json``), with its
            VecNormalize statistics and replay buffer, up to ``config.n_timesteps``.
            The config must equal the saved one except for ``n_timesteps``.
        progress: show a progress bar.
        callbacks: extra SB3 callbacks (e.g. a study's evaluation).
        save_replay_buffer: save an off-policy run's replay buffer with the latest
            checkpoint and the final model, so that ``resume`` continues with it.
    """
    th.set_num_threads(config.torch_threads)
    run_dir = Path(run_dir)
    config_file = run_dir / "config.yaml"
    state_file = run_dir / "state.json"
    start_model: Path | None = None
    if resume:
        if not config_file.is_file():
            raise FileNotFoundError(f"--resume: no run in {run_dir} (no config.yaml)")
        saved = load_yaml(config_file)
        differ = [k for k in _config_diff(saved, _plain(config.to_dict())) if k != "n_timesteps"]
        if differ:
            raise ConfigError(f"--resume: the config differs from the run's {config_file} in {differ}")
        if state_file.is_file():
            start_model = run_dir / json.loads(state_file.read_text())["model"]
    elif config_file.exists() or state_file.exists():
        raise FileExistsError(f"{run_dir} holds a run already: pass --resume or another --out")
    run_dir.mkdir(parents=True, exist_ok=True)
    config_file.write_text(yaml.safe_dump(_plain(config.to_dict()), sort_keys=False))

    algo_cls = ALGOS[config.algo]
    venv = make_vec(config, config.seed, config.n_envs, run_dir / "monitor")
    if start_model is not None:
        stats = vecnormalize_path(start_model)
        env = _normalized(venv, config, training=True, stats=stats if stats.is_file() else None)
        model = algo_cls.load(str(start_model), env=env, device=config.device)
        buffer = replay_buffer_path(start_model)
        if isinstance(model, OffPolicyAlgorithm):
            if buffer.is_file():
                model.load_replay_buffer(str(buffer))
            else:
                warnings.warn(f"--resume: {start_model.name} was saved without its replay buffer; continuing with "
                              "an empty one (save it with --save-replay-buffer)", stacklevel=2)
    else:
        env = _normalized(venv, config, training=True)
        model = build_model(config, env)
    start = model.num_timesteps
    model.set_logger(_logger(run_dir, start))

    callback_list: list[BaseCallback] = []
    evaluation: EvalCallback | None = None
    if config.eval.freq > 0:
        eval_venv = make_vec(config, config.seed + 10_000, 1, randomize=config.eval.randomize)
        eval_env = _normalized(eval_venv, config, training=False)
        best = run_dir / "best" / "best_model.zip"
        evaluation = EvalCallback(
            eval_env, n_eval_episodes=config.eval.n_episodes, eval_freq=max(config.eval.freq // config.n_envs, 1),
            deterministic=config.eval.deterministic, best_model_save_path=str(best.parent),
            log_path=str(run_dir / "eval"), callback_on_new_best=SaveVecNormalizeOnBest(best), verbose=0)
        if resume:
            _restore_evaluations(evaluation, run_dir / "eval" / "evaluations.npz")
        callback_list.append(evaluation)
    if config.checkpoint_freq > 0:
        callback_list.append(CheckpointCallback(run_dir, config.checkpoint_freq, save_replay_buffer))
    if config.residual is not None and config.residual.burn_in_steps > 0:
        callback_list.append(CriticBurnIn(config.residual.burn_in_steps, explore=config.residual.burn_in_explore))
    callback_list.extend(callbacks)
    if progress:
        callback_list.append(TqdmCallback(config.n_timesteps, start, evaluation, desc=run_dir.name))

    remaining = config.n_timesteps - start
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=CallbackList(callback_list), log_interval=config.log_interval,
                    reset_num_timesteps=False)
    final = run_dir / "final_model.zip"
    save_run_model(model, final, replay_buffer=save_replay_buffer)
    write_state(run_dir, final, model.num_timesteps)
    model.get_env().close()
    if evaluation is not None:
        evaluation.eval_env.close()
    return model


def default_run_dir(config_path: str | Path, seed: int, root: str | Path = "runs") -> Path:
    """``runs/<config name>_s<seed>``."""
    name = re.sub(r"[^\w.-]+", "_", Path(config_path).stem)
    return Path(root) / f"{name}_s{seed}"

