"""The training run's SB3 callbacks, one concern each, composed with SB3's `CallbackList`:

- `EvaluationCallback`: the policy against the baseline on the evaluation scenarios, to
  TensorBoard and eval/evaluations.csv; keeps the best bundle; tells subscribers each result
  and stops training when one asks (a sweep's pruner).
- `CheckpointCallback`: a pickle-free checkpoint (agents/checkpoint.py) at the first rollout
  boundary past every n steps, at the start and at the end, and when a stop is asked for.
- `ProgressCallback`: the progress bar over the planned steps and the run's description in
  TensorBoard (hyperparameters, the configuration as text).
- `CriticWarmupCallback`: PPO's actor held fixed while the critic first learns (a warm start).
The periodic two keep fixed grids of steps counted from 0 (not from the last event, as SB3's
`EveryNTimesteps` does), so that a resumed run meets its events at the steps the uninterrupted
run met them (docs/training.md).
"""

from __future__ import annotations

import csv
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Figure, HParam
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecNormalize
from tqdm import tqdm

from agents.bundle import save_bundle
from agents.checkpoint import rng_untouched, save_checkpoint
from agents.controllers import Controller
from agents.interrupt import Interrupted, StopRequest
from agents.policy import PolicyController
from agents.project_config import ProjectConfig
from agents.rollout import Trajectory, mean_metrics
from agents.scenario_runs import load_scenario, run_scenario
from agents.train_config import TrainConfig
from configs.untrusted import open_for_writing

EVAL_METRICS = ("rmse_10_55_deg", "rmse_stance_deg", "end_stop_hits", "servo_travel_deg")
EVALUATIONS_CSV, WATCHED_CSV = "evaluations.csv", "watched.csv"  # in the run's eval/
NOT_TO_TEXT_LOGS = ("stdout", "log", "json", "csv")
# Told (step, mean metrics) after every evaluation; returning False asks training to stop.
EvaluationListener = Callable[[int, dict[str, float]], bool | None]


@dataclass
class Evaluation:
    """Mean metrics of one controller on the evaluation seeds, and its first-seed run."""

    metrics: dict[str, float]
    example: Trajectory
    scenario: str  # the set's name


def evaluate(
    cfg: ProjectConfig, tcfg: TrainConfig, controller: Controller, watched: str | None = None
) -> Evaluation:
    """The controller on the evaluation set's first `eval.seeds` seeds, or on every seed of
    a `watched` set (one of `eval.watch`)."""
    scenario = load_scenario(watched or tcfg.eval.scenario)
    seeds = scenario.seed_list if watched else scenario.seed_list[: tcfg.eval.seeds]
    runs = run_scenario(cfg, scenario, controller, seeds)
    metrics = mean_metrics([m for run in runs for m in run.metrics])
    return Evaluation(metrics, runs[0], scenario.name)


def append_evaluation(
    path: Path, step: int, result: Evaluation, baseline: Evaluation, scenario: str | None = None
) -> None:
    """One row of eval/evaluations.csv (or, with the watched `scenario` named in a column of
    its own, of eval/watched.csv), flushed and fsynced as written."""
    path.parent.mkdir(parents=True, exist_ok=True)
    new = not path.exists()
    label = [] if scenario is None else [scenario]
    with open_for_writing(path, append=True) as f:
        writer = csv.writer(f)
        if new:
            metrics = [f"{who}_{k}" for who in ("policy", "baseline") for k in EVAL_METRICS]
            writer.writerow(["step", *(["scenario"] * len(label)), *metrics])
        writer.writerow(
            [
                step,
                *label,
                *(f"{result.metrics[k]:.6g}" for k in EVAL_METRICS),
                *(f"{baseline.metrics[k]:.6g}" for k in EVAL_METRICS),
            ]
        )
        f.flush()
        os.fsync(f.fileno())


def next_on_grid(step: int, every: int) -> int:
    """The first multiple of `every` after `step`."""
    return (step // every + 1) * every


class EvaluationCallback(BaseCallback):
    """At the first step of a fresh run, at the first step past each multiple of
    `eval.every_steps` before `total_timesteps`, and at the final step: the policy (the numpy
    actor a bundle of it would run) on the evaluation scenarios, then on each watched set
    (`eval.watch`: logged under watch/NAME/ and in eval/watched.csv, never choosing `best/`).
    Own code rather than SB3's EvalCallback, which runs Gym episodes: this runs the project's
    scenario sets and judges against the baseline controller. An evaluation leaves the RNGs
    as it found them (`rng_untouched`), so it changes nothing in training."""

    def __init__(
        self,
        run_dir: Path,
        cfg: ProjectConfig,
        tcfg: TrainConfig,
        baseline: Evaluation,
        best_rmse: float,
        listeners: tuple[EvaluationListener, ...] = (),
        watched_baselines: dict[str, Evaluation] | None = None,  # eval.watch set -> the baseline on it
        next_step: int = 0,  # the step the next evaluation is due at (a resumed run's checkpoint says)
        guard: Callable[[], None] = lambda: None,  # before writing: raises if the run is no longer ours
    ) -> None:
        super().__init__()
        self.guard = guard
        self.run_dir, self.cfg, self.tcfg, self.baseline = run_dir, cfg, tcfg, baseline
        self.best_rmse = best_rmse
        self.listeners = list(listeners)
        self.watched_baselines = watched_baselines or {}
        self.next_step = next_step
        self.last_line = ""
        self.stop_requested = False

    def subscribe(self, listener: EvaluationListener) -> None:
        self.listeners.append(listener)

    def _on_step(self) -> bool:
        n = self.model.num_timesteps
        if self.next_step <= n < self.tcfg.total_timesteps:  # the last rollout's belongs to the end
            self.run_evaluation()
        return not self.stop_requested

    def _on_training_end(self) -> None:
        if self.model.num_timesteps >= self.tcfg.total_timesteps and not self.stop_requested:
            self.run_evaluation()

    def run_evaluation(self) -> None:
        with rng_untouched():
            self._evaluate()
        self.next_step = next_on_grid(self.model.num_timesteps, self.tcfg.eval.every_steps)

    def _evaluate(self) -> None:
        vecnorm = self.model.get_vec_normalize_env()
        policy = PolicyController.from_model(self.model, vecnorm, self.cfg, self.tcfg.algorithm)
        result = evaluate(self.cfg, self.tcfg, policy)
        watched = [  # (the policy, the baseline) on each watched set
            (evaluate(self.cfg, self.tcfg, policy, ref), base) for ref, base in self.watched_baselines.items()
        ]
        self.guard()  # what follows writes: TensorBoard, best/, the rows
        n = self.model.num_timesteps
        for key in EVAL_METRICS:
            self.logger.record(f"eval/policy_{key}", result.metrics[key])
            self.logger.record(f"eval/baseline_{key}", self.baseline.metrics[key])
            for seen, base in watched:
                self.logger.record(f"watch/{seen.scenario}/policy_{key}", seen.metrics[key])
                self.logger.record(f"watch/{seen.scenario}/baseline_{key}", base.metrics[key])
        from agents.plots import trajectory_figure

        fig = trajectory_figure(
            {"policy": result.example, self.tcfg.eval.baseline: self.baseline.example},
            title=f"step {n:,}: policy against {self.tcfg.eval.baseline} (first evaluation seed)",
        )
        self.logger.record("eval/trajectory", Figure(fig, close=True), exclude=NOT_TO_TEXT_LOGS)
        self.logger.dump(n)
        rmse = result.metrics["rmse_10_55_deg"]
        if rmse < self.best_rmse:
            self.best_rmse = rmse
            save_bundle(self.model, vecnorm, self.cfg, self.tcfg.algorithm, self.run_dir / "best")
        append_evaluation(self.run_dir / "eval" / EVALUATIONS_CSV, n, result, self.baseline)
        for seen, base in watched:
            append_evaluation(self.run_dir / "eval" / WATCHED_CSV, n, seen, base, seen.scenario)
        self.last_line = (
            f"step {n:,}: RMSE 10-55 % policy {rmse:.2f} deg, "
            f"{self.tcfg.eval.baseline} {self.baseline.metrics['rmse_10_55_deg']:.2f}, "
            f"best {self.best_rmse:.2f}"
        )
        for listener in self.listeners:
            if listener(n, dict(result.metrics)) is False:
                self.stop_requested = True


class CheckpointCallback(BaseCallback):
    """A checkpoint that loads without pickle, always between two rollouts (where a rollout
    starts, its predecessor's update done): at the first boundary past each multiple of
    `checkpoint_every_steps`, at the end of training, and at the next boundary after Ctrl-C or
    SIGTERM (`stop`), which then ends the run (`Interrupted`); a fresh run's first, at step 0,
    is written before training starts (agents/training.py). After each one every environment
    starts a new episode (`restart_episodes`), in an uninterrupted run as in a resumed one,
    which cannot continue the episodes that were in flight. Own saving rather than SB3's
    CheckpointCallback, which pickles model.zip, the replay buffer and VecNormalize and counts
    calls rather than steps."""

    def __init__(
        self,
        run_dir: Path,
        tcfg: TrainConfig,
        evaluation: EvaluationCallback,
        stop: StopRequest,
        restart_episodes: Callable[[int], None],
        guard: Callable[[], None] = lambda: None,  # before writing: raises if the run is no longer ours
    ) -> None:
        super().__init__()
        self.guard = guard
        self.run_dir, self.tcfg, self.evaluation, self.stop = run_dir, tcfg, evaluation, stop
        self.restart_episodes = restart_episodes
        self.next_step = 0
        self.saved_at: int | None = None

    def _on_training_start(self) -> None:
        n = self.model.num_timesteps
        self.saved_at = n  # a resumed run's checkpoint, or a fresh run's at step 0
        self.next_step = next_on_grid(n, self.tcfg.checkpoint_every_steps)

    def _on_rollout_start(self) -> None:
        n = self.model.num_timesteps
        if self.stop.signum is not None:
            if self.saved_at != n:
                self.save()
            raise Interrupted(self.stop.signum)
        if n >= self.next_step:
            self.save()
            self.restart_episodes(n)
            self.next_step = next_on_grid(n, self.tcfg.checkpoint_every_steps)

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        if self.model.num_timesteps >= self.tcfg.total_timesteps:  # not mid-rollout (pruned)
            self.save()

    def save(self) -> None:
        self.guard()
        progress = {
            "best_rmse_10_55_deg": self.evaluation.best_rmse,
            "next_evaluation_step": self.evaluation.next_step,
        }
        save_checkpoint(self.model, self.run_dir, progress)
        self.saved_at = self.model.num_timesteps


class _HeldRunningMeanStd(RunningMeanStd):
    """Observation statistics that ignore updates: the held actor's inputs stay as cloned."""

    def update(self, arr: np.ndarray) -> None:
        return None


class CriticWarmupCallback(BaseCallback):
    """PPO's actor (policy network, action head, log-std) held fixed until `warmup_steps`: PPO
    moves the actor along advantages from the critic, and a critic that starts untrained
    beside a cloned actor gives advantages that are noise, which undo the clone in the first
    updates. Frozen parameters get no gradient, so Adam leaves them alone. A rollout that starts
    before `warmup_steps` is followed by a critic-only update. VecNormalize's observation
    statistics are held too (its reward scale still learns, for the critic): statistics that
    drift would move the held actor's inputs, and with them its actions."""

    def __init__(self, warmup_steps: int) -> None:
        super().__init__()
        self.warmup_steps = warmup_steps
        self.frozen = False

    def _hold_observation_statistics(self, held: bool) -> None:
        venv = self.model.get_env()
        if not isinstance(venv, VecNormalize) or not venv.norm_obs:
            return
        stats = venv.obs_rms
        kind = _HeldRunningMeanStd if held else RunningMeanStd
        if type(stats) is not kind:
            replacement = kind(shape=stats.mean.shape)
            replacement.mean, replacement.var, replacement.count = stats.mean, stats.var, stats.count
            venv.obs_rms = replacement

    def actor_parameters(self) -> list:
        policy = self.model.policy
        actor = [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters()]
        return [*actor, policy.log_std]

    def _set_frozen(self, frozen: bool) -> None:
        for parameter in self.actor_parameters():
            parameter.requires_grad_(not frozen)
        self._hold_observation_statistics(frozen)
        self.frozen = frozen

    def _on_training_start(self) -> None:  # before the first rollout's first step
        self._on_rollout_start()

    def _on_rollout_start(self) -> None:  # the update after a rollout uses the flag set here
        frozen = self.model.num_timesteps < self.warmup_steps
        if frozen != self.frozen:
            self._set_frozen(frozen)

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        if self.frozen:
            self._set_frozen(False)


class ProgressCallback(BaseCallback):
    """The progress bar over the steps the run will make, evaluation lines above it, and on
    a fresh run the run's description in TensorBoard."""

    def __init__(self, tcfg: TrainConfig, planned_steps: int, enabled: bool) -> None:
        super().__init__()
        self.tcfg, self.planned_steps, self.enabled = tcfg, planned_steps, enabled
        self.bar: tqdm | None = None

    def on_evaluation(self, evaluation: EvaluationCallback) -> EvaluationListener:
        """A listener that shows `evaluation`'s line above the bar."""

        def show(step: int, metrics: dict[str, float]) -> None:
            if self.bar is not None:
                baseline = evaluation.baseline.metrics["rmse_10_55_deg"]
                self.bar.set_postfix_str(f"eval {metrics['rmse_10_55_deg']:.2f} (ff {baseline:.2f})")
            if self.enabled:
                tqdm.write(evaluation.last_line)

        return show

    def _on_training_start(self) -> None:
        start = self.model.num_timesteps
        self.bar = tqdm(
            total=self.planned_steps,
            initial=start,
            unit="step",
            unit_scale=True,
            desc=f"train {self.tcfg.algorithm}",
            disable=not self.enabled,
            smoothing=0.05,
        )
        if start == 0:
            self._log_run_description()

    def _log_run_description(self) -> None:
        hp = {
            "algorithm": self.tcfg.algorithm,
            "n_envs": self.tcfg.n_envs,
            "seed": self.tcfg.seed,
            "training_scenario": str(self.tcfg.training_scenario),
        }
        hp.update(
            {
                k: v if isinstance(v, int | float | str | bool) else str(v)
                for k, v in self.tcfg.hyperparameters.items()
            }
        )
        self.logger.record(
            "hparams", HParam(hp, {"eval/policy_rmse_10_55_deg": 0.0}), exclude=NOT_TO_TEXT_LOGS
        )
        text = yaml.safe_dump(self.tcfg.model_dump(mode="json"), sort_keys=False)
        self.logger.record("config/train", f"```\n{text}\n```", exclude=NOT_TO_TEXT_LOGS)

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(self.model.num_timesteps - self.bar.n)
        return True

    def _on_training_end(self) -> None:
        self.close()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
