"""rl-baselines3-zoo: README's train, enjoy and record_video recipe with configs/zoo/ppo.yml,
on a tiny budget."""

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


ALGO_AND_ENV = ["--algo", "ppo", "--env", "SemiActiveAnkleRandomised-v0"]


def run_checked(cmd: list[str], cwd):
    done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=280)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def zoo(module, *args, cwd):
    cmd = [sys.executable, "-m", f"rl_zoo3.{module}", *ALGO_AND_ENV, "--gym-packages", "envs", *args]
    return run_checked(cmd, cwd)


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
    # record_video has no --gym-packages: README's one-liner imports envs first
    launcher = "import envs, runpy; runpy.run_module('rl_zoo3.record_video', run_name='__main__')"
    record_args = ["-f", "logs", "--exp-id", "1", "-n", "150", "-o", "videos"]
    run_checked([sys.executable, "-c", launcher, *ALGO_AND_ENV, *record_args], tmp_path)
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 5_000
