"""Residual reinforcement learning (Silver et al. 2018, Residual Policy Learning).

:class:`ResidualWrapper` turns the block-tilt environment into the residual agent's
environment: its action is a correction ``a_res`` to a base agent's action ``a_base``
(the paper's QP agent by default), executed as ``clip(a_base + alpha * a_res, -1, 1)``.
The observation is the environment's with ``a_base`` appended, so the residual policy
sees what the base agent is about to do; ``info`` reports the base, residual and
executed actions. The base agent is reset with the environment on every reset and
acts on the raw observation: it knows only what it knows without the wrapper.

With a ``gate`` (:mod:`agents.rl.gate`) the residual acts only where the base agent's own
confidence signals open it: while closed, the executed action is the base action itself
and the episode is the base agent's bit for bit; the observation then ends with the gate (0 or 1).

With ``target="reference"`` the residual corrects the base agent's set-point instead of its
action: one number ``a_res`` shifts the reference tilt the base agent is given by
``alpha * REFERENCE_BOUND * a_res`` (rad) and the base agent's action on that observation is
executed. A closed-loop base undoes an additive action correction at the next step (it
tracks its own estimate of the tilt), so a systematic error in that estimate (a table
higher than believed: the block ends past the target) is out of an action residual's
reach at a small scale, and within a set-point residual's.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from agents.base import Agent
from agents.registry import AGENTS, BASE_AGENTS, AgentUnavailableError, agent_factory
from agents.rl.gate import DegradationGate, make_gate
from suction_gym.spaces import OBS_SLICES

DEFAULT_BASE = "qp"
#: What a residual corrects: the base agent's action, or the reference tilt it is given.
TARGETS = ("action", "reference")
#: A reference residual's shift per unit of ``alpha * a_res``: 0.1 rad (5.7 deg), the action's rotation bound.
REFERENCE_BOUND = 0.1


def make_base_agent(name: str = DEFAULT_BASE, **kwargs: Any) -> Agent:
    """The base agent ``name`` (one of :data:`agents.registry.BASE_AGENTS`), imported only when asked for.

    ``kwargs`` go to the agent's constructor (a residual config's ``base_kwargs``).

    Raises:
        ValueError: for a name that is no base agent, or when the agent's module is not
            importable (the QP agent is missing from this checkout): the message says to
            pass ``base="scripted"`` instead.
    """
    if name not in BASE_AGENTS:
        raise ValueError(f"unknown base agent {name!r}; known base agents: {sorted(BASE_AGENTS)}")
    try:
        factory = agent_factory(name)
    except AgentUnavailableError as error:
        raise ValueError(
            f"base agent {name!r} ({AGENTS[name]}) is not available: {error.__cause__}. "
            f"Use another base, e.g. base: scripted in the residual config or --base scripted."
        ) from error
    return factory(None, **kwargs)


def residual_observation(obs: NDArray[np.floating], base_action: NDArray[np.floating],
                         gate: float | None = None) -> NDArray[np.float64]:
    """The residual policy's input: the observation with the base action (and a gated residual's gate) appended."""
    parts = [np.asarray(obs, dtype=np.float64), np.asarray(base_action, dtype=np.float64)]
    if gate is not None:
        parts.append(np.array([gate], dtype=np.float64))
    return np.concatenate(parts)


def shifted_reference(obs: NDArray[np.floating], shift: float) -> NDArray[np.float64]:
    """The observation with its reference tilt moved by ``shift`` rad (the observation itself for a zero shift)."""
    out = np.array(obs, dtype=np.float64)
    if shift != 0.0:  # bit for bit the base's input when the residual is zero
        out[OBS_SLICES["reference"]] += shift
    return out


def check_target(target: str, gate: Any) -> None:
    """Raise a ValueError for an unknown target or a gated reference residual (not implemented)."""
    if target not in TARGETS:
        raise ValueError(f"residual target must be one of {list(TARGETS)}, got {target!r}")
    if target == "reference" and gate is not None:
        raise ValueError("a reference residual has no gate (the gate is for action residuals)")


def gated_action(base_action: NDArray[np.float32], residual: NDArray[np.floating], alpha: float,
                 gate: float | None) -> NDArray[np.float32]:
    """The executed action: the base action itself where the gate is closed (0), else :func:`combine`."""
    if gate is not None and gate == 0.0:
        return np.array(base_action, dtype=np.float32)
    return combine(base_action, residual, alpha * (1.0 if gate is None else gate))


def combine(base_action: NDArray[np.floating], residual: NDArray[np.floating], alpha: float) -> NDArray[np.float32]:
    """The executed action ``clip(a_base + alpha * a_res, -1, 1)``."""
    action = np.asarray(base_action, dtype=np.float64) + alpha * np.asarray(residual, dtype=np.float64)
    return np.clip(action, -1.0, 1.0).astype(np.float32)


class ResidualWrapper(gym.Wrapper):
    """Act as a residual on top of a base agent.

    Args:
        env: the block-tilt environment (action ``Box(-1, 1, (6,))``).
        base: the base agent, or its name in :data:`agents.registry.BASE_AGENTS`.
        alpha: scale of the residual in units of the action range; 0.1-0.3 keeps the
            residual a correction while leaving room to fix a wrong model.
        gate: a gate (:class:`~agents.rl.gate.DegradationGate`) or its config mapping, or
            None: the residual acts at every step.
        target: "action" (the residual corrects the base action) or "reference" (it shifts
            the reference the base agent is given; no gate; see the module docstring).

    Observation: ``Box((n + 6,))``, the environment's observation then ``a_base`` (then
    the gate, ``Box((n + 7,))``, with a gate).
    Action: ``Box(-1, 1, (6,), float32)``, the residual ``a_res``.
    ``info`` gains ``base_action``, ``residual_action`` and ``action`` (executed) on
    each step (with a gate, ``gate``: the one that decided this step's action), and
    ``base_action`` (for the first step) on reset.

    With ``target="reference"``: observation the environment's, action ``Box(-1, 1, (1,))``,
    the base agent asked in :meth:`step` on the shifted observation; ``info`` gains
    ``reference_shift`` (rad) besides the three actions.

    With :meth:`set_base_only` the residual is ignored (the base agent acts alone):
    the burn-in uses it to collect base-policy transitions.
    """

    def __init__(self, env: gym.Env, base: Agent | str = DEFAULT_BASE, alpha: float = 0.2,
                 gate: DegradationGate | dict[str, Any] | None = None, target: str = "action") -> None:
        super().__init__(env)
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f"alpha must be in (0, 1], got {alpha}")
        check_target(target, gate)
        self.target = target
        space = env.action_space
        if not (isinstance(space, spaces.Box) and np.all(space.low == -1.0) and np.all(space.high == 1.0)):
            raise ValueError(f"the residual wrapper needs a Box(-1, 1) action space, got {space}")
        obs_space = env.observation_space
        assert isinstance(obs_space, spaces.Box) and len(obs_space.shape) == 1, \
            f"the residual wrapper needs a flat Box observation space, got {obs_space}"
        self.base = make_base_agent(base) if isinstance(base, str) else base
        self.alpha = float(alpha)
        self.base_only = False
        self.gate = gate if gate is None or isinstance(gate, DegradationGate) else make_gate(gate)
        n = space.shape[0]
        extra_low, extra_high = -np.ones(n), np.ones(n)
        if self.gate is not None:
            extra_low, extra_high = np.append(extra_low, 0.0), np.append(extra_high, 1.0)
        self.observation_space = spaces.Box(
            low=np.concatenate([obs_space.low, extra_low]).astype(np.float64),
            high=np.concatenate([obs_space.high, extra_high]).astype(np.float64),
            dtype=np.float64,
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=space.shape, dtype=np.float32)
        self._base_action = np.zeros(n, dtype=np.float32)
        self._gate_value: float | None = None
        self._obs = np.zeros(obs_space.shape, dtype=np.float64)
        if target == "reference":
            self.observation_space = obs_space
            self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)

    def set_base_only(self, base_only: bool) -> None:
        """Ignore the residual (True) or add it (False); see the class docstring."""
        self.base_only = bool(base_only)

    def _query_base(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        action = np.asarray(self.base.act(obs), dtype=np.float32)
        if action.shape != self.action_space.shape:
            raise ValueError(f"base agent returned an action of shape {action.shape}, "
                             f"expected {self.action_space.shape}")
        self._base_action = np.clip(action, -1.0, 1.0)
        if self.gate is not None:
            self._gate_value = self.gate.update(obs, getattr(self.base, "info", {}))
        return residual_observation(obs, self._base_action, self._gate_value)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.base.reset(self.env)
        if self.target == "reference":
            self._obs = np.asarray(obs, dtype=np.float64)
            return obs, info
        if self.gate is not None:
            self.gate.reset(self.env)
        augmented = self._query_base(obs)
        info["base_action"] = self._base_action.copy()
        return augmented, info

    def step(self, action: NDArray[np.floating]):
        residual = np.asarray(action, dtype=np.float32)
        if residual.shape != self.action_space.shape:
            raise ValueError(f"residual action must have shape {self.action_space.shape}, got {residual.shape}")
        if not np.all(np.isfinite(residual)):
            raise ValueError(f"residual action must be finite, got {residual.tolist()}")
        if self.target == "reference":
            return self._step_reference(residual)
        base_action = self._base_action.copy()
        gate = self._gate_value
        executed = base_action.copy() if self.base_only else gated_action(base_action, residual, self.alpha, gate)
        obs, reward, terminated, truncated, info = self.env.step(executed)
        info["base_action"] = base_action
        info["residual_action"] = np.zeros_like(residual) if self.base_only else residual
        info["action"] = executed
        if gate is not None:
            info["gate"] = gate
        # also after the last step: the terminal observation is bootstrapped on truncation
        augmented = self._query_base(obs)
        return augmented, reward, terminated, truncated, info

    def _step_reference(self, residual: NDArray[np.float32]):
        """A reference residual's step: the base agent acts on the observation with its reference shifted."""
        if self.base_only:
            residual = np.zeros_like(residual)
        shift = self.alpha * REFERENCE_BOUND * float(np.clip(residual[0], -1.0, 1.0))
        executed = np.clip(np.asarray(self.base.act(shifted_reference(self._obs, shift)), dtype=np.float32), -1, 1)
        if executed.shape != self.env.action_space.shape:
            raise ValueError(f"base agent returned an action of shape {executed.shape}, "
                             f"expected {self.env.action_space.shape}")
        obs, reward, terminated, truncated, info = self.env.step(executed)
        self._obs = np.asarray(obs, dtype=np.float64)
        info["base_action"] = executed
        info["residual_action"] = residual
        info["action"] = executed
        info["reference_shift"] = shift
        return obs, reward, terminated, truncated, info
