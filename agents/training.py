"""`ankle train`: Stable-Baselines3 on the ankle environment, headless, resumable, reviewed in
TensorBoard and judged against the feedforward schedule throughout.

Run directory:
    train.yaml, config.yaml   the training and the resolved project configuration
    tb/                       TensorBoard events (SB3's scalars, evaluations, trajectory figure,
                              hparams, the configuration as text)
    checkpoints/latest/       model.zip, vecnormalize.pkl, (replay_buffer.pkl), state.json:
                              replaced atomically every `checkpoint_every_steps`
    best/, final/             policy bundles (agents/policy.py); best by evaluation RMSE 10-55 %
    eval/evaluations.csv      one row per evaluation, flushed as written
`--resume RUN_DIR` rebuilds the environment, loads the latest checkpoint and continues the step
count and the TensorBoard curves; at most one checkpoint interval of training is lost.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Figure, HParam
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor, VecNormalize
from tqdm import tqdm

from agents.config import ConfigError, ProjectConfig, dump_config, load_config
from agents.controllers import Controller
from agents.bundle import save_bundle
from agents.policy import PolicyController
from agents.registry import make_controller
from agents.rollout import Trajectory, mean_metrics
from agents.scenarios import load_scenario, run_scenario
from agents.train_config import TrainConfig, algorithm_class, load_train_config
from agents.vec_env import SB3VecEnv
from envs.ankle_env import SemiActiveAnkleEnv
from envs.vector_env import AnkleVectorEnv

EVAL_METRICS = ("rmse_10_55_deg", "rmse_stance_deg", "end_stop_hits", "servo_travel_deg")
NOT_TO_TEXT_LOGS = ("stdout", "log", "json", "csv")


def project_config(tcfg: TrainConfig) -> ProjectConfig:
    """The project configuration the policy trains under (training scenario applied)."""
    cfg = load_config(tcfg.project_config, tcfg.overrides)
    if tcfg.training_scenario:
        cfg.env.randomisation = load_scenario(tcfg.training_scenario).randomisation
    return cfg


def make_training_env(cfg: ProjectConfig, tcfg: TrainConfig) -> VecEnv:
    """The batched environment through the SB3 adapter, or SB3's DummyVecEnv over single
    environments (for comparison); episode statistics by VecMonitor; seeded."""
    if tcfg.vectorization == "batched":
        venv: VecEnv = SB3VecEnv(AnkleVectorEnv(tcfg.n_envs, cfg.dynamics(), cfg.env))
    else:
        venv = DummyVecEnv([lambda: SemiActiveAnkleEnv(cfg.dynamics(), cfg.env)] * tcfg.n_envs)
    venv = VecMonitor(venv)
    venv.seed(tcfg.seed)
    return venv


@dataclass
class Evaluation:
    """Mean metrics of one controller on the evaluation seeds, and its first-seed run."""

    metrics: dict[str, float]
    example: Trajectory


def evaluate(cfg: ProjectConfig, tcfg: TrainConfig, controller: Controller) -> Evaluation:
    scenario = load_scenario(tcfg.eval.scenario)
    seeds = scenario.seed_list[: tcfg.eval.seeds]
    runs = run_scenario(cfg, scenario, controller, seeds)
    metrics = mean_metrics([m for run in runs for m in run.metrics])
    return Evaluation(metrics, runs[0])


def _replace_dir(tmp: Path, final: Path) -> None:
    """Swap a fully written directory into place (a kill mid-way leaves the old one whole)."""
    old = final.with_name(final.name + ".old")
    shutil.rmtree(old, ignore_errors=True)
    if final.exists():
        final.rename(old)
    tmp.rename(final)
    shutil.rmtree(old, ignore_errors=True)


class TrainingMonitor(BaseCallback):
    """Progress bar, periodic checkpoints, evaluations against the baseline, best bundle."""

    def __init__(
        self,
        run_dir: Path,
        cfg: ProjectConfig,
        tcfg: TrainConfig,
        baseline: Evaluation,
        best_rmse: float,
        progress: bool,
    ) -> None:
        super().__init__()
        self.run_dir, self.cfg, self.tcfg, self.baseline = run_dir, cfg, tcfg, baseline
        self.best_rmse = best_rmse
        self.progress = progress
        self.last_eval = ""

    def _on_training_start(self) -> None:
        start = self.model.num_timesteps
        self.next_checkpoint = start + self.tcfg.checkpoint_every_steps
        self.next_eval = start + self.tcfg.eval.every_steps if start else 0
        self.bar = tqdm(
            total=self.tcfg.total_timesteps,
            initial=start,
            unit="step",
            unit_scale=True,
            desc=f"train {self.tcfg.algorithm}",
            disable=not self.progress,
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
        n = self.model.num_timesteps
        self.bar.update(n - self.bar.n)
        if n >= self.next_eval:
            self.next_eval = n + self.tcfg.eval.every_steps
            self.run_evaluation()
        if n >= self.next_checkpoint:
            self.next_checkpoint = n + self.tcfg.checkpoint_every_steps
            self.save_checkpoint()
        return True

    def _on_training_end(self) -> None:
        """A last evaluation and checkpoint at the final step, then the bar closes."""
        if self.model.num_timesteps >= self.tcfg.total_timesteps:
            self.run_evaluation()
            self.save_checkpoint()
        self.bar.close()

    def run_evaluation(self) -> None:
        vecnorm = self.model.get_vec_normalize_env()
        policy = PolicyController.from_model(self.model, vecnorm, self.cfg, self.tcfg.algorithm)
        result = evaluate(self.cfg, self.tcfg, policy)
        n = self.model.num_timesteps
        for key in EVAL_METRICS:
            self.logger.record(f"eval/policy_{key}", result.metrics[key])
            self.logger.record(f"eval/baseline_{key}", self.baseline.metrics[key])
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
        append_evaluation(self.run_dir / "eval" / "evaluations.csv", n, result, self.baseline)
        self.last_eval = (
            f"step {n:,}: RMSE 10-55 % policy {rmse:.2f} deg, "
            f"{self.tcfg.eval.baseline} {self.baseline.metrics['rmse_10_55_deg']:.2f}, "
            f"best {self.best_rmse:.2f}"
        )
        self.bar.set_postfix_str(f"eval {rmse:.2f} (ff {self.baseline.metrics['rmse_10_55_deg']:.2f})")
        if self.progress:
            tqdm.write(self.last_eval)

    def save_checkpoint(self) -> None:
        ckpt = self.run_dir / "checkpoints"
        tmp = ckpt / "latest.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        self.model.save(tmp / "model.zip")
        self.model.get_vec_normalize_env().save(str(tmp / "vecnormalize.pkl"))
        if hasattr(self.model, "replay_buffer"):
            self.model.save_replay_buffer(tmp / "replay_buffer.pkl")
        state = {
            "num_timesteps": self.model.num_timesteps,
            "best_rmse_10_55_deg": self.best_rmse,
            "saved_at": time.time(),
        }
        (tmp / "state.json").write_text(json.dumps(state))
        _replace_dir(tmp, ckpt / "latest")


def append_evaluation(path: Path, step: int, result: Evaluation, baseline: Evaluation) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    new = not path.exists()
    with path.open("a", newline="") as f:
        writer = csv.writer(f)
        if new:
            writer.writerow(
                ["step", *(f"policy_{k}" for k in EVAL_METRICS), *(f"baseline_{k}" for k in EVAL_METRICS)]
            )
        writer.writerow(
            [
                step,
                *(f"{result.metrics[k]:.6g}" for k in EVAL_METRICS),
                *(f"{baseline.metrics[k]:.6g}" for k in EVAL_METRICS),
            ]
        )
        f.flush()
        os.fsync(f.fileno())


def _build_model(tcfg: TrainConfig, venv: VecNormalize, run_dir: Path):  # noqa: ANN202
    algo = algorithm_class(tcfg.algorithm)
    try:
        return algo(
            "MlpPolicy",
            venv,
            seed=tcfg.seed,
            device="cpu",
            verbose=0,
            tensorboard_log=str(run_dir / "tb"),
            policy_kwargs=tcfg.policy_kwargs or None,
            **tcfg.hyperparameters,
        )
    except (AssertionError, ValueError, TypeError) as exc:
        raise ConfigError(
            f"{tcfg.algorithm} rejected the hyperparameters {tcfg.hyperparameters} or policy_kwargs: {exc}"
        ) from None


def train(
    run_dir: Path,
    tcfg: TrainConfig | None = None,
    resume: bool = False,
    progress: bool = True,
    overrides: list[str] | None = None,
) -> dict:
    """Train (or resume, with optional overrides such as a longer total) a run; returns the
    step count, the last evaluation line, the best and the baseline RMSE."""
    import torch

    run_dir = Path(run_dir)
    latest = run_dir / "checkpoints" / "latest"
    if resume:
        if not (latest / "state.json").is_file():
            raise ConfigError(f"--resume {run_dir}: no checkpoint in {latest}")
        tcfg = load_train_config(run_dir / "train.yaml", overrides)
        (run_dir / "train.yaml").write_text(yaml.safe_dump(tcfg.model_dump(mode="json"), sort_keys=False))
    elif tcfg is None:
        raise ValueError("train: a TrainConfig is needed unless resuming")
    elif (latest / "state.json").is_file():
        raise ConfigError(f"--out {run_dir}: holds a run already; --resume {run_dir} or choose another --out")
    torch.set_num_threads(tcfg.torch_threads)
    cfg = project_config(tcfg)
    run_dir.mkdir(parents=True, exist_ok=True)
    if not resume:
        (run_dir / "train.yaml").write_text(yaml.safe_dump(tcfg.model_dump(mode="json"), sort_keys=False))
        dump_config(cfg, run_dir / "config.yaml")
    venv = make_training_env(cfg, tcfg)
    gamma = tcfg.hyperparameters.get("gamma", 0.99)
    if resume:
        state = json.loads((latest / "state.json").read_text())
        venv = VecNormalize.load(str(latest / "vecnormalize.pkl"), venv)
        model = algorithm_class(tcfg.algorithm).load(
            latest / "model.zip", env=venv, device="cpu", tensorboard_log=str(run_dir / "tb")
        )
        if (latest / "replay_buffer.pkl").is_file():
            model.load_replay_buffer(latest / "replay_buffer.pkl")
        best = state["best_rmse_10_55_deg"]
        print(f"resuming {run_dir} at step {model.num_timesteps:,} (best RMSE so far {best:.2f} deg)")
    else:
        venv = VecNormalize(
            venv, norm_obs=tcfg.normalize_observations, norm_reward=tcfg.normalize_rewards, gamma=gamma
        )
        model = _build_model(tcfg, venv, run_dir)
        best = float("inf")
    baseline = evaluate(cfg, tcfg, make_controller(tcfg.eval.baseline, cfg))
    monitor = TrainingMonitor(run_dir, cfg, tcfg, baseline, best, progress)
    remaining = tcfg.total_timesteps - model.num_timesteps
    if remaining <= 0:
        print(f"{run_dir} has finished its {tcfg.total_timesteps:,} steps already")
    else:
        try:
            model.learn(remaining, callback=monitor, tb_log_name="run", reset_num_timesteps=not resume)
        except KeyboardInterrupt:  # Ctrl-C: keep everything up to now, then stop
            previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the save
            monitor.save_checkpoint()
            signal.signal(signal.SIGINT, previous)
            monitor.bar.close()
            print(
                f"\ninterrupted at step {model.num_timesteps:,}; checkpoint saved; "
                f"continue with: ankle train --resume {run_dir}"
            )
            raise
    save_bundle(model, venv, cfg, tcfg.algorithm, run_dir / "final")
    venv.close()
    write_training_figure(run_dir, tcfg.eval.baseline)
    return {
        "steps": model.num_timesteps,
        "last_eval": monitor.last_eval,
        "best": monitor.best_rmse,
        "baseline": baseline.metrics["rmse_10_55_deg"],
    }


def write_training_figure(run_dir: Path, baseline: str) -> Path:
    """RUN_DIR/training_curves.png from evaluations.csv and the TensorBoard reward curve."""
    from agents.plots import save, training_figure

    with (run_dir / "eval" / "evaluations.csv").open() as f:
        rows = list(csv.DictReader(f))
    columns = {k: [float(r[k]) for r in rows] for k in rows[0]}
    rewards = [tuple(p) for p in episode_rewards(run_dir).tolist()]
    return save(training_figure(columns, rewards, baseline), run_dir / "training_curves.png")


def episode_rewards(run_dir: Path) -> np.ndarray:
    """(step, ep_rew_mean) pairs from the run's TensorBoard events (for plots and tests)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    points = []
    for events in sorted((Path(run_dir) / "tb").glob("run_*")):
        acc = EventAccumulator(str(events))
        acc.Reload()
        if "rollout/ep_rew_mean" in acc.Tags()["scalars"]:
            points += [(e.step, e.value) for e in acc.Scalars("rollout/ep_rew_mean")]
    return np.array(sorted(points))
