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
import logging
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
from agents.checkpoint import (
    find_checkpoint,
    load_checkpoint,
    prepare_resume,
    restore_best,
    save_checkpoint,
)
from agents.interrupt import Interrupted, StopRequest
from agents.project_config import ProjectConfig, load_config
from agents.registry import make_controller
from agents.run_lock import RUN_LOCK_FILES, RunLock
from agents.sb3_vec_env import SB3VecEnv, SeededDummyVecEnv
from agents.scenario_runs import load_scenario, scenario_conditions
from agents.train_config import (
    TrainConfig,
    algorithm_class,
    hyperparameter,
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
        cfg.env.walk = scenario.walk_config  # a walk set's episodes are its walks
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
        venv: VecEnv = SB3VecEnv(AnkleVectorEnv(tcfg.n_envs, cfg, cfg.env, **schedule))
    else:
        single = [lambda: SemiActiveAnkleEnv(cfg, cfg.env, **schedule)] * tcfg.n_envs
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
    held = run_dir.is_dir() and any(p.name not in RUN_LOCK_FILES for p in run_dir.iterdir())
    if run_dir.exists() and (not run_dir.is_dir() or held):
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


def _run_plan(
    run_dir: Path, train_cfg: TrainConfig | None, resume: bool, overrides: Sequence[str]
) -> tuple[TrainConfig, Path | None]:
    """The training configuration and the checkpoint to continue from (None: start afresh,
    also a run stopped before its first checkpoint, which has nothing to keep)."""
    if not resume:
        if train_cfg is None:
            raise ValueError("train: a TrainConfig is needed unless resuming")
        check_new_run_dir(run_dir)
        return train_cfg, None
    if not run_dir.is_dir():
        raise ConfigError(f"--resume {run_dir}: no such run directory")
    check_tree(run_dir, f"--resume {run_dir}")  # no symlink planted there leads writes out
    ckpt = prepare_resume(run_dir)
    if train_cfg is None:
        if not (run_dir / "train.yaml").is_file():
            raise ConfigError(
                f"--resume {run_dir}: no complete checkpoint and no train.yaml (not a training run)"
            )
        train_cfg = load_train_config(run_dir / "train.yaml", list(overrides))
    if ckpt is None:
        print(f"{run_dir}: stopped before its first checkpoint; starting it over", flush=True)
    return train_cfg, ckpt


def _clear_run_dir(run_dir: Path) -> None:
    """A run stopped before its first checkpoint: its outputs go, before it starts over."""
    for item in run_dir.iterdir():
        if item.name in RUN_LOCK_FILES:
            continue
        shutil.rmtree(item) if item.is_dir() and not item.is_symlink() else item.unlink()


def restart_episodes(model: BaseAlgorithm, run_seed: int, step: int) -> None:
    """Every environment starts a new episode, seeded by the run's seed and `step` (the run's
    seed itself at step 0): at the start and after each checkpoint, so that a resumed run
    meets the episodes the uninterrupted run met. VecNormalize's statistics skip these
    first observations (a resume could not feed them in the same order)."""
    venv = model.get_env()
    seed = run_seed if step == 0 else int(np.random.SeedSequence([run_seed, step]).generate_state(1)[0])
    venv.seed(seed)
    vecnorm = model.get_vec_normalize_env()
    training = vecnorm is not None and vecnorm.training
    if vecnorm is not None:
        vecnorm.training = False
    model._last_obs = venv.reset()
    model._last_episode_starts = np.ones(venv.num_envs, dtype=bool)
    if vecnorm is not None:
        vecnorm.training = training
        model._last_original_obs = vecnorm.get_original_obs()


def _purge_tensorboard_after(run_dir: Path, step: int) -> None:
    """TensorBoard drops what the discarded steps logged: a start marker at `step` + 1 in the
    events directory SB3 goes on writing to (TensorBoard discards every earlier event at or
    after a start marker's step)."""
    from torch.utils.tensorboard import SummaryWriter

    runs = sorted((run_dir / "tb").glob("run_*"), key=lambda p: int(p.name.rsplit("_", 1)[1]))
    if runs:
        SummaryWriter(str(runs[-1]), purge_step=step + 1).close()


def _resume_from(model: BaseAlgorithm, run_dir: Path, ckpt: Path) -> tuple[float, int]:
    """Load the checkpoint and put the run directory back as it stood then: evaluations and
    best/ after it belong to discarded steps (redone). Returns the best RMSE so far and the
    step of the next evaluation."""
    state = load_checkpoint(model, ckpt)
    step = model.num_timesteps
    restore_best(run_dir, ckpt)
    for logged in (EVALUATIONS_CSV, WATCHED_CSV):
        _drop_evaluations_after(run_dir / "eval" / logged, step)
    _purge_tensorboard_after(run_dir, step)
    best = state["best_rmse_10_55_deg"]
    print(f"resuming {run_dir} at step {step:,} (best RMSE so far {best:.2f} deg)", flush=True)
    return best, state["next_evaluation_step"]


def _say_what_rounds(tcfg: TrainConfig, planned: int) -> None:
    """One line each for a budget that SB3 rounds up and one that never trains."""
    if planned != tcfg.total_timesteps:
        _, why = steps_per_rollout(tcfg)
        print(
            f"note: total_timesteps={tcfg.total_timesteps:,} rounds up to {planned:,} steps "
            f"(SB3 finishes each rollout; {why})"
        )
    if tcfg.algorithm != "ppo":
        starts = int(hyperparameter(tcfg, "learning_starts"))
        if starts >= planned:
            print(
                f"note: learning_starts={starts:,} >= the {planned:,} steps of the run: "
                f"{tcfg.algorithm.upper()} makes no gradient step, and the policy stays as initialised"
            )


EPISODES_BETWEEN_CHECKPOINTS = 10  # fewer: a note that many episodes are cut short


def _note_episode_restarts(cfg: ProjectConfig, tcfg: TrainConfig) -> None:
    """Every episode restarts after a checkpoint (`restart_episodes`): one line when the
    checkpoints come so often that a good share of the episodes are cut short."""
    stride_steps = cfg.controllers.phase_estimate.initial_stride_time_s * cfg.integrator.control_rate_hz
    episode_steps = cfg.env.strides_per_episode * stride_steps  # about, at the typical stride
    per_env = tcfg.checkpoint_every_steps / tcfg.n_envs
    if per_env < EPISODES_BETWEEN_CHECKPOINTS * episode_steps:
        print(
            f"note: checkpoint_every_steps={tcfg.checkpoint_every_steps:,} restarts every env's "
            f"episode after {per_env:,.0f} of its steps (an episode is about {episode_steps:,.0f}); "
            f"a checkpoint every {EPISODES_BETWEEN_CHECKPOINTS * episode_steps * tcfg.n_envs:,.0f} "
            "steps or more cuts few episodes short"
        )


def train(
    out_dir: Path,
    train_cfg: TrainConfig | None = None,
    resume: bool = False,
    callbacks: Sequence[BaseCallback] = (),
    on_evaluation: EvaluationListener | Sequence[EvaluationListener] = (),
    progress: bool = True,
    overrides: Sequence[str] = (),
    writer: RunLock | None = None,
) -> TrainResult:
    """Train a fresh run into `out_dir` (which must be empty or absent), or with `resume`
    continue the run there from its newest complete checkpoint (`train_cfg` None: the run's
    train.yaml with `overrides`, e.g. a longer total_timesteps; no checkpoint yet: start it
    over). `callbacks` are further SB3 callbacks; every `on_evaluation` listener is told
    (step, metrics) after each evaluation and stops training by returning False. The first
    SIGINT or SIGTERM during training stops it at the next rollout boundary with a checkpoint
    (`Interrupted`, a KeyboardInterrupt); a second one at once. The run directory has one
    writer (`writer`, by default a plain lock: a second process is refused); a writer whose
    fence says the run was taken stops without writing (`RunTaken`)."""
    run_dir = Path(out_dir)
    lock = writer or RunLock(run_dir)
    try:
        if resume and run_dir.is_dir():
            lock.acquire()  # before a resume moves anything (a checkpoint's interrupted swap)
        return _train(run_dir, lock, train_cfg, resume, callbacks, on_evaluation, progress, overrides)
    finally:
        lock.release()


def _train(
    run_dir: Path,
    lock: RunLock,
    train_cfg: TrainConfig | None,
    resume: bool,
    callbacks: Sequence[BaseCallback],
    on_evaluation: EvaluationListener | Sequence[EvaluationListener],
    progress: bool,
    overrides: Sequence[str],
) -> TrainResult:
    import torch

    tcfg, ckpt = _run_plan(run_dir, train_cfg, resume, overrides)
    torch.set_num_threads(tcfg.torch_threads)
    cfg = project_config(tcfg)
    venv = make_training_env(cfg, tcfg)
    gamma = tcfg.hyperparameters.get("gamma", 0.99)
    venv = VecNormalize(
        venv, norm_obs=tcfg.normalize_observations, norm_reward=tcfg.normalize_rewards, gamma=gamma
    )
    model = build_model(tcfg, venv, run_dir)  # bad hyperparameters refused before any output
    fresh = ckpt is None
    if fresh and tcfg.pretrain is not None:  # cloning subjects apart from the run's own sets too
        from agents.pretrain import pretrain_scenarios

        pretrain_scenarios(cfg, tcfg.pretrain, (tcfg.eval.scenario, *tcfg.eval.watch))
    _take_run_dir(run_dir, lock, tcfg, cfg, resume, fresh)
    best, next_evaluation = float("inf"), 0
    if fresh and tcfg.pretrain is not None:  # a resumed run has its weights already
        from agents.pretrain import pretrain

        pretrain(model, venv, cfg, tcfg.pretrain, tcfg.algorithm, tcfg.seed, run_dir)
    elif not fresh:
        best, next_evaluation = _resume_from(model, run_dir, ckpt)
    restart_episodes(model, tcfg.seed, model.num_timesteps)
    if fresh:  # step 0 (the clone's weights, if any): a stop from here on resumes, not starts over
        lock.check()
        save_checkpoint(model, run_dir, {"best_rmse_10_55_deg": best, "next_evaluation_step": 0})
    baseline_controller = make_controller(tcfg.eval.baseline, cfg)
    baseline = evaluate(cfg, tcfg, baseline_controller)
    watched = {name: evaluate(cfg, tcfg, baseline_controller, name) for name in tcfg.eval.watch}
    listeners = (on_evaluation,) if callable(on_evaluation) else tuple(on_evaluation)
    evaluation = EvaluationCallback(
        run_dir, cfg, tcfg, baseline, best, listeners, watched, next_evaluation, lock.check
    )
    stop = StopRequest()
    restart = lambda step: restart_episodes(model, tcfg.seed, step)  # noqa: E731 - named for the line
    checkpoint = CheckpointCallback(run_dir, tcfg, evaluation, stop, restart, lock.check)
    warmup = [CriticWarmupCallback(tcfg.critic_warmup_steps)] if tcfg.critic_warmup_steps else []
    if tcfg.total_timesteps <= model.num_timesteps:
        print(f"{run_dir} has finished its {tcfg.total_timesteps:,} steps already")
    else:
        _say_what_rounds(tcfg, planned_steps(tcfg, model.num_timesteps))
        _note_episode_restarts(cfg, tcfg)
        _learn(model, tcfg, stop, [*warmup, evaluation, checkpoint, *callbacks], progress)
    lock.check()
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


def _take_run_dir(
    run_dir: Path, lock: RunLock, tcfg: TrainConfig, cfg: ProjectConfig, resume: bool, fresh: bool
) -> None:
    """Become the run directory's one writer (its lock), check a fresh one again under the
    lock, clear it, and write train.yaml (and a fresh run's config.yaml)."""
    lock.acquire()  # the first write (mkdir); a fresh run's directory is checked again under it
    if not resume:
        check_new_run_dir(run_dir)
    lock.check()
    if fresh:
        _clear_run_dir(run_dir)
    _write_train_yaml(tcfg, run_dir / "train.yaml")
    if fresh:
        dump_config(cfg, run_dir / "config.yaml")


def _learn(
    model: BaseAlgorithm,
    tcfg: TrainConfig,
    stop: StopRequest,
    callbacks: list[BaseCallback],
    progress: bool,
) -> None:
    """SB3's learn to `total_timesteps` with the progress bar; Ctrl-C and SIGTERM end in a
    line saying where the run stopped and how to go on."""
    evaluation = next(c for c in callbacks if isinstance(c, EvaluationCallback))
    checkpoint = next(c for c in callbacks if isinstance(c, CheckpointCallback))
    bar = ProgressCallback(tcfg, planned_steps(tcfg, model.num_timesteps), progress)
    evaluation.subscribe(bar.on_evaluation(evaluation))
    try:
        with stop.installed(), stop.deferred():
            model.learn(
                tcfg.total_timesteps - model.num_timesteps,
                callback=CallbackList([*callbacks, bar]),
                tb_log_name="run",
                # never SB3's own reset of the counters and episodes, a fresh run's included: the
                # episodes are `restart_episodes`', as a resumed run's are (TensorBoard: tb/run_0)
                reset_num_timesteps=False,
            )
    except KeyboardInterrupt as exc:
        bar.close()
        saved = checkpoint.saved_at
        kept = f"checkpoint saved at step {saved:,}" if saved is not None else "no checkpoint yet"
        print(
            f"\ninterrupted at step {model.num_timesteps:,}; {kept}; "
            f"continue with: ankle train --resume {checkpoint.run_dir}"
        )
        if isinstance(exc, Interrupted):
            raise
        raise Interrupted(signal.SIGINT) from None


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
        # a seed that made a checkpoint goes on from its train.yaml; one stopped before its
        # first checkpoint (nothing to keep) or not yet begun starts from the base
        seeded = None if find_checkpoint(run) is not None else base.model_copy(update={"seed": seed})
        result = train(run, seeded, resume=run.exists(), progress=progress, overrides=overrides)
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
    # a resumed run's start marker makes TensorBoard drop the discarded steps' events, which
    # it reports as a warning of its own: expected here, not a thing to tell the user
    quiet = logging.getLogger("tensorboard")
    level, quiet.level = quiet.level, logging.ERROR
    try:
        for events in sorted((Path(run_dir) / "tb").glob("run_*")):
            acc = EventAccumulator(str(events))
            acc.Reload()
            if "rollout/ep_rew_mean" in acc.Tags()["scalars"]:
                points += [(e.step, e.value) for e in acc.Scalars("rollout/ep_rew_mean")]
    finally:
        quiet.level = level
    return np.array(sorted(points))
