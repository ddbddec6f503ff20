"""`ankle sensing ...` end to end with tiny data, bad input, and the layering rule."""

from __future__ import annotations

import ast
from pathlib import Path

from agents.cli import main
from tests.conftest import PAPER_YAML, ROOT


def test_synth_train_eval_classify(tmp_path, capsys):  # noqa: ANN001
    cfg = ["--config", str(PAPER_YAML)]
    data = tmp_path / "gait.csv"
    assert main(["sensing", "synth", *cfg, "--protocol", "gait", "--strides", "3", "--out", str(data)]) == 0
    model = tmp_path / "model"
    assert main(["sensing", "train", *cfg, "--data", str(data), "--out", str(model), "--epochs", "5"]) == 0
    out = capsys.readouterr().out
    assert "validation MSE" in out and "test MAE" in out
    assert main(["sensing", "eval", *cfg, "--model", str(model), "--data", str(data)]) == 0
    assert "% of full scale" in capsys.readouterr().out
    assert (model / "eval.png").stat().st_size > 5000
    assert main(["sensing", "classify", *cfg, "--fore", "626.78", "--rear", "0"]) == 0
    assert capsys.readouterr().out.strip() == "toe-off"


def test_bad_dataset_exits_2_with_file_and_line(tmp_path, capsys):  # noqa: ANN001
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,force_N,m1_x_uT\n0,1,2\n")
    assert main(["sensing", "train", "--data", str(bad), "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "field channels" in err
    assert main(["sensing", "eval", "--model", str(tmp_path), "--data", str(bad)]) == 2
    assert "not a force model" in capsys.readouterr().err


def test_sensing_imports_nothing_else_of_the_project():
    ours = {"envs", "agents", "hardware"}
    for path in Path(ROOT / "sensing").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            )
            assert not any(n.split(".")[0] in ours for n in names), (path, names)
