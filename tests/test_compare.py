"""`ankle compare` end to end on a tiny scenario set, and `ankle bench env` on a tiny budget."""

from __future__ import annotations

import csv

import yaml

from agents.bench import bench_env
from agents.cli import main
from agents.compare import RESULT_COLUMNS
from envs.metrics import METRIC_NAMES
from tests.conftest import PAPER_YAML


def tiny_scenario(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump({
        "description": "two light and heavy subjects", "seeds": {"start": 5, "count": 3},
        "strides": 2, "randomisation": {"body_mass_kg": [50.0, 110.0]},
    }))
    return path


def test_compare_writes_results_summary_plots_and_tensorboard(tmp_path, capsys):
    out, tb = tmp_path / "cmp", tmp_path / "tb"
    code = main([
        "compare", "--config", str(PAPER_YAML), "--controllers", "feedforward,rule-based,fixed:135",
        "--scenarios", f"nominal,{tiny_scenario(tmp_path)}", "--jobs", "2", "--out", str(out),
        "--set", "seed=0", "--tensorboard", str(tb),
    ])
    assert code == 0
    with (out / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == RESULT_COLUMNS and RESULT_COLUMNS[4:] == METRIC_NAMES
    assert len(rows) == 3 * (10 * 3 + 3 * 2)  # controllers x (nominal 10 seeds x 3 + tiny 3 x 2)
    summary = (out / "summary.md").read_text()
    assert "## nominal" in summary and "## tiny" in summary and "| fixed:135 | 3 |" in summary
    for name in ("rmse.png", "trajectories_nominal.png", "trajectories_tiny.png"):
        assert (out / name).stat().st_size > 10_000
    assert list(tb.glob("events.out.tfevents.*"))
    ff = [float(r["rmse_10_55_deg"]) for r in rows
          if r["controller"] == "feedforward" and r["scenario"] == "nominal"]
    assert max(ff) < 3.0  # the paper's Simulation 1 figure


def test_unknown_names_list_the_valid_ones(tmp_path, capsys):
    assert main(["compare", "--controllers", "pid", "--out", str(tmp_path)]) == 2
    assert "valid: feedforward, feedforward:sensed" in capsys.readouterr().err
    assert main(["compare", "--scenarios", "mars", "--out", str(tmp_path)]) == 2
    assert "valid: held-out, nominal, randomised" in capsys.readouterr().err


def test_bench_env_reports_every_subject_with_ratios():
    text = bench_env(repeats=1, single_steps=300, batch_steps=3)
    for name in ("Pendulum-v1", "SemiActiveAnkle-v0", "256 envs", "1024 envs"):
        assert name in text
    assert text.count("x\n") >= 3


def test_compare_reports_the_oracle_gap_and_its_restart_agreement(tmp_path, capsys):
    path = tmp_path / "one.yaml"
    path.write_text(yaml.safe_dump({"seeds": {"start": 0, "count": 2}, "strides": 1}))
    out = tmp_path / "cmp"
    fast = ["controllers.oracle.generations=8", "controllers.oracle.population_per_knot=3",
            "controllers.oracle.knot_spacing_pct=10", "controllers.oracle.polish=false"]
    code = main(["compare", "--controllers", "feedforward,fixed:135,oracle", "--scenarios", str(path),
                 "--jobs", "1", "--out", str(out), *[a for kv in fast for a in ("--set", kv)]])
    assert code == 0
    summary = (out / "summary.md").read_text()
    assert "Oracle optimiser: over 2 ankle-strides its restarts' best RMSE differ by" in summary
    fixed_row = next(line for line in summary.splitlines() if line.startswith("| fixed:135 |"))
    gap = float(fixed_row.split("|")[7].split("±")[0])
    assert gap > 0  # a fixed valve is worse than the oracle
