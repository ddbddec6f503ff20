"""Resuming a training run: a run killed at random instants and resumed each time ends as the
uninterrupted run does (evaluation log, TensorBoard's evaluations, best/ and final/, the step
count); Ctrl-C and SIGTERM stop at a rollout boundary with a checkpoint; a run with no
checkpoint yet starts over; budgets that never train are said so."""

from __future__ import annotations

import os
import random
import shutil
import signal
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from agents.interrupt import Interrupted, StopRequest
from agents.train_config import load_train_config, planned_steps
from agents.training import _say_what_rounds, train
from tests.conftest import ROOT

TRAIN = ROOT / "configs" / "train"
# 8 PPO rollouts of 4 envs x 32 steps; an evaluation every 192 steps (mid-rollout), a
# checkpoint at the first rollout boundary past every 256
SMALL = [
    "n_envs=4",
    "hyperparameters.n_steps=32",
    "hyperparameters.batch_size=64",
    "hyperparameters.n_epochs=1",
    "policy_kwargs.net_arch=[16]",
    "eval.seeds=1",
    "eval.every_steps=192",
    "checkpoint_every_steps=256",
    "torch_threads=1",
    "total_timesteps=1024",
]


class Killed(BaseException):
    """A kill: nothing after it runs, not even the Ctrl-C path's checkpoint."""


class KillAt(BaseCallback):
    """Raises `Killed` at the first step at or past `step` (after that step's evaluation, if
    one was due, wrote its rows and perhaps best/)."""

    def __init__(self, step: int) -> None:
        super().__init__()
        self.step = step

    def _on_step(self) -> bool:
        if self.model.num_timesteps >= self.step:
            raise Killed
        return True


def evaluations_in_tensorboard(run: Path) -> list[tuple[int, float]]:
    acc = EventAccumulator(str(next((run / "tb").glob("run_*"))))
    acc.Reload()
    return [(e.step, e.value) for e in acc.Scalars("eval/policy_rmse_10_55_deg")]


def same_bundle(a: Path, b: Path) -> bool:
    with np.load(a / "weights.npz") as wa, np.load(b / "weights.npz") as wb:
        weights = wa.files == wb.files and all(np.array_equal(wa[k], wb[k]) for k in wa.files)
    return weights and (a / "normalisation.json").read_text() == (b / "normalisation.json").read_text()


@pytest.mark.slow
def test_a_run_killed_at_random_instants_ends_as_the_uninterrupted_run(tmp_path: Path):
    tcfg = load_train_config(TRAIN / "ppo.yaml", SMALL)
    whole = train(tmp_path / "whole", tcfg, progress=False)
    assert whole.steps == planned_steps(tcfg, 0) == 1024
    seed = random.randrange(2**32)
    rng = random.Random(seed)
    # one between an evaluation and the next checkpoint (its row and best/ discarded), one anywhere
    kills = sorted([rng.randrange(196, 256, 4), rng.randrange(4, 1024, 4)])
    run = tmp_path / "killed"
    # killed before its first checkpoint: what a run writes before it, and a stray row
    run.mkdir()
    for name in ("train.yaml", "config.yaml"):
        shutil.copy(tmp_path / "whole" / name, run / name)
    (run / "eval").mkdir()
    (run / "eval" / "evaluations.csv").write_text("step,policy_rmse_10_55_deg\n8,99\n")
    for step in kills:
        with pytest.raises(Killed):
            train(run, resume=True, progress=False, callbacks=[KillAt(step)])
    resumed = train(run, resume=True, progress=False)
    why = f"killed at steps {kills} (random seed {seed})"
    assert resumed.steps == whole.steps, why  # the total stays as it was
    whole_log = (tmp_path / "whole" / "eval" / "evaluations.csv").read_text()
    assert (run / "eval" / "evaluations.csv").read_text() == whole_log, why
    assert evaluations_in_tensorboard(run) == evaluations_in_tensorboard(tmp_path / "whole"), why
    for bundle in ("best", "final"):
        assert same_bundle(run / bundle, tmp_path / "whole" / bundle), (bundle, why)


def test_the_first_signal_asks_for_a_stop_and_the_second_stops_at_once():
    stop = StopRequest()
    with stop.installed():
        with pytest.raises(Interrupted) as outside:  # before training: at once, as Ctrl-C
            os.kill(os.getpid(), signal.SIGTERM)
        assert outside.value.signum == signal.SIGTERM and stop.signum is None
        with stop.deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            assert stop.signum == signal.SIGTERM  # recorded: the run stops at its next boundary
            with pytest.raises(Interrupted):
                os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # put back


@pytest.mark.parametrize("algorithm", ["sac", "td3"])
def test_a_budget_below_learning_starts_is_said_to_train_nothing(algorithm: str, capsys):
    tcfg = load_train_config(TRAIN / f"{algorithm}.yaml", ["total_timesteps=4096"])
    _say_what_rounds(tcfg, planned_steps(tcfg, 0))
    out = capsys.readouterr().out.splitlines()
    assert out == [
        f"note: learning_starts=5,000 >= the 4,096 steps of the run: {algorithm.upper()} makes no "
        "gradient step, and the policy stays as initialised"
    ]
    _say_what_rounds(load_train_config(TRAIN / f"{algorithm}.yaml"), 500_000)
    assert capsys.readouterr().out == ""
