"""Behaviour cloning of the oracle: a warm start for RL (`pretrain:` in the training YAML).

1. Subjects are drawn from the training distribution (the run's env.randomisation), plus any
   `extra_subjects` from another scenario set's conditions (the paper's operating point, which
   the broad distribution meets rarely), with seeds that no scenario set uses (checked), so
   the held-out set stays unseen.
2. The oracle plans their strides (the expensive part; processes in parallel). Its plans are
   cached on disk per seed, `CACHE_DIR/oracle-HASH.npz`, keyed by a hash of everything they
   depend on: the configuration that shapes the ankle, its gait and its sensed forces
   (observation terms, action and reward excluded), the subjects' distribution and strides,
   the oracle's budget and code, and what the simulation does (`agents/digest.py`); a larger
   dataset plans only the seeds it adds. Every training seed, and every variant of the observation, the
   action or the reward, reuses them.
3. The plans are replayed through the policy's own controller (`PlanRecorder`): each
   command becomes the action that asks for it (absolute: the servo angle over its travel;
   residual: (oracle - feedforward:sensed) / residual_range_deg; through a filter, the request
   that makes the filtered command the plan's; outside [-1, 1] clipped and counted), and the
   controller, acting on that action, observes as the policy would. Only the steps a plan
   covers are recorded (a subject done with its strides walks on while slower ones finish). The
   oracle drives the whole stride, even where `env.action.schedule_alone_from_pct` hands the
   policy's command to the schedule (late swing): it planned each stride from the state its
   own swing left, and a replay with the schedule's swing would label states it never
   planned from (cloned that way, the start was worse than feedforward:sensed).
4. The actor's deterministic output is fitted to the targets (Adam, minibatches; squared
   error, their mean, or `loss: l1`, their median; the report gives the MSE either way), on
   observations normalised with the dataset's statistics, which also seed VecNormalize.
5. DAgger-style relabelling (`dagger_iterations`): the clone itself then drives the same
   subjects, and the states it visits are labelled with the action that asks for the oracle's
   command at that step of the stride, added to the dataset and fitted again. A clone's small
   errors take it to states the oracle never visited, where plain cloning has no data and its
   errors compound over the stride; the relabelled states teach it the way back. The oracle's
   plan is a time series, so relabelling costs a rollout and no new planning.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from agents.controllers import Controller, ControllerInput
from agents.digest import behaviour_digest, json_digest, oracle_content, simulation_content
from agents.oracle import OracleController
from agents.project_config import ProjectConfig
from agents.registry import make_controller
from agents.rollout import run_strides
from agents.scenario_runs import (
    ScenarioSet,
    load_scenario,
    scenario_batch,
    scenario_conditions,
    scenario_names,
)
from agents.train_config import PretrainConfig
from configs.schema import ConfigError
from configs.untrusted import MiB, read_npz
from envs.env_config import RandomisationConfig
from envs.kernel_args import BoundKernel
from envs.scenario_sets import SeedRange
from envs.schedule import commands_from_actions
from envs.servo import action_from_servo_deg

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.policy import PolicyController

PLANS_FORMAT = 1
MAX_PLANS_CACHE_BYTES = 1024 * MiB  # servo plans per seed: a few kB each


def pretrain_scenarios(
    cfg: ProjectConfig, pcfg: PretrainConfig, other_sets: tuple[str, ...] = ()
) -> list[ScenarioSet]:
    """The dataset's subjects: the training distribution's main ranges (env.randomisation; a
    training mixture's components are not drawn here, name them in `extra_subjects`), then each
    of `extra_subjects` (the conditions of the scenario set it names), all on seeds of no
    shipped scenario set nor of `other_sets` (the run's own evaluation and watched sets, which
    may be YAML paths); with `mean_strides`, all on their mean strides."""

    def walked(conditions: RandomisationConfig) -> RandomisationConfig:
        if not pcfg.mean_strides:
            return conditions
        return conditions.model_copy(update={"stride_variability": (0.0, 0.0)})

    scenarios = [ScenarioSet(
        name="pretrain", seeds=SeedRange(start=pcfg.seeds_start, count=pcfg.subjects),
        strides=pcfg.strides, randomisation=walked(cfg.env.randomisation),
    )]
    for i, extra in enumerate(pcfg.extra_subjects):
        conditions = scenario_conditions(extra.conditions, f"pretrain.extra_subjects[{i}].conditions")
        seeds = SeedRange(start=extra.seeds_start, count=extra.subjects)
        scenarios.append(ScenarioSet(
            name=f"pretrain-{extra.conditions}", seeds=seeds, strides=pcfg.strides,
            randomisation=walked(conditions),
        ))
    sets = {name: set(load_scenario(name).seed_list) for name in scenario_names()}
    sets |= {load_scenario(ref).name: set(load_scenario(ref).seed_list) for ref in other_sets}
    for scenario in scenarios:
        where = "pretrain.seeds_start" if scenario.name == "pretrain" else "pretrain.extra_subjects"
        for name, seeds in sets.items():
            shared = set(scenario.seed_list) & seeds
            if shared:
                raise ConfigError(
                    f"{where}: seeds {min(shared)}.. of the dataset's {scenario.name!r} subjects belong "
                    f"to the scenario set {name!r}; choose a start whose seeds no set and no other part use"
                )
        sets[scenario.name] = set(scenario.seed_list)  # the dataset's parts must not share seeds either
    return scenarios


def plans_key(cfg: ProjectConfig, scenario: ScenarioSet, pcfg: PretrainConfig) -> str:
    """The cache key: what the oracle's plans depend on, and nothing else."""
    content = {
        "format": PLANS_FORMAT,
        "config": simulation_content(cfg),
        "scenario": scenario.model_dump(mode="json", exclude={"seeds"}),  # plans are kept per seed
        "oracle": pcfg.oracle.model_dump(mode="json"),
        "simulation": behaviour_digest(cfg, scenario),
        "oracle_code": oracle_content(),
    }
    return json_digest(content)


def _plan_subject(cfg: ProjectConfig, scenario: ScenarioSet, seed: int) -> np.ndarray:
    """The oracle's commands (deg) for one subject's strides (runs in a worker process)."""
    oracle = make_controller("oracle", cfg)
    assert isinstance(oracle, OracleController)
    oracle.plan(scenario_batch(cfg, scenario, [seed]), scenario.strides)
    return oracle.plans[0]


def oracle_plans(
    cfg: ProjectConfig, pcfg: PretrainConfig, scenario: ScenarioSet, cache_dir: Path
) -> list[np.ndarray]:
    """One plan per subject. The cache file holds plans per seed, so a larger dataset plans
    only the subjects it adds; the file is replaced atomically with the union."""
    planner = cfg.model_copy(deep=True)
    planner.controllers.oracle = pcfg.oracle
    path = Path(cache_dir) / f"oracle-{plans_key(planner, scenario, pcfg)}.npz"
    cached: dict[str, np.ndarray] = {}
    if path.is_file():
        try:
            cached = read_npz(path, f"the plans cache {path}", MAX_PLANS_CACHE_BYTES)  # bounded
        except (OSError, ValueError) as exc:  # a miss: planned again
            why = type(exc).__name__
            print(f"pretrain: the plans cache {path} is unreadable ({why}); planning anew", flush=True)
    seeds = scenario.seed_list
    missing = [s for s in seeds if f"seed_{s}" not in cached]
    if not missing:
        print(f"pretrain: oracle plans of {len(seeds)} {scenario.name} subjects from {path}", flush=True)
        return [cached[f"seed_{s}"] for s in seeds]
    print(f"pretrain: the oracle plans {len(missing)} {scenario.name} subjects x {pcfg.strides} strides "
          f"({pcfg.jobs} processes; {len(seeds) - len(missing)} cached); cached in {path}", flush=True)
    start = time.perf_counter()
    if pcfg.jobs == 1:
        plans = [_plan_subject(planner, scenario, s) for s in missing]
    else:  # spawn: a forked child of a process that has run torch can deadlock
        with ProcessPoolExecutor(pcfg.jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            n = len(missing)
            plans = list(pool.map(_plan_subject, [planner] * n, [scenario] * n, missing))
    cached.update({f"seed_{s}": p for s, p in zip(missing, plans)})
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")  # a temp file per writer
    np.savez(tmp, **cached)
    os.replace(tmp, path)
    print(f"pretrain: planned in {time.perf_counter() - start:.0f} s", flush=True)
    return [cached[f"seed_{s}"] for s in seeds]


class PlanRecorder(Controller):
    """Records, each step its plan covers, the observation a policy controller sees and the
    action that asks for the plan's command (the target). Without a `learner`, that controller's actor answers
    the target itself: it then observes exactly as a policy that had cloned the oracle
    perfectly would (its last-action entry included) and commands the servo as the environment
    would. With a `learner` (the clone so far, as a PolicyController), the learner drives and
    its own states are labelled (DAgger)."""

    name = "oracle-replay"

    def __init__(
        self, cfg: ProjectConfig, plans: list[np.ndarray], info: dict,
        learner: PolicyController | None = None, within_travel: bool = False,
    ) -> None:
        from agents.policy import PolicyController

        self.cfg, self.plans, self.within_travel = cfg, plans, within_travel
        self.observer = learner or PolicyController(self.expert_action, info, None, cfg, name=self.name)
        # without a learner, the policy's action mapping with the schedule never alone (a
        # learner drives as the policy would: DAgger labels the states the policy visits)
        self.replay_params = None if learner else self.observer.action._replace(schedule_alone_from_pct=100.0)
        self.replay = BoundKernel(commands_from_actions)  # commands_from_actions under replay_params
        if self.replay_params is not None:
            self.replay.bind(self.replay_params)
        self.feedforward = make_controller("feedforward:sensed", cfg)
        self.observations: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []
        self.pending = np.zeros(0)  # this step's expert action, per ankle
        self.replay_correction_deg = np.zeros(0)  # the replay's residual-filter memory, per ankle
        self.clipped = 0
        self.saturated = 0  # requests past the servo's travel (brought back to it: within_travel)

    def expert_action(self, obs: np.ndarray) -> np.ndarray:
        return self.pending[:, None]

    def reset(self, n_envs: int) -> None:
        self.observer.reset(n_envs)
        self.feedforward.reset(n_envs)
        self.replay_correction_deg = np.zeros(n_envs)
        self.step = 0

    def act(self, reading: ControllerInput) -> np.ndarray:
        # a subject whose strides are done walks on while slower ones finish theirs: it holds
        # its plan's last command, and those steps are not recorded (the plan labels none)
        planned = np.array([p[min(self.step, len(p) - 1)] for p in self.plans])
        planned_step = np.array([self.step < len(p) for p in self.plans])
        self.step += 1
        baseline = np.asarray(self.feedforward.act(reading), dtype=float)
        action = self.observer.action
        # the residual filter's memory: the policy's own (0 after a step where the schedule
        # commands alone, as in the env), except on those steps, where the replay drives with
        # the plan from its own memory
        last_correction = self.observer.last_correction_deg
        if self.replay_params is not None:
            alone = self.feedforward.estimator.phase_pct >= action.schedule_alone_from_pct
            last_correction = np.where(alone, self.replay_correction_deg, last_correction)
        if action.filter_alpha < 1.0:  # the filter moves a fraction alpha toward the request
            if action.filter_residual:  # of the correction over the schedule
                last = last_correction
                planned = baseline + last + (planned - baseline - last) / action.filter_alpha
            else:
                last = np.asarray(reading.last_command_deg, dtype=float)
                planned = last + (planned - last) / action.filter_alpha
        if not (action.filter_alpha < 1.0 and action.filter_residual):
            # a request past the travel is clamped by the env (before a command filter) to the
            # end anyway (`PretrainConfig.targets_within_travel`). A filter on the correction
            # clamps after it: a request past the travel can be right there.
            servo = self.cfg.servo
            in_travel = np.clip(planned, servo.min_deg, servo.max_deg)
            self.saturated += int(np.count_nonzero((in_travel != planned) & planned_step))
            planned = in_travel if self.within_travel else planned
        self.pending, clipped = target_actions(self.cfg, planned, baseline)
        self.clipped += int(np.count_nonzero(clipped & planned_step))
        command = self.observer.act(reading)
        if self.replay_params is not None:  # the oracle drives late swing too (module docstring)
            last = np.ascontiguousarray(reading.last_command_deg, dtype=float)
            phase = self.observer.builder.phase_pct
            # the oracle's plan is replayed whole: the correction at full authority
            command, self.replay_correction_deg = self.replay(
                self.pending, phase, last, last_correction, np.ones_like(last)
            )
        observed = self.observer.last_observation
        self.observations.append(np.array(observed[planned_step], dtype=np.float32))
        self.actions.append(self.pending[planned_step].astype(np.float32))
        return command


@dataclass
class Dataset:
    """Observations (steps, d) and target actions (steps, 1); how many targets were clipped
    into [-1, 1], and how many requests were brought back into the servo's travel."""

    observations: np.ndarray
    actions: np.ndarray
    clipped: int
    saturated: int = 0


def target_actions(
    cfg: ProjectConfig, command_deg: np.ndarray, feedforward_deg: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The actions that ask for the commands under env.action, clipped into [-1, 1], and
    which of them were clipped."""
    servo, action = cfg.servo, cfg.env.action
    if action.mode == "residual":
        raw = (command_deg - feedforward_deg) / action.residual_range_deg
    else:
        raw = action_from_servo_deg(command_deg, servo.min_deg, 0.5 * (servo.max_deg - servo.min_deg))
    clipped = np.clip(raw, -1.0, 1.0)
    return clipped, np.abs(raw) > 1.0 + 1e-9


def build_dataset(
    cfg: ProjectConfig, pcfg: PretrainConfig, info: dict, cache_dir: Path,
    learner: PolicyController | None = None,
) -> Dataset:
    """Observations the policy sees under the oracle's commands (or, with a `learner`, under
    its own), and the actions that ask for the oracle's commands, on the dataset's subjects
    (see module docstring); `info` describes the policy as its bundle would (observation and
    action)."""
    parts = []
    for scenario in pretrain_scenarios(cfg, pcfg):
        plans = oracle_plans(cfg, pcfg, scenario, cache_dir)
        recorder = PlanRecorder(cfg, plans, info, learner, pcfg.targets_within_travel)
        run_strides(scenario_batch(cfg, scenario), recorder, scenario.strides)
        observations = np.concatenate(recorder.observations)
        actions = np.concatenate(recorder.actions)[:, None]
        parts.append(Dataset(observations, actions, recorder.clipped, recorder.saturated))
    return merged(*parts)


def merged(*parts: Dataset) -> Dataset:
    """One dataset of all the parts' samples (clipped counts added): the dataset's subject
    groups, and DAgger's aggregate."""
    return Dataset(
        np.concatenate([p.observations for p in parts]),
        np.concatenate([p.actions for p in parts]),
        sum(p.clipped for p in parts),
        sum(p.saturated for p in parts),
    )


@dataclass
class CloneReport:
    """How well the actor fits the oracle: mean squared action error on the training and the
    validation part, that of always answering 0 (the untrained residual policy), the samples
    and how many targets were clipped, and the time taken."""

    samples: int
    clipped_targets: int
    saturated_targets: int  # requests past the servo's travel (`targets_within_travel`)
    train_mse: float
    validation_mse: float
    zero_action_validation_mse: float
    epochs: int
    seconds: float
    dagger_iterations: int = 0


def behaviour_clone(
    model: BaseAlgorithm, venv: VecNormalize, data: Dataset, pcfg: PretrainConfig, seed: int
) -> CloneReport:
    """Fit the actor's deterministic action to the dataset's (see module docstring)."""
    import torch

    start = time.perf_counter()
    obs = data.observations
    if venv.norm_obs:  # the dataset's statistics seed VecNormalize, so the fit sees what RL sees
        venv.obs_rms.mean = obs.mean(axis=0).astype(np.float64)
        venv.obs_rms.var = obs.var(axis=0).astype(np.float64)
        venv.obs_rms.count = float(len(obs))
        obs = venv.normalize_obs(obs)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(obs))
    n_val = int(round(pcfg.validation_fraction * len(obs)))
    val, train = order[:n_val], order[n_val:]
    x = torch.as_tensor(obs, dtype=torch.float32)
    y = torch.as_tensor(data.actions, dtype=torch.float32)
    policy = model.policy
    policy.set_training_mode(True)
    optimiser = torch.optim.Adam(policy.parameters(), lr=pcfg.learning_rate)
    torch.manual_seed(seed)

    def mse(idx: np.ndarray) -> float:
        with torch.no_grad():
            return float(torch.mean((policy._predict(x[idx], deterministic=True) - y[idx]) ** 2))

    for _ in range(pcfg.epochs):
        for batch in np.array_split(rng.permutation(train), max(1, len(train) // pcfg.batch_size)):
            # _predict: SB3's deterministic action in torch (the mean for PPO, tanh of it for
            # SAC and TD3), differentiable, before any clipping
            error = policy._predict(x[batch], deterministic=True) - y[batch]
            loss = torch.mean(error.abs() if pcfg.loss == "l1" else error**2)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    policy.set_training_mode(False)
    if hasattr(model, "actor_target"):  # TD3: its target actor starts as the clone, not as the random init
        model.actor_target.load_state_dict(model.actor.state_dict())
    check = val if n_val else train
    return CloneReport(
        samples=len(obs), clipped_targets=data.clipped, saturated_targets=data.saturated,
        train_mse=mse(train), validation_mse=mse(check),
        zero_action_validation_mse=float(torch.mean(y[check] ** 2)), epochs=pcfg.epochs,
        seconds=time.perf_counter() - start,
    )


def pretrain(
    model: BaseAlgorithm, venv: VecNormalize, cfg: ProjectConfig, pcfg: PretrainConfig, algorithm: str,
    seed: int, run_dir: Path,
) -> CloneReport:
    """Behaviour cloning before RL, then `dagger_iterations` rounds of relabelling the clone's
    own states (module docstring, 5); the report goes to RUN_DIR/pretrain.json and stdout."""
    from agents.bundle import bundle_info
    from agents.policy import PolicyController

    info = bundle_info(cfg, algorithm, model.policy)
    data = build_dataset(cfg, pcfg, info, pcfg.cache_dir)
    seconds = 0.0
    for iteration in range(pcfg.dagger_iterations + 1):
        if iteration:
            learner = PolicyController.from_model(model, venv, cfg, algorithm)
            data = merged(data, build_dataset(cfg, pcfg, info, pcfg.cache_dir, learner))
        report = behaviour_clone(model, venv, data, pcfg, seed)
        seconds += report.seconds
        print(
            f"pretrain: {'behaviour cloning' if not iteration else f'DAgger round {iteration}'} on "
            f"{report.samples:,} steps ({report.clipped_targets} targets clipped, {report.saturated_targets} "
            f"requests past the servo's travel), {report.epochs} epochs "
            f"in {report.seconds:.0f} s: validation MSE {report.validation_mse:.4f} "
            f"(always 0: {report.zero_action_validation_mse:.4f})",
            flush=True,
        )
    report.seconds, report.dagger_iterations = seconds, pcfg.dagger_iterations
    (Path(run_dir) / "pretrain.json").write_text(json.dumps(asdict(report), indent=2))
    return report
