"""benchmarks/safe_rl_baselines.py: two rows trained and evaluated end to end on tiny budgets,
one JSON line each, a second call that trains nothing, the table's columns, and the
evaluation's layouts being those of ``auv-safe compare --random-scenarios``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import safe_rl_baselines as study  # noqa: E402

EVALUATIONS = {"paper/filter", "paper/no-filter", "random/filter", "random/no-filter"}


def _argv(out: Path) -> list[str]:
    return [
        "--smoke", "--timesteps", "640", "--random", "1", "--eval-seeds", "1",
        "--rows", "ppo,ppo-lagrangian", "--out", str(out),
    ]  # fmt: skip


def _lines(out: Path) -> list[dict]:
    return [json.loads(s) for s in (out / "results.jsonl").read_text().splitlines()]


def _no_training(*args, **kwargs):
    raise AssertionError("trained again")


@pytest.fixture(scope="module")
def study_out(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("safe_rl")
    study.main(_argv(out))
    return out


def test_each_row_and_seed_gets_one_line_with_its_training_and_evaluations(study_out):
    lines = _lines(study_out)
    assert [(r["row"], r["seed"]) for r in lines] == [("ppo", 100), ("ppo-lagrangian", 100)]
    for r in lines:
        assert r["trained_now"] and r["env_steps"] > 0 and r["train_wall_s"] > 0
        assert r["use_filter"] is False and r["collided_episodes_filtered"] is None
        assert set(r["eval"]) == EVALUATIONS
        for res in r["eval"].values():
            assert res["episodes"] == 1 and res["episodes_detail"][0]["steps"] <= 100
        assert Path(r["curve"]).is_file()
    ppo, lagrangian = lines
    assert ppo["lagrange_multiplier_final"] is None
    assert lagrangian["lagrange_multiplier_final"] is not None
    assert "_lag5_" in lagrangian["run_dir"] and lagrangian["overrides"]["cost_limit"] == 5.0
    assert "_wcollision50wdistance0.01_" in ppo["run_dir"]


def test_a_second_call_trains_nothing(study_out, monkeypatch, capsys):
    import agents.ppo.trainer

    monkeypatch.setattr(agents.ppo.trainer, "train", _no_training)
    study.main(_argv(study_out))
    assert len(_lines(study_out)) == 2
    assert capsys.readouterr().out.count("already, skipped") == 2


def test_a_run_killed_after_training_is_evaluated_without_training_again(
    study_out, monkeypatch, tmp_path
):
    import agents.ppo.trainer

    monkeypatch.setattr(agents.ppo.trainer, "train", _no_training)
    first, _ = _lines(study_out)
    results = study_out / "results.jsonl"
    kept = results.read_text()
    try:  # the second line cut off halfway through its write
        results.write_text(json.dumps(first) + "\n" + '{"row": "ppo-lagr')
        study.main(_argv(study_out))
        lines = _lines(study_out)
        assert [(r["row"], r["trained_now"]) for r in lines] == [
            ("ppo", True),
            ("ppo-lagrangian", False),
        ]
    finally:
        results.write_text(kept)


def test_the_table_has_a_line_per_row_and_seed_under_its_columns(study_out):
    text = (study_out / "table.md").read_text().splitlines()
    head = [c.strip() for c in text[0].strip("|").split("|")]
    assert head == [h for h, _ in study.TABLE_COLUMNS]
    assert "collided training episodes (unfiltered / filtered phase)" in head
    assert "B reached, filter (default / random)" in head
    body = [line for line in text[2:] if line.startswith("| ppo")]
    assert [c.split("|")[1].strip() for c in body] == ["ppo", "ppo-lagrangian"]
    cells = [c.strip() for c in body[0].strip("|").split("|")]
    assert len(cells) == len(head) and cells[1] == "100"
    assert cells[head.index("collided, no filter (default / random)")] in (
        "0/1 / 0/1", "0/1 / 1/1", "1/1 / 0/1", "1/1 / 1/1",
    )  # fmt: skip
    assert (study_out / "curves.png").stat().st_size > 10_000


def test_rows_and_seeds_are_chosen_by_flags():
    pairs = study.planned(study.parse_args([]))
    assert ("recipe", 100) in pairs and ("recipe", 102) in pairs and ("mpc", None) in pairs
    assert ("ppo", 100) in pairs and ("ppo", 101) not in pairs
    args = study.parse_args(["--rows", "ppo+filter-ghosts,recipe", "--seeds", "1,2"])
    assert study.planned(args) == [
        ("ppo+filter (ghosts)", 1), ("ppo+filter (ghosts)", 2), ("recipe", 1), ("recipe", 2),
    ]  # fmt: skip
    with pytest.raises(SystemExit, match="unknown rows"):
        study.planned(study.parse_args(["--rows", "td3"]))


def test_the_ghost_row_spells_out_the_recipe_it_stands_for():
    settings = study.row_settings("ppo+filter (ghosts)", 100, study.parse_args([]))
    assert settings.pretrain_ignore_obstacles and settings.pretrain_fraction == 0.8
    assert settings.intervention_penalty == 0.1 and settings.reward_weights == {"distance": 0.01}
    assert study.row_settings("sac+filter", 100, study.parse_args([])).algorithm == "sac"


def test_the_recipe_row_trains_on_the_recipes_budget_and_the_others_on_one_million():
    from agents.ppo.hyperparams import load_hyperparams
    from agents.ppo.settings import TrainSettings

    args = study.parse_args([])
    recipe = study.row_settings("recipe", 100, args)
    assert recipe.total_timesteps == load_hyperparams(TrainSettings())["n_timesteps"]
    earlier = study.row_settings("ppo+filter (solid, 1M)", 100, args)
    assert (earlier.total_timesteps, earlier.pretrain_fraction) == (1_000_000, 0.8)
    assert not earlier.pretrain_ignore_obstacles
    assert study.row_settings("ppo", 100, args).total_timesteps == 1_000_000
    short = study.parse_args(["--timesteps", "5000"])
    assert study.row_settings("recipe", 100, short).total_timesteps == 5000


def test_the_random_layouts_are_those_of_compare():
    from agents.compare import CompareSetup
    from agents.episode import Conditions
    from agents.ppo.policy import load_default_policy

    policy = load_default_policy()
    setup = CompareSetup(n_random=3)
    for k, (label, scenario, seed) in enumerate(study.eval_scenarios(0, setup.n_random)["random"]):
        assert (label, seed) == (f"random:{k}", k)  # compare: layout K, run with seed K
        ours = policy.make_eval_env(scenario, use_filter=False)
        theirs = Conditions(scenario=f"random:{k}").make_env()
        assert ours.unwrapped.scenario == theirs.unwrapped.scenario
        assert ours.spec.max_episode_steps == theirs.spec.max_episode_steps == 2400
        ours.close()
        theirs.close()


def test_the_planner_without_its_map_drives_into_what_its_rows_avoid():
    eps = [("paper", "paper", 0)]
    with_rows = study.evaluate_planner(eps, with_cbf=True, max_steps=None)
    without = study.evaluate_planner(eps, with_cbf=False, max_steps=None)
    assert with_rows["collision_rate"] == 0.0 and with_rows["success_rate"] == 1.0
    assert without["collision_rate"] == 1.0
