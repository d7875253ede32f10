"""A gate on the residual from the base agent's own confidence: closed, the agent is its base bit for bit.

Residual policy learning (Silver et al. 2018; Johannink et al. 2019) adds a learned
correction to a base controller everywhere. A residual that helps where the base's model
is wrong may then cost where it is right (the RL study measured residual agents that fail
the nominal tilt their base always succeeds at). Gated and uncertainty-aware residuals
instead let the correction act only where the base signals that it is out of its depth
(the idea of confidence- or uncertainty-gated hand-over between a model-based controller
and a learned one). :class:`DegradationGate` is such a gate, on a signal a rig has: the QP
agent's own degradation report (``info["degradation"]``, :data:`agents.qp.agent.DEGRADATIONS`).
Its control QP asks for a relaxation when the plan its model makes is infeasible; the
routine ones (the flat block's ``preload`` QP at the start, the late tilt's ``threshold``)
occur on the nominal task, the others (a shorter tilt ``step``, a widened displacement bound
``trust``, ``soft_cone`` s, the ``hold``) mean that the cup model and the measured wrench
disagree enough for the plan to leave its model's limits.

The gate is closed at the start of each episode and opens, for the rest of the episode,
at the first step whose base action came from one of the ``open_on`` relaxations while the
reference still runs (the observation's reference below the task's target: after it, the
block is held and no residual is needed). While it is closed the executed action is the
base action itself, not ``base + 0 * residual``: the episode is the base agent's, bit for
bit, whatever the residual policy outputs. It decides on the base's report of this step,
before the action is executed, the same in training (:class:`~agents.rl.residual.ResidualWrapper`)
and deployment (:class:`~agents.rl.policy_agent.PolicyAgent`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from suction_gym.spaces import OBS_SLICES

#: The QP agent's relaxations that open the gate by default: beyond the ones the nominal task uses.
SEVERE_DEGRADATIONS = ("step", "trust", "soft_cone", "hold")
#: Every relaxation the QP agent reports (agents.qp.agent.DEGRADATIONS), for checking a config.
KNOWN_DEGRADATIONS = ("preload", "threshold", "step", "trust", "soft_cone", "hold")


class DegradationGate:
    """Open (1) from the first severe relaxation of the base's control QP during the reference, else closed (0).

    Args:
        open_on: the degradations (of :data:`KNOWN_DEGRADATIONS`) that open the gate.
        while_reference: only while the reference runs (True), or at any step (False).
    """

    kind = "degradation"

    def __init__(self, open_on: Sequence[str] = SEVERE_DEGRADATIONS, while_reference: bool = True) -> None:
        open_on = tuple(open_on)
        unknown = sorted(set(open_on) - set(KNOWN_DEGRADATIONS))
        if unknown or not open_on:
            raise ValueError(f"gate open_on must be a non-empty subset of {list(KNOWN_DEGRADATIONS)}, "
                             f"got {list(open_on)}")
        self.open_on = open_on
        self.while_reference = bool(while_reference)
        self.target_angle = float("inf")
        self.opened_at: int | None = None
        self.steps = 0

    @property
    def is_open(self) -> bool:
        return self.opened_at is not None

    def reset(self, env: Any) -> None:
        """New episode: closed; the reference's end is the nominal task's target (what the base agent knows)."""
        self.target_angle = float(env.unwrapped.task.target_angle)
        self.opened_at = None
        self.steps = 0

    def update(self, obs: NDArray[np.floating], base_info: Mapping[str, Any]) -> float:
        """The gate for this step's action, from the observation and the base agent's ``info`` after its act()."""
        if "degradation" not in base_info:
            raise ValueError("the degradation gate needs a base agent that reports info['degradation'] "
                             f"(the QP agents); this one reports {sorted(base_info)}")
        if self.opened_at is None:
            running = float(np.asarray(obs)[OBS_SLICES["reference"]][0]) < self.target_angle - 1e-9
            if base_info["degradation"] in self.open_on and (running or not self.while_reference):
                self.opened_at = self.steps
        self.steps += 1
        return 1.0 if self.opened_at is not None else 0.0

    def to_dict(self) -> dict[str, Any]:
        """The gate's settings, as a config's ``residual.gate`` says them."""
        return {"kind": self.kind, "open_on": list(self.open_on), "while_reference": self.while_reference}


#: Gate kinds by name (a config's ``residual.gate.kind``).
GATES = {"degradation": DegradationGate}


def make_gate(spec: Mapping[str, Any] | None) -> DegradationGate | None:
    """The gate a config's ``residual.gate`` mapping describes (``kind`` plus its arguments), or None."""
    if spec is None:
        return None
    if not isinstance(spec, Mapping):
        raise ValueError(f"a residual gate is a mapping (kind, open_on, while_reference), got {spec!r}")
    spec = dict(spec)
    kind = spec.pop("kind", "degradation")
    if kind not in GATES:
        raise ValueError(f"unknown residual gate kind {kind!r}; known: {sorted(GATES)}")
    allowed = {"open_on", "while_reference"}
    unknown = sorted(set(spec) - allowed)
    if unknown:
        raise ValueError(f"residual gate: unknown key(s) {unknown}; known: {sorted(allowed | {'kind'})}")
    return GATES[kind](**spec)
