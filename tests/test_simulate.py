"""`ankle simulate` end to end, and the paper's Simulation 1 reproduced."""

from __future__ import annotations

import csv
import json

import numpy as np

from agents.cli import main
from agents.config import load_config
from agents.rollout import TRAJECTORY_COLUMNS
from tests.conftest import PAPER_YAML


def test_simulate_writes_every_artefact(tmp_path):  # noqa: ANN001
    out = tmp_path / "run"
    assert main(["simulate", "--config", str(PAPER_YAML), "--controller", "feedforward",
                 "--strides", "2", "--out", str(out)]) == 0
    with (out / "trajectory.csv").open() as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == TRAJECTORY_COLUMNS
    data = np.array(rows[1:], dtype=float)
    assert np.allclose(np.diff(data[:, 0]), 0.01)  # control rate 100 Hz
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["strides"]) == 2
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


def test_paper_simulation_1_is_reproduced(tmp_path):  # noqa: ANN001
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


def test_fixed_damping_and_bad_controller(capsys):  # noqa: ANN001
    assert main(["simulate", "--controller", "fixed:300", "--out", "/tmp/never"]) == 2
    assert "0..270" in capsys.readouterr().err
    assert main(["simulate", "--controller", "magic", "--out", "/tmp/never"]) == 2
    assert "feedforward" in capsys.readouterr().err
