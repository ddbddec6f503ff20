"""`ankle train` on budgets of seconds: TensorBoard events, resume after SIGKILL, bundles that
act as the in-memory policy, clear errors for bad hyperparameters and mismatched bundles."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from agents.cli import main
from agents.config import ConfigError, load_config
from agents.policy import PolicyController
from agents.rollout import run_strides
from agents.scenarios import load_scenario, scenario_batch
from agents.train_config import load_train_config
from agents.training import train
from tests.conftest import ROOT

TINY = [
    "total_timesteps=3072",
    "n_envs=8",
    "hyperparameters.n_steps=128",
    "hyperparameters.batch_size=256",
    "hyperparameters.n_epochs=1",
    "eval.seeds=2",
    "eval.every_steps=1024",
    "checkpoint_every_steps=1024",
    "torch_threads=1",
]
PPO_YAML = ROOT / "configs" / "train" / "ppo.yaml"


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("train") / "run"
    os.chdir(ROOT)  # the training YAML names configs/paper.yaml relative to the project
    train(run, load_train_config(PPO_YAML, TINY), progress=False)
    return run


def test_run_writes_tensorboard_events_that_tensorboard_reads(tiny_run: Path):
    events = list((tiny_run / "tb").glob("run_*"))
    assert len(events) == 1
    acc = EventAccumulator(str(events[0]), size_guidance={"images": 0, "tensors": 0})
    acc.Reload()
    scalars = acc.Tags()["scalars"]
    for tag in (
        "eval/policy_rmse_10_55_deg",
        "eval/baseline_rmse_10_55_deg",
        "eval/policy_end_stop_hits",
        "eval/policy_servo_travel_deg",
        "eval/policy_rmse_stance_deg",
        "rollout/ep_rew_mean",
    ):
        assert tag in scalars, tag
    assert "eval/trajectory" in acc.Tags()["images"]
    steps = [e.step for e in acc.Scalars("eval/policy_rmse_10_55_deg")]
    assert steps[0] <= 8 and steps[-1] == 3072
    rows = (tiny_run / "eval" / "evaluations.csv").read_text().splitlines()
    assert len(rows) == 1 + len(steps)
    for bundle in ("best", "final"):
        info = json.loads((tiny_run / bundle / "bundle.json").read_text())
        assert info["observation"]["names"][0] == "force_rear_kN" and info["algorithm"] == "ppo"
        assert len(info["commit"]) in (40, 7) or info["commit"] == "unknown"


def test_bundle_acts_exactly_as_the_in_memory_policy(tiny_run: Path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from envs.ankle_env import SemiActiveAnkleEnv

    cfg = load_config(tiny_run / "config.yaml")
    loaded = PolicyController.load(tiny_run / "final", cfg)
    ckpt = tiny_run / "checkpoints" / "latest"
    model = PPO.load(ckpt / "model.zip", device="cpu")
    vecnorm = VecNormalize.load(str(ckpt / "vecnormalize.pkl"), DummyVecEnv([SemiActiveAnkleEnv]))
    memory = PolicyController.from_model(model, vecnorm, cfg, "ppo")
    obs = np.random.default_rng(0).uniform(-1, 1, (50, 6)).astype(np.float32)
    np.testing.assert_array_equal(loaded.act_on_observation(obs), memory.act_on_observation(obs))
    expected = np.clip(model.predict(vecnorm.normalize_obs(obs), deterministic=True)[0], -1, 1)
    np.testing.assert_array_equal(loaded.act_on_observation(obs), expected)
    scenario = load_scenario("nominal")
    metrics = [run_strides(scenario_batch(cfg, scenario, [0, 1]), c, 1)[0].metrics for c in (loaded, memory)]
    assert metrics[0] == metrics[1]


def test_policy_in_the_environment_and_as_a_controller_see_the_same_observations(tiny_run: Path):
    from envs.ankle_env import SemiActiveAnkleEnv

    cfg = load_config(tiny_run / "config.yaml")
    controller = PolicyController.load(tiny_run / "final", cfg)
    scenario = load_scenario("nominal")
    env_cfg = cfg.env.model_copy(update={"randomisation": scenario.randomisation})
    env = SemiActiveAnkleEnv(cfg.dynamics(), env_cfg)
    obs, _ = env.reset(seed=0)
    actions_env = []
    for _ in range(150):
        action = controller.act_on_observation(obs[None])[0]
        actions_env.append(action[0])
        obs, *_ = env.step(action)
    batch = scenario_batch(cfg, scenario, [0])
    run = run_strides(batch, controller, 2)[0]
    commands = run.column("servo_cmd_deg")[:150]
    np.testing.assert_allclose(
        controller.servo_min_deg + (np.array(actions_env) + 1) * 60.0, commands, atol=1e-4
    )


def start_long_run(run: Path, **popen: object) -> subprocess.Popen:
    """`ankle train` of the tiny configuration with a budget far beyond the test's patience,
    in its own process (to be killed or interrupted)."""
    args = [
        sys.executable,
        "-m",
        "hardware.cli",
        "train",
        "--config",
        str(PPO_YAML),
        "--out",
        str(run),
        *[a for kv in TINY for a in ("--set", kv)],
        "--set",
        "total_timesteps=400000",
    ]
    return subprocess.Popen(args, cwd=ROOT, **popen)


def test_killed_run_resumes_with_the_step_count_continuing(tmp_path: Path):
    run = tmp_path / "killed"
    proc = start_long_run(run, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    state = run / "checkpoints" / "latest" / "state.json"
    deadline = time.time() + 120

    def saved_steps() -> int:
        return json.loads(state.read_text())["num_timesteps"] if state.is_file() else 0

    while time.time() < deadline and saved_steps() < 2048:
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    saved = json.loads(state.read_text())["num_timesteps"]
    assert saved >= 2048
    result = train(run, resume=True, progress=False, overrides=[f"total_timesteps={saved + 2048}"])
    assert result["steps"] >= saved + 2048
    acc = EventAccumulator(str(next((run / "tb").glob("run_*"))))
    acc.Reload()
    steps = [e.step for e in acc.Scalars("eval/policy_rmse_10_55_deg")]
    assert steps[-1] == result["steps"] and len(list((run / "tb").glob("run_*"))) == 1


def test_bad_hyperparameter_fails_naming_the_key(capsys):
    assert main(["train", "--config", str(PPO_YAML), "--set", "hyperparameters.learnin_rate=0.1"]) == 2
    err = capsys.readouterr().err
    assert "hyperparameters.learnin_rate" in err and "learning_rate" in err and err.count("\n") == 1
    assert main(["train", "--config", str(PPO_YAML), "--set", "hyperparameters.n_steps=-5"]) == 2
    assert "hyperparameters.n_steps=-5: must lie in [1" in capsys.readouterr().err


def test_bundle_with_another_observation_is_refused(tiny_run: Path):
    cfg = load_config(tiny_run / "config.yaml", ["env.observation.last_command=false"])
    with pytest.raises(ConfigError, match="the policy observes .* but the environment provides"):
        PolicyController.load(tiny_run / "final", cfg)


@pytest.mark.parametrize("algorithm", ["sac", "td3"])
def test_off_policy_algorithms_train_checkpoint_and_bundle(tmp_path: Path, algorithm: str):
    os.chdir(ROOT)
    yaml_path = ROOT / "configs" / "train" / f"{algorithm}.yaml"
    tiny = [
        "total_timesteps=1200",
        "n_envs=4",
        "hyperparameters.learning_starts=200",
        "hyperparameters.buffer_size=5000",
        "hyperparameters.gradient_steps=1",
        "eval.seeds=1",
        "eval.every_steps=600",
        "checkpoint_every_steps=600",
        "torch_threads=1",
    ]
    result = train(tmp_path / algorithm, load_train_config(yaml_path, tiny), progress=False)
    assert result["steps"] >= 1200
    assert (tmp_path / algorithm / "checkpoints" / "latest" / "replay_buffer.pkl").is_file()
    cfg = load_config(tmp_path / algorithm / "config.yaml")
    controller = PolicyController.load(tmp_path / algorithm / "final", cfg)
    assert controller.info["algorithm"] == algorithm


def test_bundle_of_a_magnetometer_policy_carries_its_force_models(tiny_run: Path, tmp_path: Path):
    from stable_baselines3 import PPO

    from agents.policy import save_bundle
    from envs.force_sensing import default_force_models

    cfg = load_config(tiny_run / "config.yaml", ["sensing.force_model.epochs=50"])
    models = default_force_models(cfg.dynamics(), cfg.sensing.foot, cfg.sensing.force_model)
    cfg.env.observation.force_sensing = "magnetometer"
    model = PPO.load(tiny_run / "final" / "model.zip", device="cpu")
    bundle = save_bundle(model, None, cfg, "ppo", tmp_path / "bundle")
    info = json.loads((bundle / "bundle.json").read_text())
    assert info["sensing"] == {"force_sensing": "magnetometer", "force_model_dir": "force_model"}
    for module in ("rear", "fore"):
        assert (bundle / "force_model" / module / "weights.npz").read_bytes() == (
            models / module / "weights.npz"
        ).read_bytes()


def test_ctrl_c_saves_a_checkpoint_at_the_step_it_stops(tmp_path: Path):
    run = tmp_path / "interrupted"
    proc = start_long_run(
        run,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    state = run / "checkpoints" / "latest" / "state.json"
    deadline = time.time() + 120
    while time.time() < deadline and not state.is_file():
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode != 0
    line = next(x for x in out.replace("\r", "\n").splitlines() if x.startswith("interrupted at step"))
    stopped = int(line.split()[3].rstrip(";").replace(",", ""))
    assert json.loads(state.read_text())["num_timesteps"] == stopped
