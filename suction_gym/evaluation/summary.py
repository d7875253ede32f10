"""Summaries of episodes (one row per scenario) and the results table in Markdown."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

#: The failure reason of an episode that ended without a failure and without success: the
#: reference finished, but the final angle was not within the tolerance of the target.
OFF_TARGET = "off_target"


def summarise_episodes(episodes: Sequence[dict[str, Any]], name: str | None = None) -> dict[str, Any]:
    """One scenario's row: success rate, final angle and its error, return, failures by reason, extremes.

    ``episodes`` are :func:`~suction_gym.evaluation.run_episode` summaries; ``name``
    (the scenario) leads the row when given. ``failures`` counts the episodes of each
    failure reason (``info["failure"]``, or :data:`OFF_TARGET` for an unsuccessful
    episode without one). The estimation errors are None when the
    agent made no estimates.
    """
    if not episodes:
        raise ValueError("no episodes to summarise")
    finals = np.array([e["final_angle_deg"] for e in episodes])
    errors = np.array([e["final_error_deg"] for e in episodes])
    failures: dict[str, int] = {}
    for e in episodes:
        reason = e["failure"] or (None if e["success"] else OFF_TARGET)
        if reason:
            failures[reason] = failures.get(reason, 0) + 1
    row: dict[str, Any] = {} if name is None else {"scenario": name}
    row |= {
        "episodes": len(episodes),
        "success_rate": float(np.mean([e["success"] for e in episodes])),
        "final_angle_mean_deg": float(finals.mean()),
        "final_angle_std_deg": float(finals.std()),
        "final_error_deg_mean": float(errors.mean()),
        "final_error_deg_median": float(np.median(errors)),
        "return_mean": float(np.mean([e["return"] for e in episodes])),
        "failures": dict(sorted(failures.items())),
        "max_contact_force_N": float(max(e["max_contact_force"] for e in episodes)),
        "min_edge_normal_force_N": float(min(e["min_edge_normal_force"] for e in episodes)),
        "min_seal_margin": float(min(e["min_seal_margin"] for e in episodes)),
        "max_edge_slip_mm": float(max(e["max_edge_slip_mm"] for e in episodes)),
        "act_time_median_ms": float(np.median([e["act_time_median_ms"] for e in episodes])),
        "act_time_p95_ms": float(np.max([e["act_time_p95_ms"] for e in episodes])),
        "estimation_error_final_deg": _mean_or_none(episodes, "estimation_error_final_deg"),
        "estimation_error_max_deg": _max_or_none(episodes, "estimation_error_max_deg"),
    }
    return row


def _mean_or_none(episodes: Sequence[dict[str, Any]], key: str) -> float | None:
    values = [e[key] for e in episodes if key in e]
    return float(np.mean(values)) if values else None


def _max_or_none(episodes: Sequence[dict[str, Any]], key: str) -> float | None:
    values = [e[key] for e in episodes if key in e]
    return float(np.max(values)) if values else None


def format_failures(failures: dict[str, int] | Sequence[str]) -> str:
    """Failure reasons with their episode counts, e.g. ``edge_slipped ×2``; ``–`` for none."""
    if not failures:
        return "–"
    if not isinstance(failures, dict):  # a list of reasons, as older results files hold them
        return ", ".join(failures)
    return ", ".join(f"{reason} ×{count}" for reason, count in failures.items())


def _format_estimation(row: dict[str, Any]) -> str:
    if row.get("estimation_error_final_deg") is None:
        return "–"
    return f"{row['estimation_error_final_deg']:.2f} / {row['estimation_error_max_deg']:.2f}"


def markdown_table(rows: Sequence[dict[str, Any]]) -> str:
    """Rows of :func:`summarise_episodes` as a Markdown table, failures by reason included."""
    header = ("| scenario | episodes | success | failures | final angle (°) | estimation error final / max (°) "
              "| max force (N) | min edge N (N) | min seal margin | max slip (mm) | act median / p95 (ms) |\n"
              "|---|---|---|---|---|---|---|---|---|---|---|\n")
    lines = [
        f"| {r.get('scenario', '')} | {r['episodes']} | {r['success_rate']:.0%} | {format_failures(r['failures'])} | "
        f"{r['final_angle_mean_deg']:.2f} ± {r['final_angle_std_deg']:.2f} | {_format_estimation(r)} | "
        f"{r['max_contact_force_N']:.2f} | "
        f"{r['min_edge_normal_force_N']:.2f} | {r['min_seal_margin']:.2f} | {r['max_edge_slip_mm']:.2f} | "
        f"{r['act_time_median_ms']:.3f} / {r['act_time_p95_ms']:.3f} |"
        for r in rows
    ]
    return header + "\n".join(lines) + "\n"
