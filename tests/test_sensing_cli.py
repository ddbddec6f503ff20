"""`ankle sensing ...` end to end with tiny data, bad input, and the layering rule."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest

from ankle.cli import main
from sensing.sensing_config import NAMED_RECIPES
from tests.conftest import PAPER_YAML, ROOT

CFG = ["--config", str(PAPER_YAML)]


@pytest.fixture(scope="module")
def gait_model(tmp_path_factory):
    """A gait dataset and a 5-epoch model trained on it."""
    tmp = tmp_path_factory.mktemp("sensing_cli")
    data, model = tmp / "gait.csv", tmp / "model"
    assert main(["sensing", "synth", *CFG, "--protocol", "gait", "--strides", "3", "--out", str(data)]) == 0
    assert main(["sensing", "train", *CFG, "--data", str(data), "--out", str(model), "--epochs", "5"]) == 0
    return data, model


@pytest.mark.slow
def test_synth_train_eval_classify(gait_model, capsys):
    data, model = gait_model
    assert main(["sensing", "eval", *CFG, "--model", str(model), "--data", str(data)]) == 0
    out = capsys.readouterr().out
    assert "% of full scale (" in out and " N, the data's peak); plot" in out  # the scale has its unit
    assert (model / "eval_gait.png").stat().st_size > 5000  # named after the data, not eval.png
    assert not (model / "eval.png").exists()
    assert main(["sensing", "classify", *CFG, "--rear", "0", "--fore", "626.78"]) == 0
    assert capsys.readouterr().out.strip() == "toe-off"


@pytest.mark.slow
def test_eval_refuses_a_unit_mismatch(gait_model, capsys):
    data, model = gait_model
    meta = json.loads((model / "metadata.json").read_text())
    meta["force_unit"] = "eFlesh units"
    other = model.parent / "eflesh_model"
    other.mkdir()
    (other / "metadata.json").write_text(json.dumps(meta))
    (other / "weights.npz").write_bytes((model / "weights.npz").read_bytes())
    assert main(["sensing", "eval", *CFG, "--model", str(other), "--data", str(data)]) == 2
    err = capsys.readouterr().err
    assert "'N'" in err and "eFlesh units" in err and len(err.strip().splitlines()) == 1
    assert not list(other.glob("*.png"))


@pytest.mark.slow
def test_loso_and_walk_report_per_session_and_per_stride(gait_model, tmp_path, capsys):
    import shutil

    data, model = gait_model
    other = tmp_path / "gait2.csv"
    assert main(["sensing", "synth", *CFG, "--protocol", "gait", "--strides", "3", "--seed", "1",
                 "--out", str(other)]) == 0
    assert main(["sensing", "loso", *CFG, "--data", str(data), str(other), "--epochs", "2", "--tare"]) == 0
    out = capsys.readouterr().out
    assert out.count("held out") == 2 and "tare on" in out and "SD" in out
    assert main(["sensing", "loso", *CFG, "--data", str(data), str(other), "--recipe", "cross-session",
                 "--epochs", "2"]) == 0
    out = capsys.readouterr().out
    named = NAMED_RECIPES["cross-session"]
    shape = f"{named.history + 1} frames x 15 -> {' -> '.join(map(str, named.hidden))} -> 1, 2 epochs"
    assert out.count("held out") == 2 and shape in out and "tare on" in out and "validation" in out
    models = tmp_path / "models"
    for module in ("rear", "fore"):
        shutil.copytree(model, models / module)
    png = tmp_path / "walk.png"
    assert main(["sensing", "walk", *CFG, "--strides", "4", "--models", str(models), "--out", str(png)]) == 0
    out = capsys.readouterr().out
    assert "re-zeroing in swing" in out and "tare only" in out and png.stat().st_size > 5000


@pytest.mark.parametrize(
    "argv, words",
    [
        (["train", "--data", "x.csv", "--out", "m", "--epochs", "0"], "--epochs"),
        (["train", "--data", "x.csv", "--out", "m", "--hidden", "abc"], "--hidden"),
        (["train", "--data", "x.csv", "--out", "m", "--hidden", "64,0"], "--hidden"),
        (["synth", "--protocol", "gait", "--strides", "0", "--out", "x.csv"], "--strides"),
        (["classify", "--fore", "nan", "--rear", "100"], "--fore"),
        (["classify", "--fore", "10", "--rear", "-5"], "--rear"),
        (["classify", "--fore", "inf", "--rear", "5"], "--fore"),
        (["classify", "--fore", "6500", "--rear", "5"], "--fore"),  # grams, or a typo: no foot's force
        (["walk", "--drift-uT-per-s", "-1"], "--drift-uT-per-s"),
        (["loso", "--history", "9"], "--history"),
        (["loso", "--history", "-1"], "--history"),
        (["eval", "--model", "m", "--data", "d.csv", "--full-scale", "-5"], "--full-scale"),
        (["eval", "--model", "m", "--data", "d.csv", "--full-scale", "nan"], "--full-scale"),
        (["eval", "--model", "m", "--data", "d.csv", "--full-scale", "0"], "--full-scale"),
        (["synth", "--protocol", "gait", "--seed", "-1", "--out", "x.csv"], "--seed"),
        (["walk", "--seed", "-1"], "--seed"),
        (["loso", "--seed", "x"], "--seed"),
    ],
)
def test_bad_options_exit_2_naming_the_option(argv, words, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["sensing", *argv])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert words in err.splitlines()[-1] and "Traceback" not in err


def test_unknown_recipe_exits_2_naming_the_allowed_ones(capsys):
    assert main(["sensing", "loso", *CFG, "--recipe", "best"]) == 2
    err = capsys.readouterr().err
    assert "--recipe 'best'" in err and "cross-session, paper" in err and len(err.strip().splitlines()) == 1


def test_bad_dataset_exits_2_with_file_and_line(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,force_N,m1_x_uT\n0,1,2\n")
    assert main(["sensing", "train", "--data", str(bad), "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "field channels" in err
    assert main(["sensing", "eval", "--model", str(tmp_path), "--data", str(bad)]) == 2
    assert "not a force model" in capsys.readouterr().err


def test_every_sensing_option_has_help():
    import argparse

    from ankle.cli import build_parser

    parser = build_parser()
    sensing = next(a for a in parser._subparsers._group_actions[0].choices["sensing"]._actions
                   if isinstance(a, argparse._SubParsersAction))
    for name, tool in sensing.choices.items():
        for action in tool._actions:
            if action.option_strings and action.dest != "help":
                assert action.help, (name, action.option_strings)


def test_sensing_imports_nothing_else_of_the_project():
    ours = {"envs", "agents", "hardware"}
    for path in Path(ROOT / "sensing").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            )
            assert not any(n.split(".")[0] in ours for n in names), (path, names)


def test_a_setting_given_for_a_named_recipe_goes_over_its_own():
    from agents.project_config import load_config

    overrides = ["sensing.recipes.cross-session.epochs=400", "sensing.recipes.mine.history=3"]
    cfg = load_config(PAPER_YAML, overrides)
    named = NAMED_RECIPES["cross-session"]
    assert cfg.sensing.recipes["cross-session"] == named.model_copy(update={"epochs": 400})
    assert cfg.sensing.recipes["paper"] == NAMED_RECIPES["paper"]
    assert cfg.sensing.recipes["mine"].history == 3 and cfg.sensing.recipes["mine"].hidden == [64, 32]


@pytest.mark.parametrize("workers", ["abc", "0", "1,0", ","])
def test_sweep_bench_refuses_bad_worker_counts_naming_the_option(workers, capsys):
    """--workers shares the list type of --hidden (defined beside it): argparse names the option."""
    with pytest.raises(SystemExit) as exit_:
        main(["sweep", "bench", "--storage", "sqlite:///unused.db", "--workers", workers])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f"argument --workers: {workers!r}: expected comma-separated worker counts >= 1" in err
    assert "Traceback" not in err


def test_classify_says_why_a_small_force_is_no_contact(capsys):
    """Forces given in kN (0.4 and 0.3) are below the contact threshold: the label says
    no-contact, and a line on stderr says why and that the unit is N."""
    assert main(["sensing", "classify", "--rear", "0.4", "--fore", "0.3"]) == 0
    captured = capsys.readouterr()
    assert captured.out.strip() == "no-contact"
    assert "the total 0.7 N is below sensing.stance.contact_N (50 N)" in captured.err
    assert "0.7 kN is 700 N" in captured.err
    assert main(["sensing", "classify", "--rear", "0", "--fore", "0"]) == 0
    assert capsys.readouterr().err == ""  # an unloaded foot needs no word
