"""BlockTilt-v0 against episodes recorded from an earlier main (``tests/data/env_reference.npz``).

The observation, the reward, ``terminated`` and ``truncated`` must stay bit for bit what
they were when the file was recorded: a change of the environment's speed path (how the
scene steps and reads its truth) may not move them. The numeric ``info`` values are
compared too: bitwise, except the keys named in :data:`ULP_KEYS` (their documented
tolerance, ``docs/simulation.md``, "Reading the truth").

Re-record only for a deliberate change of the physics or the task (and say so in the
commit): ``python tests/test_env_reference.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import suction_gym  # noqa: F401  (registers the environments)

ENV_ID = "suction_gym/BlockTilt-v0"
REFERENCE = Path(__file__).parent / "data" / "env_reference.npz"

#: the recorded episodes: (name, env kwargs, reset seed, actions or the agent whose actions were recorded);
#: an agent's actions are recorded with the episode (the test replays them: it needs no agent)
EPISODES: list[tuple[str, dict, int, np.ndarray | str]] = [
    # whole episodes to their end (truncation) under the QP agent: nominal, and on a pad over a higher table
    ("qp_light", {}, 0, "qp"),
    ("qp_pad_table", {"perturbation": {"pad_thickness": 0.008, "table_z_offset": 0.001}}, 1, "qp"),
    ("scripted_heavy", {"task": "heavy", "tilt_direction": "ccw"}, 2, "scripted"),
    ("light_random", {"randomize": {"table_z_offset": [-0.002, 0.002], "mass_scale": [0.8, 1.2],
                                    "friction": [0.3, 0.6], "ft_bias": [[-0.5] * 6, [0.5] * 6]}}, 3,
     np.random.default_rng(11).uniform(-0.3, 0.3, (30, 6))),
    ("pad_table", {"perturbation": {"pad_thickness": 0.008, "table_z_offset": 0.001}}, 4,
     np.random.default_rng(12).uniform(-0.3, 0.3, (20, 6))),
    # the seal breaks within a period (re-run chunk by chunk) after the block lifted (stepped on past the failure)
    ("heavy_seal_break", {"task": "heavy", "finger_offset": 0.012}, 4,
     np.tile([0.0, 0.0, 0.4, 0.0, 0.0, 0.0], (14, 1))),
    ("point_finger", {"effector": "point_finger"}, 7, np.random.default_rng(14).uniform(-0.2, 0.2, (15, 6))),
]

#: numeric info keys recorded at every step (and the reset)
INFO_KEYS = ("object_angle", "reference_angle", "edge_slip", "edge_lift", "edge_normal_forces", "contact_wrench",
             "seal_margin", "sealed", "cup_bend", "is_success", "max_edge_slip", "max_edge_lift", "max_push",
             "max_contact_force", "seal_broken", "step")
#: info keys that may differ from the record by a few ULPs (relative 1e-12, absolute 1e-15): see the module docstring
ULP_KEYS: tuple[str, ...] = ("cup_bend",)


def _flat(value: object) -> np.ndarray:
    return np.atleast_1d(np.asarray(value, dtype=np.float64))


def run_episode(kwargs: dict, seed: int, actions: np.ndarray | str) -> dict[str, np.ndarray]:
    """One episode's actions, observations, rewards, flags, failures and numeric info, as arrays (the record's layout).

    ``actions``: the actions to replay, or the name of the agent that chooses them (recording only).
    """
    env = gym.make(ENV_ID, **kwargs)
    obs, info = env.reset(seed=seed)
    agent = None
    if isinstance(actions, str):
        from agents.registry import make_agent

        agent = make_agent(actions)
        agent.reset(env.unwrapped)
    rows = {"action": [], "obs": [obs], "reward": [], "terminated": [], "truncated": [],
            "failure": [str(info["failure"])], "reward_terms": [],
            **{f"info/{key}": [_flat(info[key])] for key in INFO_KEYS}}
    for step in range(env.unwrapped.max_episode_steps):
        if agent is None and step == len(actions):
            break
        action = np.asarray(agent.act(obs) if agent is not None else actions[step], dtype=np.float64)
        rows["action"].append(action)
        obs, reward, terminated, truncated, info = env.step(action)
        rows["obs"].append(obs)
        rows["reward"].append(reward)
        rows["terminated"].append(terminated)
        rows["truncated"].append(truncated)
        rows["failure"].append(str(info["failure"]))
        rows["reward_terms"].append(list(info["reward_terms"].values()))
        for key in INFO_KEYS:
            rows[f"info/{key}"].append(_flat(info[key]))
        if truncated or (terminated and agent is not None):
            break
    env.close()
    out = {key: np.array(value) for key, value in rows.items()}
    out["reward"] = out["reward"].astype(np.float64)
    return out


def record(path: Path = REFERENCE) -> None:
    """Write the reference file from the code at hand."""
    arrays = {}
    for name, kwargs, seed, actions in EPISODES:
        for key, value in run_episode(kwargs, seed, actions).items():
            arrays[f"{name}/{key}"] = value
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)


@pytest.fixture(scope="module")
def reference() -> dict[str, np.ndarray]:
    with np.load(REFERENCE) as data:
        return dict(data)


@pytest.mark.parametrize(("name", "kwargs", "seed"), [e[:3] for e in EPISODES], ids=[e[0] for e in EPISODES])
def test_episode_matches_the_record(reference: dict[str, np.ndarray], name: str, kwargs: dict, seed: int) -> None:
    now = run_episode(kwargs, seed, reference[f"{name}/action"])
    for key in ("obs", "reward", "terminated", "truncated", "failure", "reward_terms"):
        np.testing.assert_array_equal(now[key], reference[f"{name}/{key}"], err_msg=f"{name}: {key} moved")
    for key in INFO_KEYS:
        recorded, value = reference[f"{name}/info/{key}"], now[f"info/{key}"]
        if key in ULP_KEYS:
            np.testing.assert_allclose(value, recorded, rtol=1e-12, atol=1e-15, err_msg=f"{name}: info[{key!r}]")
        else:
            np.testing.assert_array_equal(value, recorded, err_msg=f"{name}: info[{key!r}] moved")


def test_the_record_covers_a_truncation_a_seal_break_and_a_failure(reference: dict[str, np.ndarray]) -> None:
    assert reference["qp_light/truncated"][-1] and reference["qp_pad_table/truncated"][-1], "the QP runs to the end"
    assert reference["qp_light/info/is_success"][-1], "the nominal QP episode succeeds"
    assert reference["heavy_seal_break/info/seal_broken"].any(), "the heavy lift breaks the seal"
    failures = {str(f) for name, *_ in EPISODES for f in reference[f"{name}/failure"]}
    assert failures - {"None"}, "some episode fails"


if __name__ == "__main__":
    record(Path(sys.argv[1]) if len(sys.argv) > 1 else REFERENCE)
    print(f"recorded {REFERENCE if len(sys.argv) == 1 else sys.argv[1]}")
