"""``evaluate --suite robust`` (issue 12, item 4): the distribution, the failure kinds, the side-by-side run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agents.experiments.robust import (
    GRID_FRICTIONS,
    GRID_OFFSETS,
    RIG_FORCE_BIAS,
    RIG_TORQUE_BIAS,
    ROBUST_DISTRIBUTION,
    failure_kind,
    grid_cells,
    grid_markdown,
    make_env,
    robust_suite,
    run_robust_suite,
)


def test_the_distribution_is_issue_12s() -> None:
    d = ROBUST_DISTRIBUTION
    assert d["table_z_offset"] == [-0.003, 0.003] and d["pad_thickness"] == [0.0, 0.008]
    assert d["mass_scale"] == [0.7, 1.5] and d["friction"] == [0.4, 1.0] and d["cup_stiffness_scale"] == [0.6, 1.5]
    low, high = np.array(d["ft_bias"])
    np.testing.assert_array_equal(high, [RIG_FORCE_BIAS] * 3 + [RIG_TORQUE_BIAS] * 3)
    np.testing.assert_array_equal(low, -high)


def test_the_same_seed_draws_the_same_episode_for_every_agent() -> None:
    scenario = robust_suite()[0]
    draws = []
    for _ in range(2):
        env = make_env(scenario)
        env.reset(seed=7)
        draws.append(env.unwrapped.perturbation)
        env.close()
    assert draws[0] == draws[1]
    p = draws[0]
    assert -0.003 <= p.table_z_offset <= 0.003 and 0.4 <= p.friction <= 1.0
    assert all(abs(b) <= RIG_FORCE_BIAS for b in p.ft_bias[:3])
    assert all(abs(b) <= RIG_TORQUE_BIAS for b in p.ft_bias[3:])


@pytest.mark.parametrize(("episode", "kind"), [
    ({"success": True, "failure": None}, "success"),
    ({"success": False, "failure": "edge_slipped"}, "edge_slipped"),
    ({"success": False, "failure": None, "failure_reasons": ["edge_slipped"]}, "slip"),
    ({"success": False, "failure": None, "failure_reasons": ["block_lifted", "off_target"]}, "lift"),
    ({"success": False, "failure": None, "failure_reasons": ["off_target"]}, "off_target"),
])
def test_failure_kinds(episode: dict, kind: str) -> None:
    assert failure_kind(episode) == kind


@pytest.mark.slow
def test_the_suite_runs_the_agents_side_by_side(tmp_path: Path) -> None:
    import re

    report = run_robust_suite(tmp_path, episodes=1, seed=1, agents=("qp", "qp_robust"), only=re.compile("light"))
    results = json.loads((tmp_path / "results.json").read_text())
    assert [r["agent"] for r in results["totals"]] == ["qp", "qp_robust"]
    first = results["episodes"]["qp: light"][0]["perturbation"]
    assert first == results["episodes"]["qp_robust: light"][0]["perturbation"], "the same draws for both agents"
    assert sum(results["totals"][1]["kinds"].values()) == 1
    assert "qp_robust" in report.table and (tmp_path / "results.md").read_text().startswith("# Suite robust")


def test_the_grids_are_issue_12s_items_1_and_3() -> None:
    """Item 1: true mu 0.4-1.0 x both blocks' finger offsets x both directions; item 3: targets and tables."""
    cells = grid_cells()
    item1 = [c for c in cells if c["item"] == 1]
    assert GRID_FRICTIONS[0] == 0.4 and GRID_FRICTIONS[-1] == 1.0
    assert len(GRID_OFFSETS["light"]) == 7 and 0.02304 in GRID_OFFSETS["light"] and -0.02304 in GRID_OFFSETS["light"]
    keys = {(c["task"], c["finger_offset"], c["tilt_direction"], c["perturbation"]["friction"]) for c in item1}
    assert len(keys) == len(item1) == 2 * 5 * (7 + 2)
    item3 = [c for c in cells if c["item"] == 3]
    assert {c["target_angle_deg"] for c in item3 if "target_angle_deg" in c} == {20.0, 45.0, 70.0, 80.0}
    assert {c["perturbation"]["table_z_offset"] for c in item3 if "perturbation" in c} == {-0.003, 0.003}
    # the page lists every item-1 row once and counts its successes
    rows = [{**c, "kind": "success", "success": True, "final_angle_deg": 60.0, "max_edge_slip_mm": 0.0} for c in cells]
    text = grid_markdown(rows, "qp_robust")
    assert f"Item 1: {len(item1)} of {len(item1)} cells succeed." in text and text.count("| light, ") == 14
