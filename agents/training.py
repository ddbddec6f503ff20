"""`ankle train`: Stable-Baselines3 on the ankle environment, headless, resumable, reviewed in
TensorBoard and judged against the feedforward schedule throughout.

Run directory:
    train.yaml, config.yaml   the training and the resolved project configuration
    tb/                       TensorBoard events (SB3's scalars, evaluations, trajectory figure,
                              hparams, the configuration as text)
    checkpoints/latest/       a checkpoint with no pickle in it (agents/checkpoint.py), replaced
                              whole every `checkpoint_every_steps`
    best/, final/             policy bundles (agents/bundle.py); best by evaluation RMSE 10-55 %
    eval/evaluations.csv      one row per evaluation, flushed as written
    eval/watched.csv          the same for each set of `eval.watch`, a row per set
`--resume RUN_DIR` rebuilds the model from train.yaml, loads the newest complete checkpoint and
continues the step count and the TensorBoard curves; at most one checkpoint interval of
training is lost. `--seeds 0-4` trains one run per seed in RUN_DIR/seed-N/ (`train_seeds`).

The entry point for other code is `train` (sweeps subscribe to evaluations through
`on_evaluation` and stop a run by returning False).
"""

from __future__ import annotations

import csv
import re
import shutil
import signal
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from pydantic import ValidationError
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

from agents.atomic_dir import write_file
from agents.bundle import save_bundle
from agents.callbacks import (
    EVALUATIONS_CSV,
    WATCHED_CSV,
    CheckpointCallback,
    CriticWarmupCallback,
    EvaluationCallback,
    EvaluationListener,
    ProgressCallback,
    evaluate,
)
from agents.checkpoint import find_checkpoint, load_checkpoint, prepare_resume
from agents.project_config import ProjectConfig, load_config
from agents.registry import make_controller
from agents.sb3_vec_env import SB3VecEnv, SeededDummyVecEnv
from agents.scenario_runs import load_scenario, scenario_conditions
from agents.train_config import (
    TrainConfig,
    algorithm_class,
    load_train_config,
    planned_steps,
    steps_per_rollout,
)
from configs.loader import dump_config
from configs.schema import ConfigError, short_repr
from configs.untrusted import check_tree
from envs.ankle_env import SemiActiveAnkleEnv
from envs.env_config import EnvConfig, MixtureComponent
from envs.vector_env import AnkleVectorEnv


def project_config(tcfg: TrainConfig) -> ProjectConfig:
    """The project configuration the policy trains under (training scenario applied)."""
    cfg = load_config(tcfg.project_config, tcfg.overrides)
    if tcfg.training_scenario:
        scenario = load_scenario(tcfg.training_scenario)
        cfg.env.randomisation = scenario.randomisation
        cfg.gait = scenario.gait_config(cfg.gait)  # its gait dataset, if it names one
    mixture = [
        MixtureComponent(
            probability=mixed.probability,
            randomisation=scenario_conditions(mixed.conditions, f"training_mixture[{i}].conditions"),
        )
        for i, mixed in enumerate(tcfg.training_mixture)
    ]
    if mixture and cfg.env.randomisation_mixture:
        raise ConfigError(
            "training_mixture and env.randomisation_mixture (in overrides) are both set; "
            "name the mixture in one of them"
        )
    if mixture:
        try:
            cfg.env = EnvConfig.model_validate({**dict(cfg.env), "randomisation_mixture": mixture})
        except ValidationError as exc:
            raise ConfigError(f"training_mixture: {exc.errors()[0]['msg']}") from None
    return cfg


def make_training_env(cfg: ProjectConfig, tcfg: TrainConfig) -> VecEnv:
    """The batched environment through the SB3 adapter, or SB3's DummyVecEnv over single
    environments (for comparison); episode statistics by VecMonitor; seeded."""
    # the residual action's schedule and the sensed phase: the project's, as compare uses
    schedule = {"feedforward": cfg.controllers.feedforward, "phase": cfg.controllers.phase_estimate}
    if tcfg.vectorization == "batched":
        venv: VecEnv = SB3VecEnv(AnkleVectorEnv(tcfg.n_envs, cfg.dynamics(), cfg.env, **schedule))
    else:
        single = [lambda: SemiActiveAnkleEnv(cfg.dynamics(), cfg.env, **schedule)] * tcfg.n_envs
        venv = SeededDummyVecEnv(single)
    venv = VecMonitor(venv)
    venv.seed(tcfg.seed)
    return venv


def build_model(tcfg: TrainConfig, venv: VecNormalize, run_dir: Path) -> BaseAlgorithm:
    """The algorithm as configured (a fresh run, and the frame a checkpoint is loaded into)."""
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
            f"{tcfg.algorithm} rejected the hyperparameters {short_repr(tcfg.hyperparameters)} or "
            f"policy_kwargs {short_repr(tcfg.policy_kwargs)}: {str(exc)[:200]}"
        ) from None


def check_new_run_dir(run_dir: Path) -> None:
    """Refuse to start a fresh run in a directory that holds anything (before any output)."""
    run_dir = Path(run_dir)
    if run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
        raise ConfigError(
            f"--out {run_dir}: exists and is not empty; --resume {run_dir} to continue the run "
            "there, or choose another --out"
        )


def _write_train_yaml(tcfg: TrainConfig, path: Path) -> None:
    write_file(path, yaml.safe_dump(tcfg.model_dump(mode="json"), sort_keys=False))


def _drop_evaluations_after(path: Path, step: int) -> None:
    """Evaluations logged after the checkpoint a run resumes from are redone: drop them."""
    if not path.is_file():
        return
    lines = path.read_text().splitlines(keepends=True)
    first = [row.split(",", 1)[0] for row in lines[1:]]
    kept = lines[:1] + [row for row, n in zip(lines[1:], first) if n.isdigit() and int(n) <= step]
    if len(kept) != len(lines):
        write_file(path, "".join(kept))


@dataclass
class TrainResult:
    """What a finished (or stopped) run reached."""

    run_dir: Path
    steps: int
    best_rmse: float  # best evaluation RMSE 10-55 % (deg)
    baseline_rmse: float
    last_eval: str  # the last evaluation's line
    stopped_early: bool  # an evaluation listener asked to stop


def train(
    out_dir: Path,
    train_cfg: TrainConfig | None = None,
    resume: bool = False,
    callbacks: Sequence[BaseCallback] = (),
    on_evaluation: EvaluationListener | Sequence[EvaluationListener] = (),
    progress: bool = True,
    overrides: Sequence[str] = (),
) -> TrainResult:
    """Train a fresh run into `out_dir` (which must be empty or absent), or with `resume`
    continue the run there from its newest complete checkpoint (`train_cfg` None: the run's
    train.yaml with `overrides`, e.g. a longer total_timesteps). `callbacks` are further SB3
    callbacks; every `on_evaluation` listener is told (step, metrics) after each evaluation
    and stops training by returning False."""
    import torch

    run_dir = Path(out_dir)
    if resume:
        check_tree(run_dir, f"--resume {run_dir}")  # no symlink planted there leads writes out
        ckpt = prepare_resume(run_dir)
        tcfg = train_cfg or load_train_config(run_dir / "train.yaml", list(overrides))
        _write_train_yaml(tcfg, run_dir / "train.yaml")
    elif train_cfg is None:
        raise ValueError("train: a TrainConfig is needed unless resuming")
    else:
        check_new_run_dir(run_dir)
        tcfg = train_cfg
    torch.set_num_threads(tcfg.torch_threads)
    cfg = project_config(tcfg)
    venv = make_training_env(cfg, tcfg)
    gamma = tcfg.hyperparameters.get("gamma", 0.99)
    venv = VecNormalize(
        venv, norm_obs=tcfg.normalize_observations, norm_reward=tcfg.normalize_rewards, gamma=gamma
    )
    model = build_model(tcfg, venv, run_dir)  # bad hyperparameters refused before any output
    if not resume and tcfg.pretrain is not None:  # cloning subjects apart from the run's own sets too
        from agents.pretrain import pretrain_scenarios

        pretrain_scenarios(cfg, tcfg.pretrain, (tcfg.eval.scenario, *tcfg.eval.watch))
    run_dir.mkdir(parents=True, exist_ok=True)
    if not resume:
        _write_train_yaml(tcfg, run_dir / "train.yaml")
        dump_config(cfg, run_dir / "config.yaml")
    best = float("inf")
    if not resume and tcfg.pretrain is not None:  # a resumed run has its weights already
        from agents.pretrain import pretrain

        pretrain(model, venv, cfg, tcfg.pretrain, tcfg.algorithm, tcfg.seed, run_dir)
    if resume:
        state = load_checkpoint(model, ckpt)
        venv.seed(tcfg.seed + model.num_timesteps)  # new episodes, reproducibly
        best = state["best_rmse_10_55_deg"]
        for logged in (EVALUATIONS_CSV, WATCHED_CSV):
            _drop_evaluations_after(run_dir / "eval" / logged, model.num_timesteps)
        print(f"resuming {run_dir} at step {model.num_timesteps:,} (best RMSE so far {best:.2f} deg)")
    baseline_controller = make_controller(tcfg.eval.baseline, cfg)
    baseline = evaluate(cfg, tcfg, baseline_controller)
    watched = {name: evaluate(cfg, tcfg, baseline_controller, name) for name in tcfg.eval.watch}
    listeners = (on_evaluation,) if callable(on_evaluation) else tuple(on_evaluation)
    evaluation = EvaluationCallback(run_dir, cfg, tcfg, baseline, best, listeners, watched)
    checkpoint = CheckpointCallback(
        run_dir, tcfg.checkpoint_every_steps, tcfg.total_timesteps, lambda: evaluation.best_rmse
    )
    planned = planned_steps(tcfg, model.num_timesteps)
    bar = ProgressCallback(tcfg, planned, progress)
    evaluation.subscribe(bar.on_evaluation(evaluation))
    warmup = [CriticWarmupCallback(tcfg.critic_warmup_steps)] if tcfg.critic_warmup_steps else []
    remaining = tcfg.total_timesteps - model.num_timesteps
    if remaining <= 0:
        print(f"{run_dir} has finished its {tcfg.total_timesteps:,} steps already")
    else:
        if planned != tcfg.total_timesteps:
            _, why = steps_per_rollout(tcfg)
            print(
                f"note: total_timesteps={tcfg.total_timesteps:,} rounds up to {planned:,} steps "
                f"(SB3 finishes each rollout; {why})"
            )
        try:
            model.learn(
                remaining,
                callback=CallbackList([evaluation, checkpoint, bar, *warmup, *callbacks]),
                tb_log_name="run",
                reset_num_timesteps=not resume,
            )
        except KeyboardInterrupt:  # Ctrl-C: keep everything up to now, then stop
            previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the save
            checkpoint.save()
            signal.signal(signal.SIGINT, previous)
            bar.close()
            print(
                f"\ninterrupted at step {model.num_timesteps:,}; checkpoint saved; "
                f"continue with: ankle train --resume {run_dir}"
            )
            raise
    save_bundle(model, venv, cfg, tcfg.algorithm, run_dir / "final")
    venv.close()
    write_training_figure(run_dir, tcfg.eval.baseline)
    return TrainResult(
        run_dir,
        model.num_timesteps,
        evaluation.best_rmse,
        baseline.metrics["rmse_10_55_deg"],
        evaluation.last_line,
        evaluation.stop_requested,
    )


MAX_SEEDS = 1000
SEED_SPEC = re.compile(r"^\d{1,9}(-\d{1,9})?(,\d{1,9}(-\d{1,9})?)*$")


def parse_seeds(spec: str) -> list[int]:
    """`0-4` -> [0, 1, 2, 3, 4]; `0,2,5` -> [0, 2, 5]; ranges and lists combine (`0-2,7`)."""
    text = spec.replace(" ", "")
    usage = "expected N, N-M or a comma list such as 0,2,5 (non-negative integers, no repeats)"
    if not SEED_SPEC.match(text):
        raise ConfigError(f"--seeds {short_repr(spec)}: {usage}")
    seeds: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        first, last = int(lo), int(hi or lo)
        if last < first or len(seeds) + last - first + 1 > MAX_SEEDS:
            raise ConfigError(
                f"--seeds {short_repr(spec)}: {part} is empty or more than {MAX_SEEDS} seeds; {usage}"
            )
        seeds += range(first, last + 1)
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds {short_repr(spec)}: a seed appears twice; {usage}")
    return seeds


def seed_dir(out_dir: Path, seed: int) -> Path:
    return Path(out_dir) / f"seed-{seed}"


def train_seeds(
    out_dir: Path,
    train_cfg: TrainConfig | None = None,
    seeds: Sequence[int] = (),
    resume: bool = False,
    progress: bool = True,
    overrides: Sequence[str] = (),
) -> list[TrainResult]:
    """One run per seed in OUT/seed-N/, one after another. OUT/seeds.yaml records the seeds
    and OUT/base.yaml the configuration, so `resume` continues every seed: a finished seed is left as
    it is, an interrupted one resumes, one not yet started starts."""
    out_dir = Path(out_dir)
    plan = out_dir / "seeds.yaml"
    if resume:
        if not plan.is_file():
            raise ConfigError(f"--resume {out_dir}: no seeds.yaml (not a --seeds run)")
        recorded = yaml.safe_load(plan.read_text())
        seeds = [int(s) for s in recorded["seeds"]]
        base = load_train_config(plan.with_name("base.yaml"), list(overrides))
    else:
        if train_cfg is None:
            raise ValueError("train_seeds: a TrainConfig is needed unless resuming")
        check_new_run_dir(out_dir)
        base = train_cfg
        out_dir.mkdir(parents=True, exist_ok=True)
        _write_train_yaml(base, out_dir / "base.yaml")
        write_file(plan, yaml.safe_dump({"seeds": list(seeds)}))
    results = []
    for i, seed in enumerate(seeds):
        run = seed_dir(out_dir, seed)
        print(f"seed {seed} ({i + 1} of {len(seeds)}): {run}", flush=True)
        if find_checkpoint(run) is not None:
            result = train(run, resume=True, progress=progress, overrides=overrides)
        else:
            if run.exists():  # killed before its first checkpoint: nothing to keep
                shutil.rmtree(run)
            result = train(run, base.model_copy(update={"seed": seed}), progress=progress)
        print(
            f"seed {seed}: best RMSE 10-55 % {result.best_rmse:.2f} deg "
            f"(baseline {result.baseline_rmse:.2f}) after {result.steps:,} steps",
            flush=True,
        )
        results.append(result)
    return results


def write_training_figure(run_dir: Path, baseline: str) -> Path:
    """RUN_DIR/training_curves.png from evaluations.csv and the TensorBoard reward curve."""
    from agents.plots import save, training_figure

    with (run_dir / "eval" / EVALUATIONS_CSV).open() as f:
        rows = list(csv.DictReader(f))
    columns = {k: [float(r[k]) for r in rows] for k in rows[0]}
    watched: dict[str, dict[str, list[float]]] = {}
    if (run_dir / "eval" / WATCHED_CSV).is_file():
        with (run_dir / "eval" / WATCHED_CSV).open() as f:
            for row in csv.DictReader(f):
                name = row.pop("scenario")
                for k, v in row.items():
                    watched.setdefault(name, {}).setdefault(k, []).append(float(v))
    rewards = [tuple(p) for p in episode_rewards(run_dir).tolist()]
    return save(training_figure(columns, rewards, baseline, watched), run_dir / "training_curves.png")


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
