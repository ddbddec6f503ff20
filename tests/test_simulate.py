"""`ankle simulate` end to end, and the paper's Simulation 1 reproduced."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from agents.project_config import load_config
from agents.rollout import TRAJECTORY_COLUMNS
from ankle.cli import main
from tests.conftest import PAPER_YAML


@pytest.mark.slow
def test_simulate_writes_every_artefact(tmp_path):
    out = tmp_path / "run"
    assert main(["simulate", "--config", str(PAPER_YAML), "--controller", "feedforward",
                 "--strides", "2", "--out", str(out)]) == 0
    with (out / "trajectory.csv").open() as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == TRAJECTORY_COLUMNS
    data = np.array(rows[1:], dtype=float)
    assert np.allclose(np.diff(data[:, 0]), 0.01)  # control rate 100 Hz
    summary = json.loads((out / "summary.json").read_text())
    assert [st["stride"] for st in summary["strides"]] == [1, 2]  # numbered as printed and plotted
    assert set(summary["strides"][0]) >= {
        "rmse_10_55_deg", "rmse_stance_deg", "peak_dorsiflexion_deg", "peak_dorsiflexion_pct",
        "end_stop_hits", "servo_travel_deg", "damper_energy_J",
    }
    assert (out / "trajectory.png").stat().st_size > 10_000
    # the resolved config reruns as is
    assert load_config(out / "config.yaml") == load_config(PAPER_YAML)
    assert main(["simulate", "--config", str(out / "config.yaml"), "--out", str(tmp_path / "again"),
                 "--strides", "2"]) == 0
    assert (tmp_path / "again" / "trajectory.csv").read_text() == (out / "trajectory.csv").read_text()


def test_paper_simulation_1_is_reproduced(tmp_path):
    """Angle rises after early stance, follows the reference's dorsiflexion through mid-stance
    (RMSE <= 3 deg over 10-55 %), then returns toward 0 deg while the reference plantarflexes."""
    out = tmp_path / "sim1"
    assert main(["simulate", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())["strides"][0]
    assert summary["rmse_10_55_deg"] <= 3.0
    assert 10.0 < summary["peak_dorsiflexion_deg"] < 20.0
    data = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    pct, theta, ref = data["gait_pct"], data["theta_deg"], data["theta_ref_deg"]
    assert theta[(pct > 30) & (pct < 40)].mean() > 8.0  # risen after early stance
    late = (pct > 70) & (pct < 78)
    assert np.abs(theta[late]).max() < 3.0  # back near 0 deg ...
    assert ref[late].min() < -5.0  # ... while the reference is deep in plantarflexion


def test_fixed_damping_and_bad_controller(capsys, tmp_path):
    never = str(tmp_path / "never")
    assert main(["simulate", "--controller", "fixed:300", "--out", never]) == 2
    assert "0..270" in capsys.readouterr().err
    assert main(["simulate", "--controller", "magic", "--out", never]) == 2
    assert "feedforward" in capsys.readouterr().err
    assert not (tmp_path / "never").exists()


@pytest.mark.parametrize(
    "args, words",
    [
        (["--strides", "0"], ["--strides 0", "at least 1"]),
        (["--strides", "-2"], ["--strides -2", "at least 1"]),
        (["--out", "FILE"], ["is a file", "directory"]),
    ],
)
def test_bad_strides_and_out_are_one_line(tmp_path, capsys, args, words):
    (tmp_path / "FILE").write_text("mine")
    args = [str(tmp_path / a) if a == "FILE" else a for a in args]
    out = [] if "--out" in args else ["--out", str(tmp_path / "run")]
    assert main(["simulate", *args, *out]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Errno" not in err and "Traceback" not in err
    for w in words:
        assert w in err
    assert (tmp_path / "FILE").read_text() == "mine"


def test_several_strides_are_all_plotted_and_labelled():
    from agents.plots import trajectory_figure
    from agents.project_config import load_config as load
    from ankle.simulate import per_stride, simulate

    run = simulate(load(PAPER_YAML, ["gait.stride_variability=1.0"]), "feedforward", 3)
    fig = trajectory_figure(per_stride("feedforward", run))
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert [f"feedforward, stride {k}" for k in (1, 2, 3)] == [x for x in labels if "stride" in x]
    assert len(fig.axes[0].get_lines()) == 4  # the reference and the three strides


def test_calibrate_refuses_zero_iterations(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["calibrate", "--iterations", "0", "--out", str(tmp_path / "cal")])
    assert stop.value.code == 2
    assert "--iterations: 0 must be at least 1" in capsys.readouterr().err
    assert not (tmp_path / "cal").exists()


def test_an_unforeseen_exception_is_one_line_not_a_traceback(capsys, monkeypatch):
    """The last line of defence: whatever no check foresaw reaches the user as one line and
    exit 1 (ANKLE_DEBUG=1 re-raises it for a developer)."""

    def boom(_args) -> int:  # noqa: ANN001
        raise KeyError("a bug")

    monkeypatch.setattr("ankle.cli.cmd_simulate", boom)
    monkeypatch.setattr("ankle.cli._add_simulate", lambda sub: sub.add_parser("boom").set_defaults(func=boom))
    monkeypatch.delenv("ANKLE_DEBUG", raising=False)
    assert main(["boom"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "internal error: KeyError" in err and "Traceback" not in err
    monkeypatch.setenv("ANKLE_DEBUG", "1")
    with pytest.raises(KeyError):
        main(["boom"])


def test_calibrate_says_why_its_result_differs_from_its_last_generation(capsys):
    """Differential evolution's last generation and its result differ by the local polish
    (2.498 against 2.491 once): the polish gets its own line, which the result matches."""
    from ankle.calibrate import calibrate_schedule

    _, rmse = calibrate_schedule(load_config(PAPER_YAML), max_iterations=1, seed=0)
    lines = capsys.readouterr().out.rstrip().splitlines()
    assert lines[0].startswith("  generation   1: best RMSE 10-55 % = ")
    assert lines[-1].endswith(f"= {rmse:.3f} deg")
    if len(lines) > 1:
        assert lines[-1].startswith("  polish (L-BFGS-B from the best candidate)")


def test_a_partial_file_means_paper_yaml_with_its_changes(tmp_path):
    """One rule for whatever a file leaves out: configs/paper.yaml's value. The built-in
    defaults are paper.yaml's (held equal here), so `{}` is the paper's setup and a file
    holding only a damper section (as `ankle damper fit` writes one) simulates at 2.47 deg."""
    from agents.project_config import ProjectConfig

    paper = load_config(PAPER_YAML)
    assert ProjectConfig().model_dump() == paper.model_dump()
    empty = tmp_path / "empty.yaml"
    empty.write_text("{}\n")
    assert load_config(empty) == paper
    damper_only = tmp_path / "damper_fit.yaml"
    damper_only.write_text(
        "damper:\n  fit_A_Ns_per_m: 74.41\n  fit_k_per_deg: 0.02556\n  fit_c_Ns_per_m: 310.47\n"
    )
    out = tmp_path / "damper-only"
    assert main(["simulate", "--config", str(damper_only), "--out", str(out)]) == 0
    rmse = json.loads((out / "summary.json").read_text())["strides"][0]["rmse_10_55_deg"]
    assert round(rmse, 2) == 2.47
