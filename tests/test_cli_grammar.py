"""One command-line grammar: the same flag for the same thing on every command, the older
spellings as aliases, --version, the help text, a missing dependency, and the scenario forms
(random:K, random:A-B) run end to end through ``agents.cli.main``."""

from __future__ import annotations

import argparse
import importlib.metadata
import json
from pathlib import Path

import pytest

import agents.cli
from agents.arguments import HelpFormatter
from agents.cli import build_parser, main
from agents.episode import BatchOptions, Conditions

FAST = ["--duration", "5", "--workers", "1", "--no-progress"]  # 100 steps of 0.05 s


def subparsers() -> dict[str, argparse.ArgumentParser]:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def parse(*argv: str) -> argparse.Namespace:
    return build_parser().parse_args(list(argv))


# ---------------------------------------------------------------------------------------------
# aliases: the older spelling and the canonical one give the same values
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "old, new",
    [
        (["compare", "--method", "cbf"], ["compare", "--filter-method", "cbf"]),
        (["train", "--method", "dcbf:0.1"], ["train", "--filter-method", "dcbf:0.1"]),
        (["sweep", "--method", "cbf,rcbf"], ["sweep", "--methods", "cbf,rcbf"]),
        (["sweep", "--seeds", "0,1,2"], ["sweep", "--seeds", "0", "1", "2"]),
        (["sweep", "--seeds", "0-2"], ["sweep", "--seeds", "0", "1", "2"]),
    ],
)
def test_an_older_spelling_parses_to_the_same_namespace(old, new):
    assert vars(parse(*old)) == vars(parse(*new))


def test_every_older_train_spelling_still_parses():
    from agents.ppo.cli import settings_from_args

    argv = ["--timesteps", "64", "--no-filter", "--method", "cbf", "--no-progress", "--out", "o"]
    s = settings_from_args(parse("train", *argv))
    assert (s.total_timesteps, s.use_filter, s.filter_method, s.progress_bar, s.out) == (
        64, False, "cbf", False, "o"
    )  # fmt: skip
    assert settings_from_args(parse("train", "--filter", "--progress")).use_filter


@pytest.mark.parametrize("command", ["paper", "compare"])
def test_scenario_seed_is_an_alias_of_random_k(command):
    old = Conditions.from_args(parse(command, "--scenario", "random", "--scenario-seed", "7"))
    assert old == Conditions.from_args(parse(command, "--scenario", "random:7"))
    assert Conditions.from_args(parse(command, "--scenario", "random")).scenario == "random:0"


def test_scenario_seed_without_random_is_refused(capsys):
    rc = main(["paper", "--scenario", "paper", "--scenario-seed", "3", "--out", "unused"])
    assert rc == 2
    assert "--scenario-seed goes with --scenario random" in capsys.readouterr().err


def test_the_help_names_the_canonical_flag_and_lists_the_old_one():
    text = subparsers()["compare"].format_help()
    assert "--filter-method CBF" in text
    assert "--method " not in text.split("Older spellings")[0]
    assert "Older spellings, still accepted:" in text and "--method (--filter-method)" in text


def test_sweep_seeds_are_the_shared_grammar():
    from agents.sweep.cli import spec_from_args

    for argv in (["0", "1", "2"], ["0-2"], ["0,1,2"], ["0-1", "2"]):
        spec, _ = spec_from_args(parse("sweep", "--seeds", *argv))
        assert spec == {"seed": [0, 1, 2]}
    spec, _ = spec_from_args(parse("sweep"))  # neither a file nor a factor: the default sweep
    from agents.sweep.grid import DEFAULT_SWEEP

    assert spec == DEFAULT_SWEEP


def test_sweep_mismatch_and_map_error_set_their_factors():
    from agents.sweep import build_grid
    from agents.sweep.cli import spec_from_args

    short, _ = spec_from_args(
        parse("sweep", "--mismatch", "inertia=1.2,damping=0.8", "--map-error", "radius=0.1")
    )
    long, _ = spec_from_args(
        parse("sweep", "--inertia", "1.2", "--damping", "0.8", "--map-radius-error", "0.1")
    )
    assert short == {"inertia": 1.2, "damping": 0.8, "map_radius_error": 0.1}
    assert [c.key for c in build_grid(short).cells] == [c.key for c in build_grid(long).cells]
    with pytest.raises(ValueError, match="inertia: given by --inertia and by --mismatch"):
        spec_from_args(parse("sweep", "--inertia", "1,2", "--mismatch", "inertia=1.1"))


def test_sweep_solver_flags_leave_the_file_alone_unless_given(tmp_path):
    from agents.sweep.cli import spec_from_args

    path = tmp_path / "s.yaml"
    path.write_text("method: [cbf]\ncompile: false\nsolver: ipopt\n")
    spec, _ = spec_from_args(parse("sweep", "--file", str(path)))
    assert spec["compile"] is False and spec["solver"] == "ipopt"
    spec, _ = spec_from_args(parse("sweep", "--methods", "cbf", "--no-compile"))
    assert spec == {"method": "cbf", "compile": False}


@pytest.mark.parametrize("flag", ["--disturbance-scale", "--disturbance"])
def test_sweep_says_what_to_vary_for_a_flag_it_has_no_factor_for(flag, capsys):
    with pytest.raises(SystemExit) as exc:
        parse("sweep", flag, "2")
    assert exc.value.code == 2
    assert f"{flag}: not a sweep factor" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["paper", "compare"])
def test_map_error_backend_and_address_reach_the_run(command):
    args = parse(
        command, "--map-error", "radius=0.1,center=0.05", "--backend", "ray", "--address", "auto"
    )
    conditions = Conditions.from_args(args)
    assert (conditions.map_radius_error, conditions.map_center_error) == (0.1, 0.05)
    engine = BatchOptions.from_args(args).engine()
    assert (engine.kind, engine.workers, engine.address) == ("ray", None, "auto")
    default = BatchOptions.from_args(parse(command)).engine()
    assert (default.kind, default.workers, default.address) == ("auto", None, None)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["paper", "--workers", "0"], "expected a positive integer"),
        (["paper", "--map-error", "radius=-1"], "must be > -1"),
        (["compare", "--map-error", "size=2"], "bad map error 'size=2'"),
        (["paper", "--scenario", "random:5-2"], "empty range of layouts"),
        (["compare", "--scenario", "random:x"], "bad random layout 'random:x'"),
        (["compare", "--random-scenarios", "-1"], "expected an integer >= 0"),
        (["train", "--scenario", "random:0-3"], "a run trains on one scenario"),
    ],
)
def test_bad_values_are_usage_errors_naming_the_flag(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        parse(*argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_train_random_k_is_that_layout_inline():
    from agents.episode import load_scenario

    scenario = parse("train", "--scenario", "random:3").scenario
    assert scenario["name"] == "random-3"
    assert scenario["obstacles"] == load_scenario("random:3").to_dict()["obstacles"]
    assert parse("train", "--scenario", "random").scenario == "random"  # fresh every reset


def test_train_solver_is_a_setting():
    from agents.ppo.cli import settings_from_args
    from agents.ppo.settings import TrainSettings

    assert settings_from_args(parse("train")).solver == "rti"
    s = settings_from_args(parse("train", "--solver", "ipopt"))
    assert s.solver == "ipopt" and "_ipopt_" in s.run_name(10)
    assert "_ipopt_" not in TrainSettings(use_filter=False, solver="ipopt").run_name(10)


# ---------------------------------------------------------------------------------------------
# --version, the help text
# ---------------------------------------------------------------------------------------------


def test_version_is_the_package_version(capsys, monkeypatch):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    version = importlib.metadata.version("auv-safe-gym")
    assert capsys.readouterr().out.strip() == f"auv-safe {version}"

    def not_installed(name):
        raise importlib.metadata.PackageNotFoundError(name)

    import auv_gym

    monkeypatch.setattr(importlib.metadata, "version", not_installed)
    assert agents.cli.package_version() == auv_gym.__version__


def test_every_option_has_help_and_shows_its_default():
    formatter = HelpFormatter("auv-safe")
    for name, parser in subparsers().items():
        for action in parser._actions:
            if action.help == argparse.SUPPRESS or isinstance(action, argparse._HelpAction):
                continue
            assert action.help, f"{name} {action.option_strings}: no help"
            shown = formatter._get_help_string(action)
            if action.default not in (None, False):
                assert "default" in shown, f"{name} {action.option_strings}: default not shown"


@pytest.mark.parametrize("command", ["paper", "compare", "train", "sweep"])
def test_help_is_plain_text_without_absolute_paths(command):
    text = subparsers()[command].format_help()
    for markup in ("``", ":class:", ":meth:", ":func:", ":data:", "~safety"):
        assert markup not in text, markup
    assert str(Path(agents.cli.__file__).parents[1]) not in text
    assert str(Path.cwd()) not in text


def test_train_help_is_grouped():
    text = subparsers()["train"].format_help()
    for title in ("run", "algorithm", "env and scenario", "safety filter",
                  "observation and action", "curriculum", "output"):  # fmt: skip
        assert f"\n{title}:\n" in text, title
    words = " ".join(text.split())
    assert "(default: agents/hyperparams/ppo.yml (package data))" in words
    assert "One training seed (paper, compare and sweep take several: --seeds)" in words


@pytest.mark.parametrize("command", ["paper", "compare", "train", "sweep"])
def test_default_output_is_under_results(command):
    assert parse(command).out.startswith("results/")


# ---------------------------------------------------------------------------------------------
# a subcommand whose import fails
# ---------------------------------------------------------------------------------------------


def test_a_command_whose_import_fails_stays_listed_and_names_the_dependency(monkeypatch, capsys):
    real = agents.cli.import_module

    def without_pandas(name):
        if name == "agents.sweep.cli":
            raise ModuleNotFoundError("No module named 'pandas'", name="pandas")
        return real(name)

    monkeypatch.setattr(agents.cli, "import_module", without_pandas)
    listing = build_parser().format_help()
    assert "sweep" in listing and "unavailable" in listing
    assert main(["sweep", "--methods", "cbf", "--out", "unused"]) == 1
    assert "auv-safe sweep needs pandas: pip install pandas" in capsys.readouterr().err
    assert main(["sweep", "--help"]) == 1  # its own flags are not known without it
    assert "pip install pandas" in capsys.readouterr().err


def test_the_listing_says_what_each_command_registers():
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    listed = {choice.dest: choice.help for choice in sub._choices_actions}
    assert listed == {c.name: c.help for c in agents.cli.COMMANDS}


def test_the_missing_dependency_message_names_the_pip_package():
    from agents.cli import missing_dependency

    exc = ModuleNotFoundError("No module named 'yaml'", name="yaml")
    assert missing_dependency("train", exc) == "auv-safe train needs yaml: pip install pyyaml"
    own = ModuleNotFoundError("No module named 'agents.ppo.cli'", name="agents.ppo.cli")
    assert "pip install -e ." in missing_dependency("train", own)


def test_unknown_flags_are_still_usage_errors(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["paper", "--no-such-flag"])
    assert exc.value.code == 2
    assert "unrecognized arguments: --no-such-flag" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# the scenario forms end to end (in-process, 100 steps each)
# ---------------------------------------------------------------------------------------------


def _runs(out: Path) -> list[dict]:
    return json.loads((out / "results.json").read_text())["runs"]


def test_paper_on_random_k(tmp_path):
    out = tmp_path / "X"
    argv = ["paper", "--methods", "cbf,rcbf", "--seeds", "0", "1", "--scenario", "random:5"]
    assert main([*argv, *FAST, "--out", str(out)]) == 0
    runs = _runs(out)
    assert [(r["method"], r["seed"]) for r in runs] == [
        ("cbf", 0), ("rcbf", 0), ("cbf", 1), ("rcbf", 1)
    ]  # fmt: skip
    assert {r["scenario"] for r in runs} == {"random:5"} and {r["steps"] for r in runs} == {100}
    assert (out / "fig1_paths.png").is_file()


def test_paper_on_a_range_of_random_layouts(tmp_path):
    out = tmp_path / "X"
    argv = ["paper", "--methods", "rcbf", "--seeds", "0", "--scenario", "random:2-3"]
    assert main([*argv, *FAST, "--out", str(out)]) == 0
    assert [(r["scenario"], r["seed"]) for r in _runs(out)] == [("random:2", 0), ("random:3", 0)]


def test_compare_on_random_k(tmp_path):
    out = tmp_path / "X"
    argv = ["compare", "--agents", "scripted,scripted+filter", "--seeds", "0", "1"]
    assert main([*argv, "--scenario", "random:5", *FAST, "--out", str(out)]) == 0
    runs = _runs(out)
    assert [(r["agent"], r["seed"]) for r in runs] == [
        ("scripted", 0), ("scripted+filter", 0), ("scripted", 1), ("scripted+filter", 1)
    ]  # fmt: skip
    assert {r["scenario"] for r in runs} == {"random:5"}
    assert all(0 < r["steps"] <= 100 for r in runs)


def test_compare_on_random_alone_is_layout_0(tmp_path, capsys):
    out = tmp_path / "X"
    argv = ["compare", "--agents", "scripted", "--scenario", "random", *FAST, "--out", str(out)]
    assert main(argv) == 0
    assert "error" not in capsys.readouterr().err
    assert [r["scenario"] for r in _runs(out)] == ["random:0"]


def test_compare_on_a_range_beside_random_scenarios(tmp_path):
    out = tmp_path / "X"
    argv = ["compare", "--agents", "scripted", "--seeds", "0", "1", "--scenario", "random:3-4"]
    assert main([*argv, "--random-scenarios", "1", *FAST, "--out", str(out)]) == 0
    assert [(r["scenario"], r["seed"]) for r in _runs(out)] == [
        ("random:3", 0), ("random:3", 1), ("random:4", 0), ("random:4", 1),  # every seed
        ("random:0", 0),  # --random-scenarios: layout K with seed K
    ]  # fmt: skip


def test_sweep_on_random_k(tmp_path):
    from agents.sweep import STORE_NAME, ResultStore

    out = tmp_path / "X"
    argv = ["sweep", "--methods", "rcbf", "--seeds", "0", "1", "--scenario", "random:5"]
    assert main([*argv, *FAST, "--out", str(out)]) == 0
    rows = ResultStore(out / STORE_NAME).rows()
    assert sorted(r["episode"]["seed"] for r in rows) == [0, 1]
    assert {r["episode"]["scenario"] for r in rows} == {"random:5"}
    assert {r["result"]["steps"] for r in rows} == {100}
