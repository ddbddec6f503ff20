"""rl-baselines3-zoo: README's train and enjoy recipe with configs/zoo/ppo.yml, on a tiny budget."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import pytest

from tests.conftest import ROOT

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(importlib.util.find_spec("rl_zoo3") is None, reason="needs the zoo extra (rl_zoo3)"),
]


def zoo(module, *args, cwd):
    cmd = [
        sys.executable,
        "-m",
        f"rl_zoo3.{module}",
        "--algo",
        "ppo",
        "--env",
        "SemiActiveAnkleRandomised-v0",
        "--gym-packages",
        "envs",
        *args,
    ]
    done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=280)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def test_zoo_trains_and_enjoys_the_ankle(tmp_path):
    conf = str(ROOT / "configs" / "zoo" / "ppo.yml")
    out = zoo(
        "train",
        "-conf",
        conf,
        "-n",
        "2048",
        "-params",
        "n_envs:2",
        "n_steps:512",
        "batch_size:256",
        "-f",
        "logs",
        "--eval-freq",
        "-1",
        "--seed",
        "0",
        cwd=tmp_path,
    )
    run = tmp_path / "logs" / "ppo" / "SemiActiveAnkleRandomised-v0_1"
    assert (run / "SemiActiveAnkleRandomised-v0.zip").is_file(), out[-2000:]
    assert (run / "SemiActiveAnkleRandomised-v0" / "vecnormalize.pkl").is_file()  # normalize: true
    zoo("enjoy", "-f", "logs", "--exp-id", "1", "-n", "250", "--no-render", cwd=tmp_path)
