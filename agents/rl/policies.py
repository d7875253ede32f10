"""Residual-RL policies and the critic burn-in (Silver et al. 2018, Residual Policy Learning).

The ``ZeroInit*`` policies are the SB3 MLP policies with the actor's last layer set to
zero (weights and bias), so the untrained actor outputs exactly zero whatever its input:
SAC's squashed Gaussian has mean 0 and ``tanh(0) = 0``, TD3's deterministic actor
``tanh(0) = 0``, PPO's Gaussian mean 0. With deterministic actions the residual agent
is then exactly its base agent. Gradients still reach the zeroed layer (its input is
not zero), so learning starts from there.

:class:`CriticBurnIn` trains the critic alone on base-policy transitions before the
actor learns, so the actor's first updates follow a critic that already knows the
base agent's returns instead of a random one.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.sac.policies import Actor as SACActor
from stable_baselines3.sac.policies import SACPolicy
from stable_baselines3.td3.policies import Actor as TD3Actor
from stable_baselines3.td3.policies import TD3Policy
from torch import nn


def _last_linear(module: nn.Module) -> nn.Linear:
    linears = [m for m in module.modules() if isinstance(m, nn.Linear)]
    if not linears:
        raise ValueError(f"no Linear layer in {module}")
    return linears[-1]


def zero_linear(layer: nn.Linear, bias: float = 0.0) -> None:
    """Set a layer's weights to zero and its bias to ``bias``, in place."""
    with th.no_grad():
        layer.weight.zero_()
        if layer.bias is not None:
            layer.bias.fill_(bias)


class ZeroInitSACPolicy(SACPolicy):
    """SAC's MLP policy with a zero mean layer: the untrained actor's mean is exactly 0.

    Args:
        initial_log_std: if set (and gSDE is off), the log-std layer is zeroed too and
            its bias set to this, so exploration starts at ``std = exp(initial_log_std)``
            before the squashing, the same for every state.
        *args, **kwargs: as :class:`~stable_baselines3.sac.policies.SACPolicy`.
    """

    def __init__(self, *args: Any, initial_log_std: float | None = None, **kwargs: Any) -> None:
        self.initial_log_std = initial_log_std
        super().__init__(*args, **kwargs)

    def make_actor(self, features_extractor: Any = None) -> SACActor:
        actor = super().make_actor(features_extractor)
        zero_linear(actor.mu)
        if self.initial_log_std is not None and isinstance(actor.log_std, nn.Linear):
            zero_linear(actor.log_std, self.initial_log_std)
        return actor

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["initial_log_std"] = self.initial_log_std
        return data


class ZeroInitTD3Policy(TD3Policy):
    """TD3's MLP policy with the actor's (and so its target's) last layer zeroed."""

    def make_actor(self, features_extractor: Any = None) -> TD3Actor:
        actor = super().make_actor(features_extractor)
        zero_linear(_last_linear(actor.mu))
        return actor


class ZeroInitActorCriticPolicy(ActorCriticPolicy):
    """PPO's MLP policy with a zero action (mean) layer; the value head is left as is."""

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        zero_linear(_last_linear(self.action_net))


#: ``policy:`` names of the training configs, per algorithm, besides SB3's own.
ZERO_INIT_POLICIES: dict[str, type] = {
    "sac": ZeroInitSACPolicy,
    "td3": ZeroInitTD3Policy,
    "ppo": ZeroInitActorCriticPolicy,
}


def zero_init_policy(algo: str) -> type:
    """The zero-initialised policy class for ``algo`` ("sac", "td3" or "ppo")."""
    if algo not in ZERO_INIT_POLICIES:
        raise ValueError(f"no zero-initialised policy for algo {algo!r}; known: {sorted(ZERO_INIT_POLICIES)}")
    return ZERO_INIT_POLICIES[algo]


class _FrozenOptimizer:
    """An optimizer whose ``step`` does nothing; everything else is the wrapped one's.

    Learning-rate updates and ``state_dict`` (for saving) go through to the real
    optimizer, which gathers no state while frozen (Adam's moments start afresh).
    """

    def __init__(self, optimizer: th.optim.Optimizer) -> None:
        self.optimizer = optimizer

    def step(self, closure: Any = None) -> None:
        return None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.optimizer, name)


class CriticBurnIn(BaseCallback):
    """For the first ``burn_in_steps`` env steps, train only the critic, on base-policy transitions.

    The actor's optimizer (and SAC's entropy-coefficient optimizer) does not step; the
    critic learns as usual from ``learning_starts`` on. What the environments execute:

    - ``explore=False``: the base action alone. The residual environments
      (:class:`~agents.rl.residual.ResidualWrapper`, through ``env_method("set_base_only")``)
      ignore the residual, and the replay buffer records the zero residual for those
      steps (so each transition says what was done, also in the algorithm's random
      warm-up before ``learning_starts``). The critic then sees a single action per
      state and its action gradient is extrapolation.
    - ``explore=True``: the base action plus the untrained (zero-mean) residual's
      exploration, as the algorithm samples it (uniform before ``learning_starts``):
      the behaviour is still the base agent's, with the critic also learning how the
      return changes around it.

    Off-policy algorithms only (SAC, TD3): PPO's policy and value share one loss and
    one optimizer.

    Args:
        burn_in_steps: total env steps (over all envs) of the burn-in.
        explore: keep the residual's exploration during the burn-in (see above).
        verbose: 1 prints when the burn-in starts and ends.
    """

    def __init__(self, burn_in_steps: int, explore: bool = False, verbose: int = 0) -> None:
        super().__init__(verbose)
        if burn_in_steps < 0:
            raise ValueError(f"burn_in_steps must be >= 0, got {burn_in_steps}")
        self.burn_in_steps = int(burn_in_steps)
        self.explore = bool(explore)
        self.active = False
        self._frozen: list[tuple[Any, str]] = []

    def _optimizer_owners(self) -> list[tuple[Any, str]]:
        model = self.model
        owners: list[tuple[Any, str]] = [(model.actor, "optimizer")]  # type: ignore[attr-defined]
        if getattr(model, "ent_coef_optimizer", None) is not None:
            owners.append((model, "ent_coef_optimizer"))
        return owners

    def _set_base_only(self, value: bool) -> None:
        try:
            self.training_env.env_method("set_base_only", value)
        except AttributeError as error:
            raise TypeError("CriticBurnIn needs residual environments (agents.rl.residual.ResidualWrapper); "
                            f"the training env has no set_base_only: {error}") from error

    def _start(self) -> None:
        if not self.explore:
            self._set_base_only(True)
        for owner, name in self._optimizer_owners():
            setattr(owner, name, _FrozenOptimizer(getattr(owner, name)))
            self._frozen.append((owner, name))
        self.active = True
        if self.verbose:
            print(f"critic burn-in: actor frozen until step {self.burn_in_steps} (explore={self.explore})")

    def _stop(self) -> None:
        for owner, name in self._frozen:
            setattr(owner, name, getattr(owner, name).optimizer)
        self._frozen = []
        if not self.explore:
            self._set_base_only(False)
        self.active = False
        if self.verbose:
            print(f"critic burn-in done at step {self.num_timesteps}: the actor learns")

    def _init_callback(self) -> None:
        if not isinstance(self.model, OffPolicyAlgorithm):
            raise TypeError(f"CriticBurnIn is for off-policy algorithms (SAC, TD3), got {type(self.model).__name__}")

    def _on_training_start(self) -> None:
        if self.model.num_timesteps < self.burn_in_steps:
            self._start()

    def _on_step(self) -> bool:
        if not self.active:
            return True
        if not self.explore:
            # the step just taken executed the base action: store the zero residual with it
            buffer_actions = self.locals["buffer_actions"]
            buffer_actions[...] = self.model.policy.scale_action(np.zeros_like(buffer_actions))
        self.logger.record("train/burn_in", 1.0)
        if self.num_timesteps >= self.burn_in_steps:
            self._stop()
        return True

    def _on_training_end(self) -> None:
        if self.active:
            self._stop()


def actor_is_zero(model: BaseAlgorithm) -> bool:
    """Whether the model's actor still has its zero last layer (an untrained residual)."""
    policy = model.policy
    if isinstance(policy, SACPolicy):
        layer = policy.actor.mu
    elif isinstance(policy, TD3Policy):
        layer = _last_linear(policy.actor.mu)
    elif isinstance(policy, ActorCriticPolicy):
        layer = _last_linear(policy.action_net)
    else:
        raise TypeError(f"unsupported policy {type(policy).__name__}")
    return bool(th.all(layer.weight == 0) and (layer.bias is None or th.all(layer.bias == 0)))
