"""`ankle sweep`: the search space, the storages' heartbeats and retries, workers killed during
a trial on PostgreSQL (a throwaway server), SQLite and a journal file, the report, and the
one-line errors. Real Optuna, real training on tiny budgets, real processes; no mocks."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

optuna = pytest.importorskip("optuna", reason="the [sweep] extra (optuna) is not installed")

from optuna.storages import fail_stale_trials  # noqa: E402
from optuna.trial import TrialState  # noqa: E402

from agents.training import project_config  # noqa: E402
from ankle.cli import main  # noqa: E402
from ankle.oracle_gap import gap_closed  # noqa: E402
from ankle.sweep import (  # noqa: E402
    ATTR_SWEEP,
    ATTR_TRIALS,
    _enqueue,
    pop_queued_trial,
    retried_numbers,
    root_number,
    tally,
)
from ankle.sweep_config import ParamSpec, SweepConfig, train_base_path, trial_train_config  # noqa: E402
from ankle.sweep_storage import enable_heartbeat, open_storage  # noqa: E402
from tests.conftest import ROOT  # noqa: E402
from tests.pg_server import PostgresServer, postgres_bindir  # noqa: E402

ANKLE = str(Path(sys.executable).with_name("ankle"))
pytestmark = pytest.mark.filterwarnings("ignore::optuna.exceptions.ExperimentalWarning")

TINY_TRAIN = {
    "training_scenario": "randomised",
    "algorithm": "ppo",
    "total_timesteps": 4096,
    "n_envs": 16,
    "checkpoint_every_steps": 1024,
    "eval": {"scenario": "randomised", "seeds": 2, "every_steps": 2048},
    "torch_threads": 1,
    "hyperparameters": {"learning_rate": 0.0003, "n_steps": 64, "batch_size": 256, "n_epochs": 2},
    "policy_kwargs": {"net_arch": [16]},
}


def write_sweep(tmp_path: Path, trials: int = 4, **extra) -> Path:
    train = tmp_path / "tiny-train.yaml"
    train.write_text(yaml.safe_dump(TINY_TRAIN))
    sweep = {
        "description": "tiny",
        "train": str(train),
        "trials": trials,
        "objective": {"seeds": 2},
        "sampler": {"kind": "random"},
        "pruner": {"kind": "median", "startup_trials": 1},
        "heartbeat": {"interval_s": 1, "grace_s": 4, "max_retry": 2},
        "space": {
            "hyperparameters.learning_rate": {"range": [0.0001, 0.003], "log": True},
            "env.reward.effort_weight_per_deg": {"range": [0.0, 0.005]},
            "seed": {"grid": [0, 1]},
        },
    }
    sweep.update(extra)
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(sweep))
    return path


# --- the search space ---------------------------------------------------------------------


def test_param_spec_kinds_and_their_errors():
    assert ParamSpec(range=(1e-4, 1e-2), log=True).values() == [1e-4, 1e-2]
    assert ParamSpec(range=(1, 8), integer=True).values() == [1, 8]
    nets = ParamSpec(choices=[[16], [32, 32]])
    assert nets.labels() == ["[16]", "[32, 32]"]  # Optuna stores primitives only
    assert nets.decode("[32, 32]") == [32, 32]
    assert ParamSpec(grid=[0, 1, 2]).labels() == [0, 1, 2]
    for bad, words in [
        ({}, "exactly one"),
        ({"range": (1.0, 2.0), "grid": [1]}, "exactly one"),
        ({"range": (2.0, 1.0)}, "exceed"),
        ({"range": (1.0, 1.0)}, "below high"),
        ({"range": (0.0, 1.0), "log": True}, "positive"),
        ({"range": (0.5, 2.0), "integer": True}, "integer bounds"),
        ({"choices": [1, 1]}, "without repeats"),
        ({"grid": [1, 2], "log": True}, "range only"),
    ]:
        with pytest.raises(ValueError, match=words):
            ParamSpec(**bad)


def test_trial_config_routes_training_and_project_keys(tmp_path):
    path = write_sweep(tmp_path)
    sweep = SweepConfig.model_validate(yaml.safe_load(path.read_text()))
    params = {
        "hyperparameters.learning_rate": 0.002,
        "seed": 1,
        "env.reward.effort_weight_per_deg": 0.004,
        "policy_kwargs.net_arch": [8, 8],
    }
    tcfg = trial_train_config(tmp_path / "tiny-train.yaml", sweep, params)
    assert tcfg.hyperparameters["learning_rate"] == 0.002 and tcfg.hyperparameters["n_epochs"] == 2
    assert tcfg.seed == 1 and tcfg.policy_kwargs["net_arch"] == [8, 8]
    assert tcfg.eval.seeds == 2  # the objective's evaluation set
    assert tcfg.overrides == ["env.reward.effort_weight_per_deg=0.004"]
    assert project_config(tcfg).env.reward.effort_weight_per_deg == 0.004


def test_the_seed_grid_sweep_trains_what_make_headline_trains():
    """configs/sweeps/seeds.yaml's trials are `make headline`'s runs: the training file and
    seeds its recipe names, each trial's configuration equal to that seed's run; the recipe's
    comparison takes the runs' own configuration."""
    import re

    from agents.train_config import load_train_config

    recipe = (ROOT / "Makefile").read_text().split("\nheadline:", 1)[1].split("\n\n", 1)[0]
    found = re.search(r"ankle train --config (\S+) --seeds (\d+)-(\d+)", recipe)
    assert found, recipe
    base = ROOT / found.group(1)
    seeds = list(range(int(found.group(2)), int(found.group(3)) + 1))
    sweep_file = ROOT / "configs" / "sweeps" / "seeds.yaml"
    sweep = SweepConfig.model_validate(yaml.safe_load(sweep_file.read_text()))
    assert train_base_path(sweep).resolve() == base.resolve()
    cells = sweep.grid_cells()
    assert [cell["seed"] for cell in cells] == seeds and sweep.trials == len(seeds)
    assert sweep.pruner.kind == "none"  # every seed runs its whole budget, as make headline's
    headline = load_train_config(base)
    for cell in cells:
        trial = trial_train_config(base, sweep, cell)
        assert trial.model_dump() == headline.model_copy(update={"seed": cell["seed"]}).model_dump()
    # the comparison runs under the configuration the runs resolved from headline.yaml: the
    # headline's settings are in its YAML only, never repeated as --set lines in the recipe
    out = re.search(r"--seeds \S+ --out (\S+)", recipe).group(1)
    assert f"--config {out}/seed-0/config.yaml" in recipe and "--set env." not in recipe


def test_queued_trials_cycle_the_grid_and_none_is_created_beyond_them():
    sweep = SweepConfig(trials=5, space={"seed": ParamSpec(grid=[0, 1, 2]), "x": ParamSpec(range=(0.0, 1.0))})
    study = optuna.create_study()
    _enqueue(study, sweep, sweep.n_trials(None))
    seeds = []
    while (trial := pop_queued_trial(study)) is not None:
        seeds.append(sweep.space["seed"].suggest(trial, "seed"))
        assert 0.0 <= sweep.space["x"].suggest(trial, "x") <= 1.0  # sampled, not fixed
        study.tell(trial, 1.0)
    assert seeds == [0, 1, 2, 0, 1]
    assert len(study.trials) == 5


def test_gap_closed_is_compares_share_of_the_baselines_gap_to_the_oracle():
    # compare: closed = 1 - mean(policy - oracle) / mean(baseline - oracle) over paired seeds.
    policy, baseline, oracle = [3.0, 2.6], [4.0, 3.8], [2.0, 2.2]
    mean = lambda xs: sum(xs) / len(xs)  # noqa: E731
    expected = 1.0 - mean([p - o for p, o in zip(policy, oracle)]) / mean(
        [b - o for b, o in zip(baseline, oracle)]
    )
    assert gap_closed(mean(policy), mean(baseline), mean(oracle)) == pytest.approx(expected)
    assert gap_closed(2.0, 2.0, 2.5) is None  # the oracle is no better: no share to close
    assert gap_closed(2.0, 2.04, 2.0) is None  # a gap below MIN_GAP_TO_ORACLE_DEG is noise


# --- heartbeats: a silent trial fails once and is queued once ------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["sqlite", "journal"])
def test_a_silent_trial_fails_by_heartbeat_and_is_queued_again_once(tmp_path, kind):
    url = f"sqlite:///{tmp_path / 's.db'}" if kind == "sqlite" else f"journal:{tmp_path / 's.log'}"
    storage = open_storage(url)
    enable_heartbeat(
        storage, SweepConfig(heartbeat={"interval_s": 1, "grace_s": 2, "max_retry": 1}).heartbeat
    )
    study = optuna.create_study(storage=storage, study_name="hb")
    study.enqueue_trial({"x": 0.25})
    trial = pop_queued_trial(study)
    assert trial.suggest_float("x", 0.0, 1.0) == 0.25
    trial.report(7.0, 100)
    storage.record_heartbeat(trial._trial_id)  # then the worker dies: no more beats
    time.sleep(3.2)  # past the grace period at SQLite's one-second resolution
    other = open_storage(url)  # a second worker looks too
    enable_heartbeat(other, SweepConfig(heartbeat={"interval_s": 1, "grace_s": 2, "max_retry": 1}).heartbeat)
    fail_stale_trials(study)
    fail_stale_trials(optuna.load_study(study_name="hb", storage=other))
    trials = study.get_trials()
    assert [t.state for t in trials] == [TrialState.FAIL, TrialState.WAITING]
    retry = pop_queued_trial(study)
    assert retry.suggest_float("x", 0.0, 1.0) == 0.25  # the same parameters
    frozen = study._storage.get_trial(retry._trial_id)
    assert root_number(frozen) == 0 and frozen.intermediate_values == {100: 7.0}
    assert retried_numbers(study.get_trials()) == {0}


# --- one line and exit 2 -------------------------------------------------------------------


def _one_line_exit_2(capsys, argv: list[str], *words: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err


def test_bad_storage_urls_are_one_line_and_exit_2(tmp_path, capsys):
    sweep = str(write_sweep(tmp_path))
    _one_line_exit_2(
        capsys, ["sweep", "--config", sweep, "--storage", "redis://x", "--study", "s"], "not a storage URL"
    )
    _one_line_exit_2(
        capsys,
        ["sweep", "--config", sweep, "--storage", "postgresql://u:secret@127.0.0.1:1/db", "--study", "s"],
        "cannot open",
        "u:***@",
    )
    _one_line_exit_2(
        capsys,
        ["sweep", "--config", sweep, "--storage", f"journal:{tmp_path}/no/such/dir/j.log", "--study", "s"],
        "does not exist",
    )
    for no_file in ("sqlite:///", "sqlite:///:memory:", "journal:"):  # in memory: lost with the process
        argv = ["sweep", "--config", sweep, "--storage", no_file, "--study", "s"]
        _one_line_exit_2(capsys, argv, "names no file")
    _one_line_exit_2(capsys, ["sweep", "--config", sweep, "--study", "s"], "--storage is needed")


def test_an_unknown_study_is_one_line_and_exit_2(tmp_path, capsys):
    url = f"sqlite:///{tmp_path / 's.db'}"
    optuna.create_study(storage=url, study_name="other")
    _one_line_exit_2(capsys, ["sweep", "--storage", url, "--study", "nope"], "no such study", "other")
    _one_line_exit_2(
        capsys,
        ["sweep", "report", "--storage", url, "--study", "nope", "--out", str(tmp_path / "r")],
        "no such study",
    )
    _one_line_exit_2(
        capsys,
        ["sweep", "report", "--storage", url, "--study", "other", "--out", str(tmp_path / "r")],
        "not an `ankle sweep` study",
    )
    missing = tmp_path / "missing.db"
    _one_line_exit_2(
        capsys,
        ["sweep", "report", "--storage", f"sqlite:///{missing}", "--study", "x", "--out", str(tmp_path)],
        "no such file",
    )
    assert not missing.exists()  # a report reads; it creates no database


@pytest.mark.parametrize(
    "key, spec, words",
    [
        ("hyperparameters.learnin_rate", {"range": [0.1, 0.2]}, "not a PPO hyperparameter"),
        ("env.rewardz.effort", {"choices": [1, 2]}, "unknown key 'env.rewardz'"),
        ("nonsense", {"grid": [1, 2]}, "unknown key 'nonsense'"),
        ("total_timesteps", {"choices": [0, 10]}, "total_timesteps"),
    ],
)
def test_a_space_key_that_is_no_training_or_config_key_is_one_line_and_exit_2(
    tmp_path, capsys, key, spec, words
):
    sweep = write_sweep(tmp_path, space={key: spec})
    url = f"sqlite:///{tmp_path / 's.db'}"
    _one_line_exit_2(
        capsys, ["sweep", "--config", str(sweep), "--storage", url, "--study", "s"], f"space.{key}", words
    )
    assert open_storage(url).get_all_studies() == []  # checked before any study or trial exists


# --- the report ----------------------------------------------------------------------------


@pytest.mark.slow
def test_report_table_plots_and_tensorboard_hparams(tmp_path, capsys):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import plugin_data_pb2

    url = f"sqlite:///{tmp_path / 's.db'}"
    sweep = SweepConfig(
        trials=6,
        space={"lr": ParamSpec(range=(1e-4, 1e-2), log=True), "net": ParamSpec(choices=[[8], [16, 16]])},
    )
    study = optuna.create_study(storage=url, study_name="r")
    study.set_user_attr(ATTR_SWEEP, sweep.model_dump(mode="json"))
    study.set_user_attr(ATTR_TRIALS, 6)
    dists = {
        "lr": optuna.distributions.FloatDistribution(1e-4, 1e-2, log=True),
        "net": optuna.distributions.CategoricalDistribution(["[8]", "[16, 16]"]),
    }
    values = [5.0, 3.5, 4.2, 6.1]
    for i, v in enumerate(values):
        study.add_trial(
            optuna.create_trial(
                params={"lr": 1e-4 * 3**i, "net": ["[8]", "[16, 16]"][i % 2]},
                distributions=dists,
                value=v,
                intermediate_values={0: v + 2, 100: v},
                user_attrs={
                    "run_dir": f"/runs/t{i}",
                    "best_bundle": f"/runs/t{i}/best",
                    "baseline": "feedforward:sensed",
                    "baseline_rmse_10_55_deg": 7.9,
                },
            )
        )
    study.add_trial(
        optuna.create_trial(
            state=TrialState.PRUNED,
            params={"lr": 0.005, "net": "[8]"},
            distributions=dists,
            intermediate_values={0: 9.0},
        )
    )
    out, tb = tmp_path / "report", tmp_path / "tb"
    assert (
        main(
            ["sweep", "report", "--storage", url, "--study", "r", "--out", str(out), "--tensorboard", str(tb)]
        )
        == 0
    )
    text = (out / "report.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert [float(r.split("|")[5]) for r in rows[:4]] == sorted(values)  # best first
    assert "/runs/t1/best" in text and "4 complete, 1 pruned" in text
    assert "`feedforward:sensed` 7.900 deg" in text
    for name in ("optimization_history", "intermediate_values", "parallel_coordinate", "param_importances"):
        assert (out / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    runs = sorted(tb.iterdir())
    assert len(runs) == 5
    acc = EventAccumulator(str(runs[1]))
    acc.Reload()
    content = acc.PluginTagToContent("hparams")["_hparams_/session_start_info"]
    start = plugin_data_pb2.HParamsPluginData.FromString(content).session_start_info
    assert start.hparams["lr"].number_value == pytest.approx(3e-4)
    assert (
        start.hparams["net"].string_value == "[16, 16]" and start.hparams["state"].string_value == "complete"
    )
    assert [e.value for e in acc.Scalars("sweep/objective")] == [5.5, 3.5]


# --- workers killed during a trial ---------------------------------------------------------


# The killed worker on a journal file; on PostgreSQL and SQLite a lost heartbeat, its retry and
# the resume are the paused worker's test below (SIGSTOP past the grace), which also checks
# that nothing is doubled: one test of the path per storage keeps the slow set short.
@pytest.fixture(params=["journal"])
def storage_url(request, tmp_path):
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'study.db'}"
    elif request.param == "journal":
        yield f"journal:{tmp_path / 'study.log'}"
    else:
        if postgres_bindir() is None:
            pytest.skip("PostgreSQL's initdb/pg_ctl are not installed (Debian package postgresql)")
        with PostgresServer() as pg:
            yield pg.url


def _worker(tmp_path: Path, name: str, sweep: Path, url: str) -> tuple[subprocess.Popen, Path]:
    log = tmp_path / f"{name}.log"
    cmd = [
        ANKLE,
        "sweep",
        "--config",
        str(sweep),
        "--storage",
        url,
        "--study",
        "kill",
        "--out",
        str(tmp_path / "runs"),
    ]
    with log.open("w") as f:
        proc = subprocess.Popen(
            cmd,
            stdout=f,
            stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            # A shell's background job ignores SIGINT, and so would the worker: Ctrl-C as in a terminal.
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
    return proc, log


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_worker_killed_during_a_trial_loses_and_doubles_nothing(tmp_path, storage_url):
    sweep = write_sweep(tmp_path, trials=3)
    a, a_log = _worker(tmp_path, "a", sweep, storage_url)
    time.sleep(1.0)  # A creates the study; B joins it
    b, b_log = _worker(tmp_path, "b", sweep, storage_url)
    try:
        killed = _wait_for_checkpointed_trial(storage_url, a, a_log)
        a.send_signal(signal.SIGKILL)
        a.wait(10)
        assert b.wait(300) == 0, b_log.read_text()[-3000:]
    finally:
        for p in (a, b):
            if p.poll() is None:
                p.kill()
                p.wait()
    study = optuna.load_study(study_name="kill", storage=open_storage(storage_url))
    trials = study.get_trials()
    t = tally(study)
    assert (t.running, t.waiting, t.failed) == (0, 0, 0), b_log.read_text()[-3000:]
    assert t.complete + t.pruned == 3 and t.retried == 1
    assert retried_numbers(trials) == {killed}
    outcome: dict[int, list[TrialState]] = {}
    for tr in trials:
        outcome.setdefault(root_number(tr), []).append(tr.state)
    assert sorted(outcome) == [0, 1, 2]  # every queued trial, none beyond them
    for root, states in outcome.items():
        good = [s for s in states if s in (TrialState.COMPLETE, TrialState.PRUNED)]
        assert len(good) == 1, (root, states)  # finished once, never counted twice
    retry = next(tr for tr in trials if root_number(tr) == killed and tr.number != killed)
    assert retry.user_attrs["run_dir"] == trials[killed].user_attrs["run_dir"]
    assert retry.params == trials[killed].params
    assert "resuming" in b_log.read_text()  # the retry continued the killed run's checkpoint
    for tr in trials:
        if tr.state == TrialState.COMPLETE:
            assert (Path(tr.user_attrs["best_bundle"]) / "bundle.json").is_file()
    assert json.loads((tmp_path / "runs" / "study.json").read_text())["study"] == "kill"


def test_joining_with_another_sweep_or_size_is_one_line_and_exit_2(tmp_path, capsys):
    from ankle.sweep import open_study
    from ankle.sweep_config import load_sweep_config

    url = f"sqlite:///{tmp_path / 's.db'}"
    first = write_sweep(tmp_path, trials=4)
    _, study, _ = open_study(url, "s", load_sweep_config(first), None)
    assert len(study.get_trials(states=(TrialState.WAITING,))) == 4
    other = tmp_path / "other"
    other.mkdir()
    changed = write_sweep(other, trials=4, pruner={"kind": "none"})
    _one_line_exit_2(
        capsys, ["sweep", "--config", str(changed), "--storage", url, "--study", "s"], "at 'pruner.kind'"
    )
    _one_line_exit_2(capsys, ["sweep", "--storage", url, "--study", "s", "--trials", "9"], "holds 4 trials")
    assert len(study.get_trials()) == 4  # nothing queued twice


@pytest.mark.slow
def test_reference_scores_are_evaluated_once_and_kept_in_the_study(tmp_path):
    from agents.callbacks import evaluate
    from agents.registry import make_controller
    from ankle.sweep import reference_rmse

    sweep = SweepConfig.model_validate(yaml.safe_load(write_sweep(tmp_path).read_text()))
    tcfg = trial_train_config(tmp_path / "tiny-train.yaml", sweep, {})
    cfg = project_config(tcfg)
    direct = evaluate(cfg, tcfg, make_controller("feedforward:sensed", cfg)).metrics["rmse_10_55_deg"]
    study = optuna.create_study()
    assert reference_rmse(study, tcfg, "feedforward:sensed") == pytest.approx(direct)
    (key,) = study.user_attrs
    study.set_user_attr(key, 123.0)  # the kept value is what every later call (any worker) reads
    assert reference_rmse(study, tcfg, "feedforward:sensed") == 123.0
    other = trial_train_config(
        tmp_path / "tiny-train.yaml", sweep, {"env.reward.effort_weight_per_deg": 0.002}
    )
    reference_rmse(study, other, "feedforward:sensed")
    assert len(study.user_attrs) == 2  # another project configuration, another entry


def _wait_for_checkpointed_trial(url: str, proc: subprocess.Popen, log: Path) -> int:
    """The number of a trial `proc` runs once its run directory holds a checkpoint."""
    from agents.checkpoint import find_checkpoint

    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
        try:
            study = optuna.load_study(study_name="kill", storage=open_storage(url))
        except Exception:  # not created yet
            continue
        for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            mine = t.user_attrs.get("worker", "").endswith(f":{proc.pid}")
            if mine and find_checkpoint(Path(t.user_attrs["run_dir"])) is not None:
                return t.number
    raise AssertionError(f"the worker never ran a trial to a checkpoint:\n{log.read_text()[-3000:]}")


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_ctrl_c_saves_the_run_and_queues_its_trial_again(tmp_path):
    url = f"journal:{tmp_path / 'study.log'}"
    sweep = write_sweep(tmp_path, trials=1)
    a, a_log = _worker(tmp_path, "a", sweep, url)
    try:
        number = _wait_for_checkpointed_trial(url, a, a_log)
        a.send_signal(signal.SIGINT)
        assert a.wait(120) == 130, a_log.read_text()[-3000:]
    finally:
        if a.poll() is None:
            a.kill()
            a.wait()
    assert "ankle: interrupted" in a_log.read_text()
    study = optuna.load_study(study_name="kill", storage=open_storage(url))
    states = [t.state for t in study.get_trials()]
    assert states == [TrialState.FAIL, TrialState.WAITING]  # stopped at once, not left running
    b, b_log = _worker(tmp_path, "b", sweep, url)
    assert b.wait(300) == 0, b_log.read_text()[-3000:]
    assert "resuming" in b_log.read_text()
    retry = study.get_trials()[1]
    assert root_number(retry) == number and retry.state in (TrialState.COMPLETE, TrialState.PRUNED)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_bench_measures_trials_per_hour_on_fresh_studies(tmp_path):
    from ankle.sweep_bench import bench_workers, format_rows

    url = f"sqlite:///{tmp_path / 'bench.db'}"
    start = time.monotonic()
    rows = bench_workers(url, str(write_sweep(tmp_path, pruner={"kind": "none"})), [1], 2, tmp_path / "bench")
    elapsed = time.monotonic() - start
    (row,) = rows
    assert row.workers == 1 and row.trials == 2 and 0 < row.wall_s <= elapsed
    assert row.trials_per_hour == pytest.approx(3600 * 2 / row.wall_s)
    assert 0 < row.mean_trial_s < row.wall_s
    (name,) = [s.study_name for s in open_storage(url).get_all_studies()]
    assert name.endswith("-1w") and "1 worker(s)" in format_rows(rows, url)


def test_pruning_spares_the_first_evaluation_and_the_last(tmp_path):
    from ankle.sweep import TrialReporter, make_pruner

    sweep = SweepConfig(trials=3, pruner={"kind": "median", "startup_trials": 1, "warmup_evaluations": 1})
    study = optuna.create_study(pruner=make_pruner(sweep))
    good = study.ask()
    for step in (10, 100, 200):
        good.report(1.0, step)
    study.tell(good, 1.0)
    early = TrialReporter(study.ask(), sweep, total_steps=200)
    assert early(10, {"rmse_10_55_deg": 5.0}) is True  # the untrained policy's evaluation
    assert early(100, {"rmse_10_55_deg": 5.0}) is False and early.pruned  # worse than the median
    late = TrialReporter(study.ask(), sweep, total_steps=200)
    assert late(10, {"rmse_10_55_deg": 5.0}) is True
    assert late(200, {"rmse_10_55_deg": 5.0}) is True and not late.pruned  # at its end: complete
    assert late.objective() == 5.0 and early.objective() == 5.0


def test_the_closing_hint_names_the_storage_used_and_hides_its_password():
    from ankle.sweep_commands import report_hint

    hint = report_hint("sqlite:///runs/sweeps/demo.db", "demo", Path("runs/sweeps/demo"))
    assert hint.endswith("ankle sweep report --storage sqlite:///runs/sweeps/demo.db --study demo "
                         "--out runs/sweeps/demo/report")
    hint = report_hint("postgresql://ankle:s3cret@db:5432/ankle", "seeds", Path("out dir"))
    assert "s3cret" not in hint and "--storage 'postgresql://ankle:***@db:5432/ankle'" in hint
    assert "--out 'out dir/report'" in hint and "put the password back" in hint


# --- the storage password (issue 29, item 10) ----------------------------------------------


@pytest.mark.parametrize(
    ("url", "bare", "password", "shown"),
    [
        ("postgresql://u:s%40cret@h:5/db", "postgresql://u@h:5/db", "s@cret", "postgresql://u:***@h:5/db"),
        ("postgresql://u@h/db?password=s3cret&sslmode=require", "postgresql://u@h/db?sslmode=require",
         "s3cret", "postgresql://u@h/db?password=***&sslmode=require"),
        ("postgresql://u@h/db?sslmode=require&password=s3cret", "postgresql://u@h/db?sslmode=require",
         "s3cret", "postgresql://u@h/db?sslmode=require&password=***"),
        ("postgresql://u@h/db", "postgresql://u@h/db", None, "postgresql://u@h/db"),
        ("postgresql://u:s3cret@h/db?application_name=a@b", "postgresql://u@h/db?application_name=a@b",
         "s3cret", "postgresql://u:***@h/db?application_name=a@b"),  # an '@' past the host is not its end
        ("sqlite:///x.db", "sqlite:///x.db", None, "sqlite:///x.db"),
    ],
)
def test_a_password_in_either_url_form_is_split_off_and_redacted(url, bare, password, shown):
    from ankle.sweep_storage import redacted, split_password, worker_environment

    assert split_password(url) == (bare, password)
    assert redacted(url) == shown
    command_url, env = worker_environment(url)
    assert command_url == bare and env.get("PGPASSWORD") == (password or os.environ.get("PGPASSWORD"))


@pytest.mark.parametrize(
    "url",
    [
        "postgresql://u:s3cret@127.0.0.1:1/db",  # nothing listens: libpq's error
        "postgresql://u@127.0.0.1:1/db?password=s3cret",
        "postgresql://u:s3cret@127.0.0.1:notaport/db",  # SQLAlchemy's parse error quotes the URL
    ],
)
def test_no_error_line_prints_the_storage_password(tmp_path, capsys, url):
    sweep = str(write_sweep(tmp_path))
    _one_line_exit_2(capsys, ["sweep", "--config", sweep, "--storage", url, "--study", "s"], "--storage")
    assert main(["sweep", "report", "--storage", url, "--study", "s", "--out", str(tmp_path / "r")]) == 2
    assert "s3cret" not in capsys.readouterr().err


@pytest.mark.slow
def test_the_password_is_read_from_pgpassword_or_pgpass_as_postgresqls_tools_do(tmp_path, monkeypatch):
    if postgres_bindir() is None:
        pytest.skip("PostgreSQL's initdb/pg_ctl are not installed (Debian package postgresql)")
    from configs.schema import ConfigError

    monkeypatch.delenv("PGPASSWORD", raising=False)
    monkeypatch.setenv("PGPASSFILE", str(tmp_path / "none"))
    with PostgresServer(password="pw:with@odd/chars") as pg:
        with pytest.raises(ConfigError, match="cannot open") as err:
            open_storage(pg.url)  # no password anywhere: refused in one line
        assert "\n" not in str(err.value)
        monkeypatch.setenv("PGPASSWORD", "pw:with@odd/chars")
        open_storage(pg.url).get_all_studies()
        monkeypatch.delenv("PGPASSWORD")
        pgpass = tmp_path / "pgpass"
        pgpass.write_text(f"127.0.0.1:{pg.port}:postgres:sweep:pw\\:with@odd/chars\n")
        pgpass.chmod(0o600)
        monkeypatch.setenv("PGPASSFILE", str(pgpass))
        open_storage(pg.url).get_all_studies()
        monkeypatch.setenv("PGPASSFILE", str(tmp_path / "none"))
        with_password = pg.url.replace("sweep@", "sweep:pw%3Awith%40odd%2Fchars@")
        open_storage(with_password).get_all_studies()  # in the URL still works


def small_study(metric: str = "rmse_10_55_deg") -> tuple[optuna.Study, SweepConfig]:
    """An in-memory study of three complete trials with a learning-rate parameter."""
    sweep = SweepConfig(trials=3, space={"lr": ParamSpec(range=(1e-4, 1e-2), log=True)},
                        objective={"metric": metric, "scenario": "validation"})
    study = optuna.create_study(direction=sweep.objective.direction)
    dist = {"lr": optuna.distributions.FloatDistribution(1e-4, 1e-2, log=True)}
    for i, v in enumerate([5.0, 3.5, 4.2]):
        study.add_trial(optuna.create_trial(
            params={"lr": 1e-4 * 3**i}, distributions=dist, value=v, intermediate_values={0: v + 2, 100: v},
            user_attrs={"baseline": "feedforward:sensed", "baseline_rmse_10_55_deg": 7.9},
        ))
    return study, sweep


@pytest.mark.parametrize("metric", ["rmse_10_55_deg", "gap_closed"])
def test_sweep_plots_name_the_metric_and_draw_the_baseline(metric):
    """Optuna's plots say "Objective Value"; the report's name the metric, the set and the unit,
    and draw the baseline's level (its RMSE, or 0 of the gap closed)."""
    import matplotlib.pyplot as plt
    from optuna.visualization import matplotlib as ovm

    from ankle.sweep_report import label_objective

    study, sweep = small_study(metric)
    for name, plot in (("optimization_history", ovm.plot_optimization_history),
                       ("intermediate_values", ovm.plot_intermediate_values)):
        ax = plot(study)
        label_objective(ax.figure, name, study, sweep)
        assert "Objective Value" not in ax.get_ylabel() and "on validation" in ax.get_ylabel()
        assert ("[deg]" in ax.get_ylabel()) == (metric == "rmse_10_55_deg")
        levels = [line.get_ydata()[0] for line in ax.get_lines() if line.get_linestyle() == "--"]
        assert levels == [7.9 if metric == "rmse_10_55_deg" else 0.0]
        plt.close(ax.figure)


def _wait_for(what: str, condition, procs: list[subprocess.Popen], logs: list[Path], timeout_s: float = 120):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = condition()
        if found is not None and found is not False:
            return found
        if any(p.poll() is not None for p in procs):
            break
        time.sleep(0.2)
    raise AssertionError(f"never {what}:\n" + "\n".join(log.read_text()[-2000:] for log in logs))


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("kind", ["postgresql", "sqlite"])
def test_a_paused_worker_wakes_to_find_its_trial_taken_and_stops_without_writing(tmp_path, kind):
    """Worker A is stopped (SIGSTOP) past the heartbeat's grace; B fails A's trial, queues it
    again, takes the retry and waits for the run directory's lock, which the paused A holds;
    A is continued (SIGCONT), finds its trial taken at its next write and stops without
    writing; B resumes the run and finishes it. One row per evaluation, one finished trial."""
    if kind == "postgresql" and postgres_bindir() is None:
        pytest.skip("PostgreSQL's initdb/pg_ctl are not installed (Debian package postgresql)")
    with contextlib.ExitStack() as stack:
        pg = stack.enter_context(PostgresServer()) if kind == "postgresql" else None
        url = pg.url if pg is not None else f"sqlite:///{tmp_path / 's.db'}"
        sweep = write_sweep(
            tmp_path, trials=1, pruner={"kind": "none"}, overrides=["total_timesteps=4096"],
            heartbeat={"interval_s": 1, "grace_s": 2, "max_retry": 2},
        )
        a, a_log = _worker(tmp_path, "a", sweep, url)
        stack.callback(lambda: a.poll() is None and (a.kill(), a.wait()))
        _wait_for("the study created", lambda: "created study" in a_log.read_text(), [a], [a_log])
        b, b_log = _worker(tmp_path, "b", sweep, url)  # joins and waits: A holds the one trial
        stack.callback(lambda: b.poll() is None and (b.kill(), b.wait()))
        evaluations = tmp_path / "runs" / "trial-0000" / "eval" / "evaluations.csv"
        _wait_for("a first evaluation", lambda: evaluations.is_file(), [a], [a_log])
        a.send_signal(signal.SIGSTOP)
        waiting = "waiting for it to stop"
        _wait_for("B waiting for the lock", lambda: waiting in b_log.read_text(), [b], [b_log])
        a.send_signal(signal.SIGCONT)
        assert a.wait(120) == 0, a_log.read_text()[-3000:]
        assert b.wait(300) == 0, b_log.read_text()[-3000:]
        study = optuna.load_study(study_name="kill", storage=open_storage(url))
        trials = study.get_trials()
    a_text, b_text = a_log.read_text(), b_log.read_text()
    assert "trial 0: given to another worker" in a_text and "stopped without writing" in a_text
    for text in (a_text, b_text):
        assert "Traceback" not in text and "UpdateFinishedTrialError" not in text.split("stopped without")[-1]
    assert [t.state for t in trials] == [TrialState.FAIL, TrialState.COMPLETE]
    assert retried_numbers(trials) == {0} and root_number(trials[1]) == 0
    assert trials[1].params == trials[0].params
    assert trials[1].user_attrs["run_dir"] == trials[0].user_attrs["run_dir"]
    assert "resuming" in b_text  # the retry continued the paused attempt's checkpoint
    steps = [int(row.split(",")[0]) for row in evaluations.read_text().splitlines()[1:]]
    assert steps == sorted(set(steps)) and steps[-1] == 4096  # no evaluation twice
    assert json.loads((evaluations.parent.parent / "fence.json").read_text())["token"] == 1
