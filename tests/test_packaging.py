"""The package as a user gets it: `pip install .` (not editable) into a fresh virtual env with
the oldest gymnasium and SB3 the project declares (scripts/constraints-floor.txt), then
`ankle simulate`, `ankle compare --scenarios nominal` and a tiny `ankle train` run from an
empty directory far from the source tree."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from tests.conftest import ROOT

pytestmark = pytest.mark.slow
SOURCE_PARTS = [
    "pyproject.toml", "README.md", "configs", "envs", "agents", "hardware", "sensing", "ankle", "scripts",
]
IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc", "*.egg-info", "runs")


def run(cmd, cwd, timeout=600):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)
    assert done.returncode == 0, f"{cmd}: {done.stdout[-1500:]}\n{done.stderr[-2500:]}"
    return done.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A fresh venv with the project installed from a copy of the source tree (the copy keeps
    the build's scratch files out of the repository)."""
    base = tmp_path_factory.mktemp("pkg")
    source = base / "source"
    source.mkdir()
    for part in SOURCE_PARTS:
        src = ROOT / part
        if src.is_dir():
            shutil.copytree(src, source / part, ignore=IGNORE)
        else:
            shutil.copy2(src, source / part)
    venv = base / "venv"
    run([sys.executable, "-m", "venv", str(venv)], cwd=base)
    pip = [str(venv / "bin" / "python"), "-m", "pip", "install", "-q"]
    run([*pip, "torch==2.13.0"], cwd=base)  # the CPU build on this workplace's disk
    run([*pip, str(source), "-c", str(source / "scripts" / "constraints-floor.txt")], cwd=base)
    shutil.rmtree(source)  # nothing may be read from the source tree after installing
    work = base / "work"
    work.mkdir()
    return venv, work


def test_installed_versions_are_the_floor_and_the_package_is_not_the_source(installed):
    venv, work = installed
    out = run(
        [
            str(venv / "bin" / "python"),
            "-c",
            "import gymnasium, stable_baselines3, envs, configs; "
            "print(gymnasium.__version__, stable_baselines3.__version__, envs.__file__, configs.CONFIG_DIR)",
        ],
        cwd=work,
    )
    gym_version, sb3_version, envs_file, config_dir = out.split()
    assert (gym_version, sb3_version) == ("1.1.0", "2.6.0")
    assert "site-packages" in envs_file and "site-packages" in config_dir and str(ROOT) not in envs_file


def test_simulate_compare_and_train_run_from_an_empty_directory(installed):
    venv, work = installed
    ankle = str(venv / "bin" / "ankle")
    out = run([ankle, "simulate", "--strides", "2", "--out", "sim"], cwd=work)
    assert "rmse_10_55_deg" in out
    strides = json.loads((work / "sim" / "summary.json").read_text())["strides"]
    assert len(strides) == 2 and strides[0]["rmse_10_55_deg"] < 3.0  # Simulation 1, as in the source tree
    out = run(
        [
            ankle,
            "compare",
            "--scenarios",
            "nominal",
            "--controllers",
            "feedforward,rule-based",
            "--jobs",
            "1",
            "--out",
            "cmp",
        ],
        cwd=work,
    )
    assert (work / "cmp" / "results.csv").is_file() and "nominal" in out
    run(
        [
            ankle,
            "train",
            "--config",
            "configs/train/demo.yaml",
            "--out",
            "tr",
            "--set",
            "total_timesteps=1024",
            "--set",
            "n_envs=4",
            "--set",
            "hyperparameters.n_steps=256",
            "--set",
            "hyperparameters.batch_size=256",
            "--set",
            "eval.every_steps=1024",
            "--set",
            "eval.seeds=2",
            "--set",
            "checkpoint_every_steps=1024",
            "--set",
            "torch_threads=1",
        ],
        cwd=work,
        timeout=900,
    )
    assert (work / "tr" / "final" / "bundle.json").is_file()
    run([ankle, "simulate", "--controller", "policy:tr/final", "--out", "sim-policy"], cwd=work)
    assert (work / "sim-policy" / "summary.json").is_file()
