"""The RL study (agents.experiments.rl_study): reproducible by construction, raw results, regeneration."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from agents.experiments import rl_study
from agents.experiments.cli import study_rl
from suction_gym.evaluation import provenance

#: A two-seed micro-study on the scripted base: seconds, every code path of the full one.
MICRO = {"base": "scripted", "seeds": [0, 1], "residual_steps": 60, "scratch_steps": 60, "eval_every": 30,
         "eval_episodes": 2, "nominal_episodes": 1, "burn_in_steps": 30, "learning_starts": 20, "net_arch": [8, 8],
         "batch_size": 16}


def _micro(runs: Path, **extra) -> dict:
    return rl_study.study_settings(**{**MICRO, "runs_dir": str(runs), **extra})


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*.json"))}


def test_a_micro_study_twice_gives_identical_json_and_regenerates_from_its_raw_results(tmp_path: Path) -> None:
    a = rl_study.run_study(_micro(tmp_path / "runs_a"), tmp_path / "a", allow_dirty=True)
    rl_study.run_study(_micro(tmp_path / "runs_b"), tmp_path / "b", allow_dirty=True)
    first, second = _files(tmp_path / "a"), _files(tmp_path / "b")
    varying = {"rl_study_raw/manifest.json", "rl_study_raw/timing.json"}  # start time, durations
    assert sorted(first) == sorted(second) == sorted(
        ["rl_study.json", *(f"rl_study_raw/{n}.json" for n in
                            ("manifest", "timing", "base", "scratch_s0", "scratch_s1", "residual_s0", "residual_s1"))])
    for name in sorted(set(first) - varying):
        assert first[name] == second[name], f"{name} differs between two runs of the same study"
    assert all(p.is_file() for p in a)

    # every evaluation episode's seed and outcome, per point, beside the summary
    raw = json.loads((tmp_path / "a/rl_study_raw/residual_s1.json").read_text())
    assert [p["steps"] for p in raw["curve"]] == [0, 30, 60]
    assert [e["seed"] for e in raw["curve"][0]["episodes"]] == [rl_study.EVAL_SEED, rl_study.EVAL_SEED + 1]
    assert set(raw["curve"][0]["episodes"][0]) == set(rl_study.EPISODE_KEYS)
    base = json.loads((tmp_path / "a/rl_study_raw/base.json").read_text())
    assert raw["curve"][0]["episodes"] == base["episodes"]  # the untrained residual is the base agent

    manifest = json.loads((tmp_path / "a/rl_study_raw/manifest.json").read_text())
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=provenance.REPO_ROOT, capture_output=True,
                            text=True).stdout.strip()
    assert manifest["provenance"]["commit"] == commit
    methods = rl_study.DEFAULT_METHODS
    assert manifest["config_hash"] == rl_study.config_hash(_micro(tmp_path / "runs_a"), methods)
    # the hash follows the resolved configs, not where the runs go or how many workers run them
    assert manifest["config_hash"] == rl_study.config_hash(_micro(tmp_path / "runs_c", workers=2), methods)
    assert manifest["config_hash"] != rl_study.config_hash(_micro(tmp_path / "runs_a", alpha=0.2), methods)

    # one command regenerates the summary, the page and the plot from the raw results: the same bytes
    summary = (tmp_path / "a/rl_study.json").read_bytes()
    assert study_rl.main(["--render", str(tmp_path / "a/rl_study_raw"), "--out", str(tmp_path / "again")]) == 0
    assert (tmp_path / "again/rl_study.json").read_bytes() == summary
    assert (tmp_path / "again/rl_study.md").read_text() == (tmp_path / "a/rl_study.md").read_text()
    report = json.loads(summary)
    per_seed = report["aggregate"]["residual"]["per_seed"]
    assert [p["seed"] for p in per_seed] == [0, 1] and all("p_value" in p["vs_base"] for p in per_seed)
    assert report["verdicts"]["residual_start_equals_base"]


def test_the_study_refuses_a_dirty_tree_unless_allowed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(provenance, "_git", lambda *args: "abc\n" if args[0] == "rev-parse" else " M agents/x.py\n"
                        if args[0] == "status" else "diff --git a/agents/x.py\n")
    with pytest.raises(rl_study.DirtyTreeError, match="agents/x.py"):
        rl_study.provenance()
    assert not (tmp_path / "out").exists()
    with pytest.raises(rl_study.DirtyTreeError):
        rl_study.run_study(_micro(tmp_path / "runs"), tmp_path / "out")
    assert not (tmp_path / "out").exists()  # refused before anything ran or was written
    record = rl_study.provenance(allow_dirty=True)
    assert record["dirty"] and record["changed"] == ["agents/x.py"] and record["diff"].startswith("diff --git")


def test_render_of_a_folder_without_raw_results_is_a_user_error(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    assert study_rl.cli(["--render", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "manifest.json" in capsys.readouterr().err


@pytest.mark.slow
def test_a_study_run_on_two_subprocess_envs_starts_as_the_base_agent(tmp_path: Path) -> None:
    settings = _micro(tmp_path / "runs", seeds=[0], n_envs=2, gradient_steps=2)
    config = rl_study.study_config("residual", 0, settings)
    assert (config.n_envs, config.vec_env, config.hyperparams["gradient_steps"]) == (2, "subproc", 2)
    rl_study.run_study(settings, tmp_path / "out", methods=["residual"], allow_dirty=True)
    raw = json.loads((tmp_path / "out/rl_study_raw/residual_s0.json").read_text())
    base = json.loads((tmp_path / "out/rl_study_raw/base.json").read_text())
    assert [p["steps"] for p in raw["curve"]] == [0, 30, 60]
    assert raw["curve"][0]["episodes"] == base["episodes"]  # each env's own base agent, the residual still zero


def test_the_nominal_mixture_keeps_the_nominal_task_in_training() -> None:
    import gymnasium as gym

    from agents.rl.mixture import NominalMixture

    def mixture() -> NominalMixture:
        return NominalMixture(gym.make(rl_study.ENV_ID, task="light", randomize=rl_study.STUDY_RANGES),
                              gym.make(rl_study.ENV_ID, task="light"), 0.5)

    a, b = mixture(), mixture()
    nominal = gym.make(rl_study.ENV_ID, task="light").unwrapped.perturbation
    drawn = []
    for episode in range(8):
        _, info = a.reset(seed=5 if episode == 0 else None)
        _, info_b = b.reset(seed=5 if episode == 0 else None)
        assert info["nominal_episode"] == info_b["nominal_episode"]  # the same draws, seeded by reset
        assert a.unwrapped.perturbation == b.unwrapped.perturbation
        assert (a.unwrapped.perturbation == nominal) == info["nominal_episode"]
        drawn.append(info["nominal_episode"])
    assert 0 < sum(drawn) < len(drawn)  # both kinds of episode
    settings = _micro(Path("unused"))
    config = rl_study.study_config("residual_nominal", 0, settings)
    assert config.env.nominal_fraction == rl_study.NOMINAL_FRACTION and config.residual is not None
    assert rl_study.study_config("residual", 0, settings).env.nominal_fraction == 0.0
    with pytest.raises(ValueError, match="nominal fraction"):
        NominalMixture(a.envs[0], a.envs[1], 1.0)


def test_a_study_skipping_the_start_evaluation_in_processes_gives_the_serial_studys_curves(tmp_path: Path) -> None:
    """The untrained residual's step-0 point is its base's episodes; two processes give the serial runs' bytes."""
    methods = ["residual"]
    full = _micro(tmp_path / "runs_a", seeds=[0])
    rl_study.run_study(full, tmp_path / "a", methods, allow_dirty=True)
    skipped = _micro(tmp_path / "runs_b", seeds=[0], start_eval=False)
    rl_study.run_study(skipped, tmp_path / "b", methods, allow_dirty=True)
    rl_study.run_study(_micro(tmp_path / "runs_c", seeds=[0], start_eval=False, workers=2), tmp_path / "c", methods,
                       allow_dirty=True)
    raw = json.loads((tmp_path / "b/rl_study_raw/residual_s0.json").read_text())
    assert raw["start_is_base"] and [p["steps"] for p in raw["curve"]] == [30, 60]  # no evaluation at step 0
    # nor at the burn-in's end (step 30), where the actor is still zero: the serial full study evaluated it, the same
    assert raw["curve"][0] == {"steps": 30, "base_by_construction": True}
    a, b = (json.loads((tmp_path / f"{x}/rl_study.json").read_text()) for x in "ab")
    assert a["aggregate"]["residual"]["curve"] == b["aggregate"]["residual"]["curve"]
    assert a["aggregate"]["residual"]["per_seed"] == b["aggregate"]["residual"]["per_seed"]
    assert b["aggregate"]["residual"]["start_from_base"] and "start_from_base" not in a["aggregate"]["residual"]
    assert "by construction" in (tmp_path / "b/rl_study.md").read_text()
    serial, processes = _files(tmp_path / "b"), _files(tmp_path / "c")
    for name in sorted(set(serial) - {"rl_study_raw/manifest.json", "rl_study_raw/timing.json"}):
        assert serial[name] == processes[name], f"{name} differs between the serial and the two-process study"
    manifest = json.loads((tmp_path / "c/rl_study_raw/manifest.json").read_text())
    assert manifest["runtime"]["backend"] == "processes (2)"

    # a study stopped before its end renders what finished and names what did not
    (tmp_path / "b/rl_study_raw/residual_s0.json").unlink()
    assert study_rl.main(["--render", str(tmp_path / "b/rl_study_raw"), "--out", str(tmp_path / "partial")]) == 0
    partial = json.loads((tmp_path / "partial/rl_study.json").read_text())
    assert partial["missing_runs"] == ["residual_s0"] and "residual" not in partial["aggregate"]
    assert "Incomplete study" in (tmp_path / "partial/rl_study.md").read_text()


def test_the_distribution_is_a_named_setting_of_the_study() -> None:
    settings = _micro(Path("unused"), distribution="low_friction")
    assert settings["ranges"]["friction"] == [0.2, 0.5]
    assert {k: v for k, v in settings["ranges"].items() if k != "friction"} == \
        {k: v for k, v in rl_study.STUDY_RANGES.items() if k != "friction"}
    assert rl_study.study_config("residual_nominal", 0, settings).env.randomize["friction"] == [0.2, 0.5]
    assert rl_study.study_config("residual", 0, _micro(Path("unused"))).env.randomize == rl_study.STUDY_RANGES
    assert rl_study.config_hash(settings, ["residual"]) != rl_study.config_hash(_micro(Path("unused")), ["residual"])
    assert "friction 0.2-0.5" in rl_study.describe_ranges(settings["ranges"])
    assert "table height ±3 mm" in rl_study.describe_ranges(settings["ranges"])
    with pytest.raises(ValueError, match="unknown distribution 'icy'"):
        _micro(Path("unused"), distribution="icy")


def test_the_study_takes_the_robust_agent_as_its_base(capsys: pytest.CaptureFixture[str]) -> None:
    from agents.qp.agent import QPAgent
    from agents.rl.residual import make_base_agent

    assert isinstance(make_base_agent("qp_robust"), QPAgent)
    assert study_rl.parser().parse_args(["--base", "qp_robust"]).base == "qp_robust"
    assert study_rl.cli(["--workers", "2", "--ray", "auto"]) == 2
    assert "--workers" in capsys.readouterr().err


def test_the_base_agent_alone_on_a_distribution(tmp_path: Path) -> None:
    assert study_rl.main(["--base", "scripted", "--base-only", "--distribution", "low_friction", "--eval-episodes", "2",
                          "--nominal-episodes", "1", "--allow-dirty", "--out", str(tmp_path / "o")]) == 0
    report = json.loads((tmp_path / "o/rl_study.json").read_text())
    assert report["methods"] == [] and report["aggregate"] == {} and report["base"]["distribution"]["episodes"] == 2
    assert report["settings"]["ranges"]["friction"] == [0.2, 0.5]
    assert "friction 0.2-0.5" in (tmp_path / "o/rl_study.md").read_text()


def test_a_gated_micro_study_records_where_its_gate_opened_and_its_closed_episodes_are_the_base_agents(
        tmp_path: Path) -> None:
    # evaluation episodes of the low-friction distribution: the gate opens in the first (the base's plan needs a
    # widened bound at step 1), stays closed in the second (the base slips without a relaxation) and the third
    settings = rl_study.study_settings(
        base="qp_robust", seeds=[0], residual_steps=40, eval_every=20, eval_episodes=3, eval_seed=700_007,
        nominal_episodes=1, burn_in_steps=20, learning_starts=10, net_arch=[8, 8], batch_size=8,
        distribution="low_friction", start_eval=False, gate_alpha=0.2, runs_dir=str(tmp_path / "runs"))
    assert rl_study.study_config("residual_gated", 0, settings).residual.gate == rl_study.DEFAULT_GATE
    assert rl_study.study_config("residual_gated", 0, settings).residual.alpha == 0.2
    assert rl_study.study_config("residual", 0, settings).residual.gate is None
    rl_study.run_study(settings, tmp_path / "o", ["residual_gated"], allow_dirty=True)
    raw = json.loads((tmp_path / "o/rl_study_raw/residual_gated_s0.json").read_text())
    base = json.loads((tmp_path / "o/rl_study_raw/base.json").read_text())
    assert [p["steps"] for p in raw["curve"]] == [20, 40]
    final = raw["curve"][-1]["episodes"]
    assert [e[rl_study.GATE_KEY] is not None for e in final] == [True, False, False]
    assert set(base["episodes"][0]) == set(rl_study.EPISODE_KEYS)
    assert base["episodes"][1]["failure_reasons"] == ["edge_slipped"]
    for mine, theirs in zip(final[1:], base["episodes"][1:], strict=True):  # closed: the base's record, exactly
        assert {k: v for k, v in mine.items() if k != rl_study.GATE_KEY} == theirs
    assert raw["nominal"][0][rl_study.GATE_KEY] is None
    assert {k: v for k, v in raw["nominal"][0].items() if k != rl_study.GATE_KEY} == base["nominal"][0]

    report = json.loads((tmp_path / "o/rl_study.json").read_text())
    seed = report["aggregate"]["residual_gated"]["per_seed"][0]
    assert seed["gate"] | {"opened_at_median": None, "wins_opened": 0, "losses_opened": 0} == {
        "opened": 1, "closed": 2, "closed_identical": 2, "opened_where_base_failed": 0, "base_failures": 1,
        "wins_opened": 0, "losses_opened": 0, "opened_at_median": None, "nominal_opened": 0}
    assert seed["nominal_identical_to_base"] == 1
    page = (tmp_path / "o/rl_study.md").read_text()
    assert "## Where the gate opened" in page and "gated residual SAC" in page


@pytest.mark.parametrize("raw_dir", sorted(p.parent for p in (Path(rl_study.__file__).resolve().parents[2] / "docs")
                                           .rglob("rl_study_raw/manifest.json")), ids=lambda p: p.parent.name)
def test_the_committed_study_pages_regenerate_from_their_raw_results(tmp_path: Path, raw_dir: Path) -> None:
    rl_study.render(raw_dir, tmp_path)
    for name in ("rl_study.json", "rl_study.md"):
        assert (tmp_path / name).read_bytes() == (raw_dir.parent / name).read_bytes(), f"{raw_dir.parent / name}"


def test_a_reference_residual_micro_study_starts_as_its_base_agent(tmp_path: Path) -> None:
    """residual_reference: target reference at its own scale, no gate (residual_reference_nominal: on a nominal
    mixture); evaluated at step 0, its deployed agent's episodes are the base agent's exactly."""
    settings = _micro(tmp_path / "runs", seeds=[0], distribution="table_high", reference_alpha=0.4)
    config = rl_study.study_config("residual_reference", 0, settings)
    assert (config.residual.target, config.residual.alpha, config.residual.gate) == ("reference", 0.4, None)
    assert config.env.randomize["table_z_offset"] == [0.003, 0.007] and config.env.nominal_fraction == 0.0
    mixed = rl_study.study_config("residual_reference_nominal", 0, settings)
    assert mixed.residual.target == "reference" and mixed.env.nominal_fraction == rl_study.NOMINAL_FRACTION
    assert rl_study.study_config("residual", 0, settings).residual.target == "action"
    rl_study.run_study(settings, tmp_path / "o", ["residual_reference"], allow_dirty=True)
    raw = json.loads((tmp_path / "o/rl_study_raw/residual_reference_s0.json").read_text())
    base = json.loads((tmp_path / "o/rl_study_raw/base.json").read_text())
    assert raw["curve"][0]["steps"] == 0 and raw["curve"][0]["episodes"] == base["episodes"]
    assert raw["config"]["residual"]["target"] == "reference"
    page = (tmp_path / "o/rl_study.md").read_text()
    assert "reference residual SAC" in page and "table height 3-7 mm" in page
