"""`ankle sweep`: Optuna studies over training runs, worked on by any number of workers on any
number of machines that share one storage (ankle/sweep_storage.py).

The worker that creates a study queues all its trials at once (each grid cell in turn, the
sampled dimensions left to the sampler); every worker then only takes queued trials, so a
study never runs more trials than it holds and none twice. A trial is an ordinary training run
directory OUT/trial-NNNN (resumable, bundles, TensorBoard); each periodic evaluation is
reported to Optuna, whose pruner may stop the run. A worker that dies stops beating; another
worker marks its trial failed and queues it again, and the retry resumes the run directory's
checkpoint where it is on that machine's disk.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import sys
import threading
import time
import traceback
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import optuna
from optuna.storages import BaseStorage, fail_stale_trials
from optuna.trial import FrozenTrial, TrialState

from agents.run_lock import RunLock, RunTaken
from agents.train_config import TrainConfig, load_train_config
from ankle.oracle_gap import MIN_GAP_TO_ORACLE_DEG, gap_closed
from ankle.sweep_config import SweepConfig, check_space, train_base_path, trial_train_config
from ankle.sweep_storage import enable_heartbeat, load_study, open_storage

if TYPE_CHECKING:
    from agents.training import TrainResult
from configs.loader import dump_config
from configs.schema import ConfigError

ATTR_SWEEP = "sweep:config"  # the SweepConfig, as JSON
ATTR_BASE = "sweep:train_base"  # the base training configuration every worker must match
ATTR_ID = "sweep:id"  # set at creation; a run directory names the study it belongs to
ATTR_TRIALS = "sweep:trials"  # set last, once every trial is queued: the study is ready
REFERENCE_PREFIX = "sweep:reference_rmse:"  # + hash of the controller and the configuration
SWEEP_TIMEOUT_S = 5.0
READY_TIMEOUT_S = 300.0


@dataclass
class Tally:
    """Where a study's trials stand; `retried` failures have a queued or later copy."""

    complete: int = 0
    pruned: int = 0
    failed: int = 0
    retried: int = 0
    running: int = 0
    waiting: int = 0
    best_value: float | None = None
    best_number: int | None = None

    @property
    def finished(self) -> int:
        return self.complete + self.pruned + self.failed


def retried_numbers(trials: list[FrozenTrial]) -> set[int]:
    """Numbers of failed trials that RetryFailedTrialCallback queued again."""
    return {n for t in trials for n in t.system_attrs.get("retry_history", [])}


def root_number(trial: FrozenTrial) -> int:
    """The number of the queued trial this one is (a retry carries its first number)."""
    return int(trial.system_attrs.get("failed_trial", trial.number))


def tally(study: optuna.Study) -> Tally:
    trials = study.get_trials(deepcopy=False)
    retried = retried_numbers(trials)
    t = Tally()
    for trial in trials:
        if trial.state == TrialState.COMPLETE:
            t.complete += 1
        elif trial.state == TrialState.PRUNED:
            t.pruned += 1
        elif trial.state == TrialState.FAIL:
            if trial.number in retried:
                t.retried += 1
            else:
                t.failed += 1
        elif trial.state == TrialState.RUNNING:
            t.running += 1
        elif trial.state == TrialState.WAITING:
            t.waiting += 1
    done = [tr for tr in trials if tr.state == TrialState.COMPLETE]
    if done:
        pick = min if study.direction == optuna.study.StudyDirection.MINIMIZE else max
        best = pick(done, key=lambda tr: tr.value)
        t.best_value, t.best_number = best.value, best.number
    return t


def progress_line(study: optuna.Study, sweep: SweepConfig) -> str:
    t = tally(study)
    total = study.user_attrs.get(ATTR_TRIALS, "?")
    unit = " deg" if sweep.objective.metric == "rmse_10_55_deg" else ""
    best = (
        f"best {sweep.objective.metric} {t.best_value:.4g}{unit} (trial {t.best_number})"
        if t.best_value is not None
        else "no trial complete yet"
    )
    return (
        f"[sweep {study.study_name}] {t.finished}/{total} done ({t.complete} complete, {t.pruned} pruned, "
        f"{t.failed} failed), {t.running} running, {t.waiting} queued, {t.retried} retried after a "
        f"lost worker; {best}"
    )


def _fingerprint(tcfg: TrainConfig) -> dict[str, Any]:
    """The base training configuration as workers compare it (paths differ across machines)."""
    return {k: v for k, v in tcfg.model_dump(mode="json").items() if k != "project_config"}


def _sweep_dump(sweep: SweepConfig) -> dict[str, Any]:
    return {k: v for k, v in sweep.model_dump(mode="json").items() if k != "train"}


def _first_difference(a: Any, b: Any, where: str = "") -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if a.get(key) != b.get(key):
                return _first_difference(a.get(key), b.get(key), f"{where}.{key}" if where else key)
    return where or "(root)"


def _enqueue(study: optuna.Study, sweep: SweepConfig, n: int) -> None:
    cells = sweep.grid_cells()
    for i in range(n):
        study.enqueue_trial(cells[i % len(cells)], skip_if_exists=False)


def open_study(
    url: str, name: str, given: tuple[Path, SweepConfig] | None, trials: int | None
) -> tuple[BaseStorage, optuna.Study, SweepConfig]:
    """Create the study (queueing its trials) or join it. Joining needs no sweep file (the
    study holds it); one given must match the study's, and so must this machine's training
    configuration, or it is one ConfigError line."""
    storage = open_storage(url)
    if given is None:
        study = load_study(storage, name, url)
        _wait_ready(study)
        sweep = SweepConfig.model_validate(study.user_attrs[ATTR_SWEEP])
        _check_joining(study, sweep, None, trials)
    else:
        source, sweep = given
        check_space(source, sweep)
        try:
            study = optuna.create_study(storage=storage, study_name=name, direction=sweep.objective.direction)
        except optuna.exceptions.DuplicatedStudyError:
            study = load_study(storage, name, url)
            _wait_ready(study)
            _check_joining(study, sweep, source, trials)
        else:
            study.set_user_attr(ATTR_SWEEP, sweep.model_dump(mode="json"))
            study.set_user_attr(ATTR_BASE, _fingerprint(load_train_config(train_base_path(sweep))))
            study.set_user_attr(ATTR_ID, uuid.uuid4().hex)
            n = sweep.n_trials(trials)
            _enqueue(study, sweep, n)
            study.set_user_attr(ATTR_TRIALS, n)  # last: the study is ready
            print(f"created study {name}: {n} trials queued ({len(sweep.grid_cells())} grid cells)")
    enable_heartbeat(storage, sweep.heartbeat)
    study = optuna.load_study(
        study_name=name, storage=storage, sampler=make_sampler(sweep), pruner=make_pruner(sweep)
    )
    return storage, study, sweep


def _check_joining(study: optuna.Study, sweep: SweepConfig, source: Path | None, trials: int | None) -> None:
    """A joining worker's sweep file (if given), training configuration and --trials must be
    the study's."""
    name = study.study_name
    theirs = SweepConfig.model_validate(study.user_attrs[ATTR_SWEEP])
    if source is not None and _sweep_dump(theirs) != _sweep_dump(sweep):
        key = _first_difference(_sweep_dump(theirs), _sweep_dump(sweep))
        raise ConfigError(f"--config {source}: differs from study {name}'s sweep at '{key}'")
    base = _fingerprint(load_train_config(train_base_path(sweep)))
    if base != study.user_attrs[ATTR_BASE]:
        key = _first_difference(study.user_attrs[ATTR_BASE], base)
        raise ConfigError(
            f"{train_base_path(sweep)}: differs from study {name}'s training configuration at '{key}'"
        )
    if trials is not None and trials != study.user_attrs[ATTR_TRIALS]:
        raise ConfigError(
            f"--trials {trials}: study {name} holds {study.user_attrs[ATTR_TRIALS]} trials "
            "(a study's size is set when it is created)"
        )


def _wait_ready(study: optuna.Study) -> None:
    """A study another worker is still creating: wait until its trials are queued. (Its
    creator writes the sweep within moments of creating it; a study without one after
    SWEEP_TIMEOUT_S is not a sweep's.)"""
    start = time.monotonic()
    while ATTR_TRIALS not in study.user_attrs:
        waited = time.monotonic() - start
        if ATTR_SWEEP not in study.user_attrs and waited > SWEEP_TIMEOUT_S or waited > READY_TIMEOUT_S:
            raise ConfigError(
                f"--study {study.study_name}: not an `ankle sweep` study (or its creator died while "
                "queueing trials); choose another name"
            )
        time.sleep(0.5)


def make_sampler(sweep: SweepConfig) -> optuna.samplers.BaseSampler:
    s = sweep.sampler
    if s.kind == "random":
        return optuna.samplers.RandomSampler(seed=s.seed)
    return optuna.samplers.TPESampler(n_startup_trials=s.startup_trials, seed=s.seed)


def make_pruner(sweep: SweepConfig) -> optuna.pruners.BasePruner:
    p = sweep.pruner
    if p.kind == "none":
        return optuna.pruners.NopPruner()
    return optuna.pruners.MedianPruner(n_startup_trials=p.startup_trials)


def pop_queued_trial(study: optuna.Study) -> optuna.Trial | None:
    """Study.ask() without its fallback of creating a new trial: a worker runs only queued
    trials. (Uses the same private steps ask() uses; the [sweep] extra pins Optuna's range.)"""
    study._thread_local.cached_all_trials = None  # the sampler sees every finished trial
    trial_id = study._pop_waiting_trial_id()
    return None if trial_id is None else optuna.Trial(study, trial_id)


class Heartbeat:
    """Records a running trial's heartbeat from a thread, every interval, until closed."""

    def __init__(self, storage: BaseStorage, trial_id: int, interval_s: float) -> None:
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, args=(storage, trial_id, interval_s), daemon=True)

    def _beat(self, storage: BaseStorage, trial_id: int, interval_s: float) -> None:
        while True:
            storage.record_heartbeat(trial_id)  # type: ignore[attr-defined]
            if self._stop.wait(interval_s):
                return

    def __enter__(self) -> Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def reference_rmse(study: optuna.Study, tcfg: TrainConfig, spec: str) -> float:
    """A reference controller's RMSE 10-55 % on the trial's evaluation set (the baseline, the
    oracle), computed once per project configuration and kept in the study, so that every
    worker judges by the same numbers."""
    from agents.callbacks import evaluate
    from agents.registry import make_controller
    from agents.training import project_config

    cfg = project_config(tcfg)
    text = json.dumps([spec, cfg.model_dump(mode="json"), tcfg.eval.model_dump(mode="json")], sort_keys=True)
    key = REFERENCE_PREFIX + hashlib.sha256(text.encode()).hexdigest()[:16]
    if key not in study.user_attrs:
        print(f"evaluating {spec} on {tcfg.eval.scenario} (once per study and configuration)", flush=True)
        value = evaluate(cfg, tcfg, make_controller(spec, cfg)).metrics["rmse_10_55_deg"]
        study.set_user_attr(key, value)  # workers racing here write the same value
    return float(study.user_attrs[key])


class TrialReporter:
    """Turns each periodic evaluation into the trial's objective value, reports it to Optuna
    and asks the trainer to stop when the pruner says so."""

    def __init__(
        self,
        trial: optuna.Trial,
        sweep: SweepConfig,
        total_steps: int,
        references: tuple[float, float] | None = None,
    ) -> None:
        self.trial, self.sweep, self.references = trial, sweep, references  # (baseline, oracle)
        self.total_steps = total_steps  # an evaluation at the end has nothing left to save
        # A retry inherits the evaluations its lost predecessor reported.
        self.values: dict[int, float] = dict(trial.storage.get_trial(trial._trial_id).intermediate_values)
        self.pruned = False
        self.evaluations = 0  # made by this attempt

    def value(self, policy_rmse: float) -> float:
        if self.sweep.objective.metric == "rmse_10_55_deg":
            return policy_rmse
        assert self.references is not None
        baseline_rmse, oracle_rmse = self.references
        share = gap_closed(policy_rmse, baseline_rmse, oracle_rmse)
        if share is None:
            raise ConfigError(
                f"objective gap_closed: the oracle ({oracle_rmse:.3f} deg) is not better than the baseline "
                f"({baseline_rmse:.3f} deg) by {MIN_GAP_TO_ORACLE_DEG} deg on this evaluation set; "
                "use metric rmse_10_55_deg"
            )
        return float(share)

    def __call__(self, step: int, metrics: dict[str, float]) -> bool:
        """Told after each evaluation; False stops the training run (pruned)."""
        value = self.value(metrics["rmse_10_55_deg"])
        self.values[step] = value
        self.evaluations += 1
        self.trial.report(value, step)  # UpdateFinishedTrialError: the trial was given to another worker
        print(
            f"  trial {self.trial.number} step {step:,}: {self.sweep.objective.metric} {value:.4g}",
            flush=True,
        )
        warm = self.evaluations > self.sweep.pruner.warmup_evaluations
        if warm and step < self.total_steps and self.trial.should_prune():
            self.pruned = True
            return False
        return True

    def objective(self) -> float:
        if not self.values:
            raise RuntimeError("the run made no evaluation")
        if self.sweep.objective.reduce == "last":
            return self.values[max(self.values)]
        pick = min if self.sweep.objective.direction == "minimize" else max
        return pick(self.values.values())


@dataclass
class Worker:
    """One `ankle sweep` process: takes queued trials until none is queued or running."""

    storage: BaseStorage
    study: optuna.Study
    sweep: SweepConfig
    out: Path
    name: str = field(default_factory=lambda: f"{socket.gethostname()}:{os.getpid()}")
    last_progress_line: str = ""  # the study's progress as this worker last printed it

    def prepare_out(self) -> None:
        """OUT belongs to one study: a directory holding another study's trials is refused."""
        self.out.mkdir(parents=True, exist_ok=True)
        marker = self.out / "study.json"
        mine = {"study": self.study.study_name, "id": self.study.user_attrs[ATTR_ID]}
        if marker.is_file():
            theirs = json.loads(marker.read_text())
            if theirs != mine:
                raise ConfigError(
                    f"--out {self.out}: holds the trials of another study ({theirs['study']}); "
                    "choose another --out"
                )
        else:
            tmp = marker.with_suffix(".tmp")
            tmp.write_text(json.dumps(mine))
            tmp.replace(marker)
        tmp = self.out / "sweep.yaml.tmp"
        dump_config(self.sweep, tmp)
        tmp.replace(self.out / "sweep.yaml")

    def run(self, max_trials: int | None = None) -> Tally:
        self.prepare_out()
        ran = 0
        waiting_printed = False
        while max_trials is None or ran < max_trials:
            fail_stale_trials(self.study)
            trial = pop_queued_trial(self.study)
            if trial is None:
                t = tally(self.study)
                if t.running == 0 and t.waiting == 0:
                    break
                if not waiting_printed:
                    print(
                        f"[sweep {self.study.study_name}] no trial queued; waiting on {t.running} running",
                        flush=True,
                    )
                    waiting_printed = True
                time.sleep(self.sweep.heartbeat.interval_s)
                continue
            waiting_printed = False
            self.run_trial(trial)
            ran += 1
            self.last_progress_line = progress_line(self.study, self.sweep)
            print(self.last_progress_line, flush=True)
        return tally(self.study)

    def writer(self, trial: optuna.Trial, run_dir: Path) -> RunLock:
        """The run directory's one writer: this attempt, fenced by its trial number (a retry's
        is higher) and by the study still having its trial running; a retry waits for the
        lock of a paused attempt on this machine, which stops when it wakes."""

        def still_mine() -> bool:
            return self.storage.get_trial(trial._trial_id).state == TrialState.RUNNING

        return RunLock(run_dir, token=trial.number, still_mine=still_mine, wait=True)

    def run_trial(self, trial: optuna.Trial) -> None:
        # The first beat goes out before anything else: a trial without one is never stale.
        with Heartbeat(trial.storage, trial._trial_id, self.sweep.heartbeat.interval_s):
            root = root_number(trial.storage.get_trial(trial._trial_id))
            run_dir = self.out / f"trial-{root:04d}"
            trial.set_user_attr("run_dir", str(run_dir.resolve()))
            trial.set_user_attr("worker", self.name)
            try:
                params = {key: spec.suggest(trial, key) for key, spec in self.sweep.space.items()}
                again = f" (retry of trial {root})" if root != trial.number else ""
                print(
                    f"trial {trial.number}{again} on {self.name}: {json.dumps(params)} -> {run_dir}",
                    flush=True,
                )
                tcfg = trial_train_config(train_base_path(self.sweep), self.sweep, params)
                references = None
                if self.sweep.objective.metric == "gap_closed":
                    references = (
                        reference_rmse(self.study, tcfg, tcfg.eval.baseline),
                        reference_rmse(self.study, tcfg, "oracle"),
                    )
                reporter = TrialReporter(trial, self.sweep, tcfg.total_timesteps, references)
                result = train_trial(run_dir, tcfg, reporter, self.writer(trial, run_dir))
                trial.set_user_attr("steps", result.steps)
                trial.set_user_attr("baseline_rmse_10_55_deg", result.baseline_rmse)
                trial.set_user_attr("baseline", tcfg.eval.baseline)
                if reporter.pruned:
                    self.study.tell(trial, state=TrialState.PRUNED)
                    return
                value = reporter.objective()
                trial.set_user_attr("best_bundle", str((run_dir / "best").resolve()))
                self.study.tell(trial, value)
            except (RunTaken, optuna.exceptions.UpdateFinishedTrialError) as exc:
                print(
                    f"trial {trial.number}: given to another worker while this one was stopped or "
                    f"cut off ({str(exc)[:160]}); stopped without writing",
                    flush=True,
                )
            except KeyboardInterrupt:
                # The run's checkpoint is saved; queue the trial again so that it is not lost.
                self.study.tell(trial, state=TrialState.FAIL)
                retry = self.storage.get_heartbeat_stale_trial_callback()  # type: ignore[attr-defined]
                retry(self.study, self.study._storage.get_trial(trial._trial_id))
                raise
            except Exception as exc:  # a failing configuration fails its trial, not the sweep
                line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                trial.set_user_attr("error", f"{type(exc).__name__}: {line}")
                self.study.tell(trial, state=TrialState.FAIL)
                run_dir.mkdir(parents=True, exist_ok=True)
                (run_dir / f"error-trial-{trial.number}.txt").write_text(traceback.format_exc())
                print(
                    f"trial {trial.number} failed: {type(exc).__name__}: {line} "
                    f"(traceback in {run_dir}/error-trial-{trial.number}.txt)",
                    file=sys.stderr,
                    flush=True,
                )


def train_trial(run_dir: Path, tcfg: TrainConfig, reporter: TrialReporter, writer: RunLock) -> TrainResult:
    """Train the trial's run directory, resuming its checkpoint if a lost attempt left one (an
    attempt that died before its first checkpoint left nothing worth keeping: it starts over);
    `writer` holds the directory and fences out a paused earlier attempt."""
    from agents.training import train

    resume = run_dir.exists()
    return train(run_dir, tcfg, resume=resume, on_evaluation=reporter, progress=False, writer=writer)
