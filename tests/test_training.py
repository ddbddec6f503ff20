"""`ankle train` on budgets of seconds: TensorBoard events, resume after SIGKILL (with no pickle),
bundles that act as the in-memory policy, evaluation listeners that stop a run, seeds, clear
errors for bad hyperparameters, seed lists and mismatched bundles."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from agents.atomic_dir import MARKER, SWAPPING
from agents.checkpoint import find_checkpoint, load_checkpoint, read_state
from agents.policy import PolicyController
from agents.project_config import load_config
from agents.rollout import run_strides
from agents.scenario_runs import load_scenario, scenario_batch
from agents.train_config import load_train_config
from agents.training import build_model, make_training_env, parse_seeds, train, train_seeds
from ankle.cli import main
from configs.schema import ConfigError
from tests.conftest import ROOT

TINY = [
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


def set_args(overrides: list[str]) -> list[str]:
    return [a for kv in overrides for a in ("--set", kv)]


@pytest.fixture(scope="module")
def tiny_cli_run(tmp_path_factory) -> tuple[Path, str, str]:
    """`ankle train` through the CLI with a total (3000) that is not a whole number of rollouts,
    watching `nominal`: the run directory, what the command printed and its progress bar
    (stderr)."""
    run = tmp_path_factory.mktemp("train") / "run"
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(
            ["train", "--config", str(PPO_YAML), "--out", str(run), *set_args(TINY)]
            + ["--set", "total_timesteps=3000", "--set", "eval.watch=[nominal]"]
            # checkpoints at the start and the end only: the episodes, restarted after each
            # checkpoint, run whole (384 steps per env against about 330 for an episode)
            + ["--set", "checkpoint_every_steps=4096"]
        )
    assert code == 0
    return run, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def tiny_run(tiny_cli_run) -> Path:
    return tiny_cli_run[0]


def rebuilt_model(run: Path, work: Path):
    """The run's model rebuilt from train.yaml and loaded from its checkpoint (as --resume does)."""
    from stable_baselines3.common.vec_env import VecNormalize

    tcfg = load_train_config(run / "train.yaml")
    cfg = load_config(run / "config.yaml")
    venv = VecNormalize(make_training_env(cfg, tcfg), gamma=tcfg.hyperparameters.get("gamma", 0.99))
    model = build_model(tcfg, venv, work)
    load_checkpoint(model, find_checkpoint(run))
    return model, venv, cfg


@pytest.mark.slow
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
    assert steps == [8, 1024, 2048, 3072]  # the first step, every 1024, the final step
    rows = (tiny_run / "eval" / "evaluations.csv").read_text().splitlines()
    assert len(rows) == 1 + len(steps)
    for bundle in ("best", "final"):
        info = json.loads((tiny_run / bundle / "bundle.json").read_text())
        assert info["observation"]["names"][0] == "force_rear_kN" and info["algorithm"] == "ppo"
        assert len(info["commit"]) in (40, 7) or info["commit"] == "unknown"


@pytest.mark.slow
def test_a_watched_set_is_logged_at_every_evaluation_and_never_chooses_best(tiny_run: Path):
    """`eval.watch`: the policy on every seed of the watched set at each evaluation, beside the
    baseline on it, in TensorBoard and eval/watched.csv; `best/` follows the evaluation set."""
    acc = EventAccumulator(str(next((tiny_run / "tb").glob("run_*"))))
    acc.Reload()
    watched = [e.value for e in acc.Scalars("watch/nominal/policy_rmse_10_55_deg")]
    evaluated = [e.value for e in acc.Scalars("eval/policy_rmse_10_55_deg")]
    assert [e.step for e in acc.Scalars("watch/nominal/policy_rmse_10_55_deg")] == [8, 1024, 2048, 3072]
    baseline = [e.value for e in acc.Scalars("watch/nominal/baseline_rmse_10_55_deg")]
    assert baseline == pytest.approx([2.47] * 4, abs=0.01)  # feedforward:sensed on the paper's conditions
    with (tiny_run / "eval" / "watched.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["scenario"] for r in rows] == ["nominal"] * 4
    assert [float(r["policy_rmse_10_55_deg"]) for r in rows] == pytest.approx(watched, rel=1e-5)
    assert watched != pytest.approx(evaluated)  # another set, not a copy of the evaluation
    best_step = int(json.loads((tiny_run / "best" / MARKER).read_text())["step"])
    assert evaluated[[8, 1024, 2048, 3072].index(best_step)] == min(evaluated)


@pytest.mark.slow
def test_watching_a_set_does_not_change_what_training_learns(tmp_path: Path):
    """A watched set is only looked at: the same seed trains the same weights with it and
    without it (so a run that watches is the run that does not)."""
    weights = []
    for watch in ("[]", "[validation-nominal]"):
        tcfg = load_train_config(PPO_YAML, [*TINY, "total_timesteps=2048", f"eval.watch={watch}"])
        run = tmp_path / f"watch-{len(watch)}"
        train(run, tcfg, progress=False)
        with np.load(run / "final" / "weights.npz", allow_pickle=False) as npz:
            weights.append({k: npz[k].copy() for k in npz.files})
    assert weights[0].keys() == weights[1].keys()
    assert all(np.array_equal(weights[0][k], weights[1][k]) for k in weights[0])


@pytest.mark.slow
def test_the_cli_notes_the_rounding_and_prints_each_evaluation_once(tiny_cli_run):
    run, out, bar = tiny_cli_run
    assert "total_timesteps=3,000 rounds up to 3,072 steps" in out
    assert "3.07k/3.07k" in bar and "/3.00k" not in bar  # the bar keeps the total it reaches
    assert "n_steps 128 x 8 envs" in out
    final = [line for line in out.splitlines() if line.startswith("step 3,072:")]
    assert len(final) == 1, out
    assert out.index("training PPO") < out.index("note: total_timesteps")
    assert json.loads((find_checkpoint(run) / "state.json").read_text())["num_timesteps"] == 3072


def test_an_existing_out_is_refused_before_the_banner(tmp_path: Path, capsys):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "train.yaml").write_text("x")
    assert main(["train", "--config", str(PPO_YAML), "--out", str(tmp_path / "run")]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "--out" in captured.err and "--resume" in captured.err and captured.err.count("\n") == 1


@pytest.mark.slow
def test_checkpoints_hold_no_pickle(tiny_run: Path):
    ckpt = find_checkpoint(tiny_run)
    names = [MARKER, "best", "params.pt", "state.json", "vecnormalize.json"]  # best/: the bundle as it stood
    assert sorted(p.name for p in ckpt.iterdir()) == names
    payload = torch.load(ckpt / "params.pt", weights_only=True)  # tensors and containers only
    assert set(payload["state_dicts"]) == {"policy", "policy.optimizer"}
    assert not list(tiny_run.rglob("*.pkl")) and not list(tiny_run.rglob("*.zip"))


@pytest.mark.slow
def test_bundle_acts_as_the_in_memory_policy_and_as_sb3_predict(tiny_run: Path, tmp_path: Path):
    model, vecnorm, cfg = rebuilt_model(tiny_run, tmp_path)
    loaded = PolicyController.load(tiny_run / "final", cfg)
    memory = PolicyController.from_model(model, vecnorm, cfg, "ppo")
    obs = np.random.default_rng(0).uniform(-1, 1, (50, 6)).astype(np.float32)
    np.testing.assert_array_equal(loaded.act_on_observation(obs), memory.act_on_observation(obs))
    expected = np.clip(model.predict(vecnorm.normalize_obs(obs), deterministic=True)[0], -1, 1)
    np.testing.assert_allclose(loaded.act_on_observation(obs), expected, atol=1e-6)
    scenario = load_scenario("nominal")
    metrics = [run_strides(scenario_batch(cfg, scenario, [0, 1]), c, 1)[0].metrics for c in (loaded, memory)]
    assert metrics[0] == metrics[1]


@pytest.mark.slow
def test_policy_in_the_environment_and_as_a_controller_see_the_same_observations(tiny_run: Path):
    from envs.ankle_env import SemiActiveAnkleEnv

    cfg = load_config(tiny_run / "config.yaml")
    controller = PolicyController.load(tiny_run / "final", cfg)
    scenario = load_scenario("nominal")
    env_cfg = cfg.env.model_copy(update={"randomisation": scenario.randomisation})
    env = SemiActiveAnkleEnv(cfg, env_cfg)
    obs, _ = env.reset(seed=0)
    actions_env = []
    for _ in range(150):
        action = controller.act_on_observation(obs[None])[0]
        actions_env.append(action[0])
        obs, *_ = env.step(action)
    batch = scenario_batch(cfg, scenario, [0])
    run = run_strides(batch, controller, 2)[0]
    commands = run.column("servo_cmd_deg")[:150]
    half_travel_deg = 0.5 * (cfg.servo.max_deg - cfg.servo.min_deg)
    np.testing.assert_allclose(
        cfg.servo.min_deg + (np.array(actions_env) + 1) * half_travel_deg, commands, atol=1e-4
    )


def start_long_run(run: Path, **popen: object) -> subprocess.Popen:
    """`ankle train` of the tiny configuration with a budget far beyond the test's patience,
    in its own process (to be killed or interrupted), started outside the project."""
    args = [
        sys.executable,
        "-m",
        "ankle.cli",
        "train",
        "--config",
        str(PPO_YAML),
        "--out",
        str(run),
        *set_args([*TINY, "total_timesteps=400000", "eval.watch=[nominal]"]),
    ]
    return subprocess.Popen(args, cwd=run.parent, **popen)


def checkpoint_steps(run: Path) -> int:
    ckpt = find_checkpoint(run)
    return read_state(ckpt)["num_timesteps"] if ckpt is not None else 0


@pytest.mark.slow
def test_killed_run_resumes_with_the_step_count_continuing(tmp_path: Path):
    run = tmp_path / "killed"
    proc = start_long_run(run, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and checkpoint_steps(run) < 1024:  # the first after step 0
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    saved = checkpoint_steps(run)
    assert saved >= 1024
    result = train(run, resume=True, progress=False, overrides=[f"total_timesteps={saved + 2048}"])
    assert result.steps == saved + 2048
    acc = EventAccumulator(str(next((run / "tb").glob("run_*"))))
    acc.Reload()
    steps = [e.step for e in acc.Scalars("eval/policy_rmse_10_55_deg")]
    assert steps[-1] == result.steps and len(list((run / "tb").glob("run_*"))) == 1
    for logged in ("evaluations.csv", "watched.csv"):  # a watched set's rows as its evaluation's
        rows = [int(r.split(",")[0]) for r in (run / "eval" / logged).read_text().splitlines()[1:]]
        assert rows == sorted(set(rows)) and rows[-1] == result.steps  # redone, not repeated


@pytest.mark.slow
def test_resume_after_a_kill_between_the_renames_takes_the_newest(tiny_run: Path, tmp_path: Path):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    ckpt = run / "checkpoints"
    (ckpt / "latest").rename(ckpt / "latest.tmp")  # the new one, complete, not yet renamed
    shutil.copytree(ckpt / "latest.tmp", ckpt / "latest.old")  # the previous one, complete
    (ckpt / "latest.old" / MARKER).write_text(json.dumps({"step": 2048}))
    swap = json.loads((ckpt / "latest.tmp" / MARKER).read_text())["swap"]
    (ckpt / "latest.old" / SWAPPING).write_text(swap)  # what the swap writes before its renames
    result = train(run, resume=True, progress=False, overrides=["total_timesteps=4096"])
    assert result.steps == 4096
    assert sorted(p.name for p in ckpt.iterdir()) == ["latest"]


@pytest.mark.slow
def test_resume_refuses_a_pickle_planted_in_a_checkpoint(tiny_run: Path, tmp_path: Path):
    class Payload:
        def __reduce__(self):
            return (Path.write_text, (tmp_path / "pwned", "code ran"))

    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    params = run / "checkpoints" / "latest" / "params.pt"
    payload = torch.load(params, weights_only=True)
    payload["evil"] = Payload()
    torch.save(payload, params)
    with pytest.raises(ConfigError, match="params.pt: refused"):
        train(run, resume=True, progress=False, overrides=["total_timesteps=4096"])
    assert not (tmp_path / "pwned").exists()


def _shorten_obs_rms(ckpt: Path) -> None:
    state = json.loads((ckpt / "vecnormalize.json").read_text())
    state["obs_rms"]["mean"] = [0.0, 0.0]
    (ckpt / "vecnormalize.json").write_text(json.dumps(state))


def _edit_json(name: str, edit: Callable[[dict], object]) -> Callable[[Path], None]:
    def damage(ckpt: Path) -> None:
        state = json.loads((ckpt / name).read_text())
        edit(state)
        (ckpt / name).write_text(json.dumps(state))

    return damage


@pytest.mark.parametrize(
    "damage, words",
    [
        (lambda c: (c / "params.pt").write_bytes(b"junk"), "params.pt: refused"),
        (lambda c: ((c / "params.pt").unlink(), os.mkfifo(c / "params.pt")), "params.pt: not a regular file"),
        (_edit_json("state.json", lambda s: s.pop("n_updates")), "n_updates=None: allowed a whole"),
        (_edit_json("state.json", lambda s: s.update(num_timesteps=10**40)),
         r"num_timesteps=<integer of about 41 digits>: allowed a whole number 0 <= num_timesteps <= 1e\+12"),
        (_edit_json("state.json", lambda s: s.update(best_rmse_10_55_deg=float("nan"))),
         r"state.json: best_rmse_10_55_deg=nan: allowed a number >= 0 .*not NaN"),
        (_edit_json("vecnormalize.json", lambda s: s["obs_rms"]["var"].__setitem__(0, float("nan"))),
         r"vecnormalize.json: obs_rms.mean/var must be finite"),
        (_edit_json("vecnormalize.json", lambda s: s.update(epsilon=-1)), "vecnormalize.json: epsilon=-1"),
        (lambda c: (c / "state.json").write_text('{"num'), "state.json: unreadable"),
        (lambda c: (c / "vecnormalize.json").write_text("{}"), "vecnormalize.json: malformed"),
        (_shorten_obs_rms, r"vecnormalize.json: obs_rms has shape \(2,\)/\(\d+,\), the env \(\d+,\)"),
    ],
)
def test_a_damaged_checkpoint_is_refused_in_one_line_naming_the_file(tiny_run: Path, tmp_path, damage, words):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    damage(run / "checkpoints" / "latest")
    with pytest.raises(ConfigError, match=words):
        rebuilt_model(run, tmp_path / "work")


@pytest.mark.slow
def test_an_evaluation_listener_hears_every_evaluation_and_can_stop_the_run(tmp_path: Path):
    heard: list[tuple[int, dict]] = []

    def prune_at_the_second(step: int, metrics: dict[str, float]) -> bool:
        heard.append((step, metrics))
        return len(heard) < 2

    tcfg = load_train_config(PPO_YAML, [*TINY, "total_timesteps=8192"])
    result = train(tmp_path / "run", tcfg, progress=False, on_evaluation=[prune_at_the_second])
    assert [s for s, _ in heard] == [8, 1024] and result.stopped_early
    assert result.steps == 1024  # stopped at the step of the second evaluation
    assert {"rmse_10_55_deg", "servo_travel_deg"} <= heard[0][1].keys()
    assert checkpoint_steps(tmp_path / "run") == 0  # mid-rollout: no checkpoint (only at boundaries)
    assert result.best_rmse == min(m["rmse_10_55_deg"] for _, m in heard)


def test_resume_without_a_complete_checkpoint_is_one_line(tmp_path: Path, capsys):
    latest = tmp_path / "run" / "checkpoints" / "latest"
    latest.mkdir(parents=True)
    (latest / "state.json").write_text("{}")  # a checkpoint cut short: no COMPLETE
    assert main(["train", "--resume", str(tmp_path / "run")]) == 2
    assert "no complete checkpoint" in capsys.readouterr().err
    (latest / "model.zip").write_bytes(b"PK")  # an earlier version's pickled checkpoint
    assert main(["train", "--resume", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "does not unpickle" in err and err.count("\n") == 1


def test_bad_hyperparameter_fails_naming_the_key(capsys):
    assert main(["train", "--config", str(PPO_YAML), "--set", "hyperparameters.learnin_rate=0.1"]) == 2
    err = capsys.readouterr().err
    assert "hyperparameters.learnin_rate" in err and "learning_rate" in err and err.count("\n") == 1
    assert main(["train", "--config", str(PPO_YAML), "--set", "hyperparameters.n_steps=-5"]) == 2
    assert "hyperparameters.n_steps=-5: must lie in [1" in capsys.readouterr().err


def test_bad_policy_kwargs_are_refused_before_the_run_directory_is_made(tmp_path: Path, capsys):
    out = tmp_path / "run"
    bogus = ["--set", "policy_kwargs.bogus=1"]
    assert main(["train", "--config", str(PPO_YAML), *bogus, "--out", str(out)]) == 2
    assert "policy_kwargs" in capsys.readouterr().err and not out.exists()  # the corrected rerun may use it


@pytest.mark.parametrize(
    "override, allowed",
    [
        ("pretrain.bogus=1", "allowed here: batch_size, cache_dir"),  # an optional section
        ("training_mixture=[{conditions: nominal, probability: 0.2, x: 1}]", "here: conditions, probability"),
    ],
)
def test_an_unknown_key_inside_an_optional_section_or_a_list_lists_its_keys(override: str, allowed: str):
    with pytest.raises(ConfigError, match=allowed):
        load_train_config(PPO_YAML, [override])


def test_an_empty_yaml_is_refused_rather_than_read_as_all_defaults(tmp_path: Path):
    empty = tmp_path / "empty.yaml"
    empty.write_text("# nothing but a comment\n")
    with pytest.raises(ConfigError, match=r"empty.yaml: empty file; a configuration needs its sections"):
        load_train_config(empty)
    empty.write_text("{}\n")  # said on purpose: all defaults
    assert load_train_config(empty).algorithm == "ppo"


def test_seed_specs():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("0,2,5") == [0, 2, 5]
    assert parse_seeds("3") == [3]
    assert parse_seeds("0-1, 7") == [0, 1, 7]
    for bad in ("", "a", "4-2", "1,1", "-1", "0-", "0-999999", "1;2", "x" * 10_000):
        with pytest.raises(ConfigError, match="--seeds") as err:
            parse_seeds(bad)
        assert len(str(err.value)) < 220


def test_a_bad_seed_spec_is_one_line_exit_2(tmp_path: Path, capsys):
    assert main(["train", "--config", str(PPO_YAML), "--seeds", "0-x", "--out", str(tmp_path / "r")]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1 and "--seeds '0-x'" in captured.err
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_seeds_train_one_run_each_and_resume_per_seed(tmp_path: Path, capsys):
    out = tmp_path / "seeds"
    tcfg = load_train_config(PPO_YAML, [*TINY, "total_timesteps=1024", "eval.every_steps=100000"])
    results = train_seeds(out, tcfg, [3, 5], progress=False)
    assert [r.run_dir for r in results] == [out / "seed-3", out / "seed-5"]
    for seed in (3, 5):
        assert load_train_config(out / f"seed-{seed}" / "train.yaml").seed == seed
        assert (out / f"seed-{seed}" / "final" / MARKER).is_file()
    before = (out / "seed-3" / "final" / "weights.npz").read_bytes()
    assert before != (out / "seed-5" / "final" / "weights.npz").read_bytes()
    seed_5 = (out / "seed-5" / "final" / "weights.npz").read_bytes()
    shutil.rmtree(out / "seed-5")  # killed before seed 5's first checkpoint
    capsys.readouterr()
    assert main(["train", "--resume", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "seed 3 (1 of 2)" in printed and "has finished its 1,024 steps already" in printed
    assert "seed 5 (2 of 2)" in printed
    assert (out / "seed-5" / "final" / "weights.npz").read_bytes() == seed_5  # same seed, same policy
    assert (out / "seed-3" / "final" / "weights.npz").read_bytes() == before


def test_bundle_with_another_observation_is_refused(tmp_path: Path):
    from agents.bundle import save_bundle
    from tests.test_bundle import model_with_random_weights

    cfg = load_config(ROOT / "configs" / "paper.yaml")
    bundle = save_bundle(model_with_random_weights("ppo"), None, cfg, "ppo", tmp_path / "b")
    other = load_config(ROOT / "configs" / "paper.yaml", ["env.observation.last_command=false"])
    expected = "the policy observes 6 terms and the environment lacks last_command;"
    with pytest.raises(ConfigError, match=expected):
        PolicyController.load(bundle, other)


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["sac", "td3"])
def test_off_policy_algorithms_train_checkpoint_resume_and_bundle(tmp_path: Path, algorithm: str):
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
    run = tmp_path / algorithm
    result = train(run, load_train_config(yaml_path, tiny), progress=False)
    assert result.steps == 1200
    ckpt = find_checkpoint(run)
    with np.load(ckpt / "replay_buffer.npz", allow_pickle=False) as npz:
        saved_obs, pos = npz["observations"].copy(), int(npz["pos"])
    assert pos == 1200 // 4 and np.abs(saved_obs[:pos]).sum() > 0
    model, _, cfg = rebuilt_model(run, tmp_path / "rebuilt")
    np.testing.assert_array_equal(model.replay_buffer.observations, saved_obs)
    assert model.replay_buffer.pos == pos and model.num_timesteps == 1200
    resumed = train(run, resume=True, progress=False, overrides=["total_timesteps=1400"])
    assert resumed.steps == 1400
    controller = PolicyController.load(run / "final", cfg)
    assert controller.info["algorithm"] == algorithm


@pytest.mark.slow
def test_bundle_of_a_magnetometer_policy_carries_its_force_models(tmp_path: Path):
    from agents.bundle import save_bundle
    from envs.force_sensing import default_force_models
    from tests.test_bundle import model_with_random_weights

    cfg = load_config(ROOT / "configs" / "paper.yaml", ["sensing.force_model.epochs=50"])
    models = default_force_models(cfg, cfg.sensing.foot, cfg.sensing.force_model)
    cfg.env.observation.force_sensing = "magnetometer"
    bundle = save_bundle(model_with_random_weights("ppo"), None, cfg, "ppo", tmp_path / "bundle")
    info = json.loads((bundle / "bundle.json").read_text())
    assert info["sensing"] == {"force_sensing": "magnetometer", "force_model_dir": "force_model"}
    for module in ("rear", "fore"):
        assert (bundle / "force_model" / module / "weights.npz").read_bytes() == (
            models / module / "weights.npz"
        ).read_bytes()


@pytest.mark.slow
def test_sigterm_saves_a_checkpoint_at_the_step_it_stops(tmp_path: Path):
    """A cluster scheduler's SIGTERM (Ctrl-C's handler is the same, agents/interrupt.py): a
    checkpoint at the next rollout boundary, the step printed, exit status 128 + 15."""
    run = tmp_path / "interrupted"
    proc = start_long_run(run, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and find_checkpoint(run) is None:
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 143, out[-2000:]
    line = next(x for x in out.replace("\r", "\n").splitlines() if x.startswith("interrupted at step"))
    stopped = int(line.split()[3].rstrip(";").replace(",", ""))
    assert f"checkpoint saved at step {stopped:,}" in line and checkpoint_steps(run) == stopped > 0


def test_critic_warmup_holds_the_actor_and_trains_the_critic(tmp_path: Path):
    """During `critic_warmup_steps` PPO's updates leave every actor parameter (log-std
    included) unchanged and move the critic's; afterwards the actor learns again."""
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.callbacks import CriticWarmupCallback

    tcfg = load_train_config(PPO_YAML, [*TINY, "critic_warmup_steps=2048"])
    cfg = load_config(ROOT / "configs" / "paper.yaml")
    model = build_model(tcfg, VecNormalize(make_training_env(cfg, tcfg)), tmp_path)
    warmup = CriticWarmupCallback(tcfg.critic_warmup_steps)

    def snapshot() -> tuple[list[np.ndarray], list[np.ndarray]]:
        policy = model.policy
        actor = [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters()]
        actor.append(policy.log_std)
        critic = [*policy.mlp_extractor.value_net.parameters(), *policy.value_net.parameters()]
        return [p.detach().clone().numpy() for p in actor], [p.detach().clone().numpy() for p in critic]

    venv = model.get_env()
    held: list[tuple[np.ndarray, np.ndarray]] = []

    class FirstRolloutStatistics(BaseCallback):
        def _on_rollout_start(self) -> None:
            if not held:
                held.append((venv.obs_rms.mean.copy(), venv.obs_rms.var.copy()))

        def _on_step(self) -> bool:
            return True

    actor0, critic0 = snapshot()
    # two rollouts of 8 x 128, both inside the warm-up
    model.learn(2048, callback=CallbackList([warmup, FirstRolloutStatistics()]))
    stats0 = held[0]
    actor1, critic1 = snapshot()
    assert all(np.array_equal(a, b) for a, b in zip(actor0, actor1))
    assert not all(np.array_equal(a, b) for a, b in zip(critic0, critic1))
    # the held actor's inputs did not move: observation statistics held, reward scale learnt
    assert np.array_equal(venv.obs_rms.mean, stats0[0]) and np.array_equal(venv.obs_rms.var, stats0[1])
    assert venv.ret_rms.count > 1.0
    model.learn(1024, callback=warmup, reset_num_timesteps=False)
    actor2, _ = snapshot()
    assert not all(np.array_equal(a, b) for a, b in zip(actor1, actor2)) and not warmup.frozen
    assert not np.array_equal(venv.obs_rms.mean, stats0[0])  # the statistics learn again


def test_training_mixture_resolves_scenario_conditions_and_refuses_unknown_ones():
    from agents.training import project_config

    mixed = "training_mixture=[{conditions: validation-nominal, probability: 0.25}]"
    cfg = project_config(load_train_config(PPO_YAML, [mixed]))
    (component,) = cfg.env.randomisation_mixture
    assert component.probability == 0.25 and component.randomisation.body_mass_kg is None
    unknown = load_train_config(PPO_YAML, ["training_mixture=[{conditions: moon, probability: 0.1}]"])
    with pytest.raises(ConfigError, match=r"training_mixture\[0\].conditions='moon': not a scenario set"):
        project_config(unknown)
    too_much = load_train_config(PPO_YAML, [mixed.replace("0.25", "0.6")])
    too_much.training_mixture = too_much.training_mixture * 2
    with pytest.raises(ConfigError, match="probabilities sum to 1.2"):
        project_config(too_much)
    both = load_train_config(PPO_YAML, [mixed])
    both.overrides = [*both.overrides, "env.randomisation_mixture=[{probability: 0.1, randomisation: {}}]"]
    with pytest.raises(ConfigError, match="training_mixture and env.randomisation_mixture"):
        project_config(both)


def test_critic_warmup_is_refused_for_off_policy_algorithms():
    with pytest.raises(ConfigError, match="critic_warmup_steps=100: only for algorithm ppo"):
        load_train_config(ROOT / "configs" / "train" / "sac.yaml", ["critic_warmup_steps=100"])


def test_an_unknown_scenario_set_is_refused_when_the_training_yaml_loads():
    """Refused with the field named, before `ankle train` prints that a run starts."""
    from agents.train_config import load_train_config

    ppo = ROOT / "configs" / "train" / "ppo.yaml"
    with pytest.raises(ConfigError, match="training_scenario: unknown scenario set 'randomized'; valid: "):
        load_train_config(ppo, ["training_scenario=randomized"])
    with pytest.raises(ConfigError, match="eval.scenario: unknown scenario set 'nope'"):
        load_train_config(ppo, ["eval.scenario=nope"])
    with pytest.raises(ConfigError, match=r"eval.watch\[1\]: unknown scenario set 'nominl'"):
        load_train_config(ppo, ["eval.watch=[nominal, nominl]"])
    for field in ("training_scenario", "eval.scenario"):  # held-out reports; it never chooses
        with pytest.raises(ConfigError, match=f"{field}='held-out': a set for reporting only"):
            load_train_config(ppo, [f"{field}=held-out"])


# ---- symlinks planted in a run directory (issue 29, item 8) ----------------------------------


@pytest.mark.parametrize("planted", ["eval/evaluations.csv", "tb"])
def test_resume_refuses_a_symlink_planted_in_the_run_directory(tiny_run: Path, tmp_path: Path, planted: str):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    victim = tmp_path / "victim"
    victim.mkdir() if planted == "tb" else victim.write_text("precious\n")
    shutil.rmtree(run / planted) if planted == "tb" else (run / planted).unlink()
    (run / planted).symlink_to(victim)
    with pytest.raises(ConfigError, match=rf"--resume {run}: {planted} is a symlink out of the directory"):
        train(run, resume=True, progress=False, overrides=["total_timesteps=4096"])
    if planted == "tb":
        assert not any(victim.iterdir())
    else:
        assert victim.read_text() == "precious\n"


def test_run_directory_writes_do_not_follow_a_planted_symlink(tmp_path: Path):
    from agents.atomic_dir import write_file
    from configs.untrusted import open_for_writing

    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    log = tmp_path / "evaluations.csv"
    log.symlink_to(victim)
    with pytest.raises(ConfigError, match="evaluations.csv: a symlink .*refused, not written through"):
        open_for_writing(log, append=True)
    (tmp_path / "train.yaml.tmp").symlink_to(victim)  # the atomic replacement's temporary name
    write_file(tmp_path / "train.yaml", "a: 1\n")
    assert (tmp_path / "train.yaml").read_text() == "a: 1\n" and victim.read_text() == "precious\n"
