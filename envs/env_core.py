"""Episode logic of n ankle environments on one `AnkleBatch`: actions, rewards, observations,
resets and domain randomisation.

One compiled kernel steps all n environments, so the single Gymnasium environment (n = 1) and
the batched one (n in the thousands) run the same code; environment i of a batch seeded with
s + i walks exactly the trajectory of a single environment seeded with s + i.

Reward per control step (weights in `RewardConfig`): minus the squared tracking error (deg^2)
weighted over stance (10-55 % weighs most), minus action effort |delta action| in degrees of
command (the servo's half travel per unit in absolute mode, `residual_range_deg` in residual
mode), minus the servo's actual travel (deg, off by default), in residual mode minus the
correction asked of the schedule (|action| in degrees, off by default), minus a penalty per
new end-stop contact. The action's meaning (absolute or residual over the feedforward:sensed schedule,
an optional filter on the command or on the correction) is `envs.schedule.command_from_action`.
"""

from __future__ import annotations

import math
import os
from types import FunctionType
from typing import NamedTuple

import numpy as np
from numba import get_num_threads, njit, prange

from envs.dynamics import AnkleParams
from envs.env_config import (
    DynamicsConfig,
    EnvConfig,
    FeedforwardConfig,
    MixtureComponent,
    PhaseEstimateConfig,
    RandomisationConfig,
    WalkConfig,
)
from envs.force_sensing import ForceSensing
from envs.kernel_args import BoundKernel, BoundRecords, reuse_record
from envs.metrics import EARLY_MID_STANCE_PCT
from envs.observation import (
    O_LAST_ACTION,
    O_PHASE_PCT,
    O_TIME_SINCE_STRIKE,
    ObservationParams,
    observation_names,
    observation_params,
    observation_reference_deg,
    observation_state_width,
    observe_into,
    reset_observation_state,
)
from envs.phase import PhaseParams, phase_params
from envs.schedule import ActionParams, action_params, command_from_action, residual_authority
from envs.simulator import (
    S_HITS,
    S_OMEGA,
    S_SERVO,
    S_THETA,
    AnkleArrays,
    AnkleBatch,
    DamperParams,
    SubjectParameters,
    advance_ankle,
)
from envs.walks import draw_plan


class EnvParams(NamedTuple):
    """The episode logic's constants as the kernel reads them: reward weights and the
    early-mid-stance window."""

    tracking_weight_per_deg2: float
    early_mid_stance_weight: float
    other_stance_weight: float
    effort_weight_per_deg: float
    action_scale_deg: float  # degrees of command per unit of action (for the effort term)
    servo_travel_weight_per_deg: float
    residual_weight_per_deg: float  # 0 unless residual (the action is then the correction)
    end_stop_penalty: float
    early_mid_lo_pct: float
    early_mid_hi_pct: float
    control_dt_s: float
    chunks: int  # environments are stepped in this many chunks (one per thread when parallel)


class EnvArrays(NamedTuple):
    """The environments' arrays the kernel reads and writes, by name (built only by
    `AnkleEnvCore._bind`, again whenever the batch replaced a table)."""

    obs: np.ndarray
    rewards: np.ndarray
    obs_state: np.ndarray  # (n, columns O_* and the phase estimator's) of the observation builder
    clipped: np.ndarray  # out-of-range actions per environment this episode
    saturated: np.ndarray  # residual commands clamped to the servo's travel this episode
    last_command_deg: np.ndarray
    last_correction_deg: np.ndarray  # the residual filter's memory (envs.schedule)
    gait_pct: np.ndarray
    theta_ref_deg: np.ndarray
    stance_pct: np.ndarray
    sensed_rear_N: np.ndarray
    sensed_fore_N: np.ndarray


@njit(cache=True)
def _step_range(
    lo: int, hi: int, actions: np.ndarray, e: EnvArrays, a: AnkleArrays, p: EnvParams,
    ankle: AnkleParams, damper: DamperParams, obs_p: ObservationParams, phase_p: PhaseParams,
    act_p: ActionParams,
) -> int:
    """Environments lo..hi-1 through one control step under finite actions; returns how many
    finished their stride (their observation is then left to the caller). One loop in one
    function: a call per environment costs more than its step's logic, and inside a parallel
    loop numba loses writes made through a NamedTuple's fields unless a called function makes
    them."""
    state = a.state
    n_done = 0
    for i in range(lo, hi):
        act = actions[i]
        if act < -1.0 or act > 1.0:
            e.clipped[i] += 1
            act = min(max(act, -1.0), 1.0)
        k = a.step_index[i]
        pct = e.gait_pct[i, k + 1]  # the phase of the error weighed: the state after this step
        hits_before = state[i, S_HITS]
        servo_before = state[i, S_SERVO]
        phase_pct = e.obs_state[i, O_PHASE_PCT]
        command, correction_deg, saturated = command_from_action(
            act, phase_pct, e.last_command_deg[i], e.last_correction_deg[i],
            residual_authority(e.obs_state[i], act_p), act_p,
        )
        if saturated:
            e.saturated[i] += 1
        e.last_command_deg[i] = command
        e.last_correction_deg[i] = correction_deg
        advance_ankle(i, command, a, ankle, damper)
        error_deg = math.degrees(state[i, S_THETA]) - e.theta_ref_deg[i, k + 1]
        if p.early_mid_lo_pct <= pct <= p.early_mid_hi_pct:
            weight = p.early_mid_stance_weight
        elif pct <= e.stance_pct[i]:
            weight = p.other_stance_weight
        else:
            weight = 0.0
        effort_deg = abs(act - e.obs_state[i, O_LAST_ACTION]) * p.action_scale_deg
        e.rewards[i] = (
            -p.tracking_weight_per_deg2 * weight * error_deg * error_deg
            - p.effort_weight_per_deg * effort_deg
            - p.end_stop_penalty * (state[i, S_HITS] - hits_before)
        )
        if p.servo_travel_weight_per_deg > 0.0:
            e.rewards[i] -= p.servo_travel_weight_per_deg * abs(state[i, S_SERVO] - servo_before)
        if p.residual_weight_per_deg > 0.0:
            e.rewards[i] -= p.residual_weight_per_deg * abs(act) * p.action_scale_deg
        e.obs_state[i, O_LAST_ACTION] = act
        e.obs_state[i, O_TIME_SINCE_STRIKE] += p.control_dt_s
        if k + 1 >= a.steps_in_stride[i]:
            n_done += 1
            continue
        observe_into(
            e.obs[i], e.obs_state[i], a.time_s[i], e.sensed_rear_N[i, k + 1], e.sensed_fore_N[i, k + 1],
            state[i, S_THETA], state[i, S_OMEGA], obs_p, phase_p,
        )
    return n_done


def _step_chunks(
    actions: np.ndarray, e: EnvArrays, a: AnkleArrays, p: EnvParams, ankle: AnkleParams,
    damper: DamperParams, obs_p: ObservationParams, phase_p: PhaseParams, act_p: ActionParams,
) -> int:
    """Step every environment, one chunk per thread. Returns -(i + 1) if action i is not
    finite (nothing stepped), else the number of environments whose stride ended."""
    n = a.state.shape[0]
    for i in range(n):
        if not math.isfinite(actions[i]):
            return -(i + 1)
    chunks = max(1, min(p.chunks, n))
    n_done = 0
    for c in prange(chunks):
        n_done += _step_range(
            c * n // chunks, (c + 1) * n // chunks, actions, e, a, p, ankle, damper, obs_p, phase_p, act_p
        )
    return n_done


@njit(cache=True)
def _observe_rows(ids: np.ndarray, bound: BoundRecords) -> None:
    """Observations of environments `ids` at their current step (after a reset or a new
    stride, where the step kernel leaves them to the caller). `bound`: EnvArrays,
    AnkleArrays, ObservationParams, PhaseParams."""
    e, a, obs_p, phase_p = bound.records
    for i in ids:
        k = a.step_index[i]
        observe_into(
            e.obs[i], e.obs_state[i], a.time_s[i], e.sensed_rear_N[i, k], e.sensed_fore_N[i, k],
            a.state[i, S_THETA], a.state[i, S_OMEGA], obs_p, phase_p,
        )


@njit(cache=True)
def _reset_rows(ids: np.ndarray, bound: BoundRecords) -> None:
    """New episodes' observation state and counters; `bound`: obs_state, clipped, saturated,
    last_correction_deg."""
    obs_state, clipped, saturated, last_correction_deg = bound.records
    for i in ids:
        reset_observation_state(obs_state[i], 0.0)
        clipped[i] = 0
        saturated[i] = 0
        last_correction_deg[i] = 0.0


def _renamed(fn: FunctionType, name: str) -> FunctionType:
    """The same function under another name: numba's on-disk cache is keyed by name, so the
    serial and the parallel compilation of one function need two."""
    twin = FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    twin.__qualname__ = name
    return twin


_chunks_serial = njit(cache=True)(_step_chunks)
_chunks_parallel = njit(cache=True, parallel=True)(_renamed(_step_chunks, "_chunks_parallel"))


# The step kernels a BoundKernel calls. `bound`: EnvArrays, AnkleArrays, EnvParams, AnkleParams,
# DamperParams, ObservationParams, PhaseParams, ActionParams (numba's parallel loop cannot
# take them from the holder itself, so each unpacks them for its loop).
@njit(cache=True)
def _env_step_serial(actions: np.ndarray, bound: BoundRecords) -> int:
    return _chunks_serial(actions, *bound.records)


@njit(cache=True)
def _env_step_parallel(actions: np.ndarray, bound: BoundRecords) -> int:
    return _chunks_parallel(actions, *bound.records)


# Below this many environments, starting threads costs more than it saves.
PARALLEL_MIN_ENVS = 64
# numba's OpenMP workers spin at every barrier by default (GOMP: some 300 k spins): where other
# jobs share the cores, the spinning thread holds the core the other one waits for, and a step
# of 256 environments took 8-15 ms instead of 0.2-0.6 ms (docs/benchmarks.md). Waiting passively
# alone cost a wake-up per step: on 2 idle cores 256 environments ran at 11.3x Pendulum-v1
# against 17.6x spinning. A short spin (10 k, some microseconds) before sleeping keeps both:
# 17.4x idle, 12.6x beside two busy loops (passive 10.2x, spinning 10.1x). Read when numba starts
# its threads (a user's setting wins).
os.environ.setdefault("OMP_WAIT_POLICY", "passive")
os.environ.setdefault("GOMP_SPINCOUNT", "10000")


def episode_generator(seed: int | None) -> np.random.Generator:
    """The generator an environment seeded with `seed` draws its episodes from (Gymnasium's;
    imported here, so that the prototype's host, which has no gymnasium, can load the compiled
    kernels whose cache names this module)."""
    from gymnasium.utils import seeding

    return seeding.np_random(seed)[0]


def episode_randomisation(
    randomisation: RandomisationConfig, mixture: list[MixtureComponent], rng: np.random.Generator
) -> RandomisationConfig:
    """The conditions one episode draws from: a mixture component with its probability, else
    `randomisation`. Without a mixture nothing is drawn, so seeds give the subjects they gave."""
    if not mixture:
        return randomisation
    u = rng.uniform()
    for component in mixture:
        if u < component.probability:
            return component.randomisation
        u -= component.probability
    return randomisation


def reset_episodes(
    batch: AnkleBatch, randomisation: RandomisationConfig, rngs: list[np.random.Generator],
    ids: np.ndarray, mixture: list[MixtureComponent] | None = None, walk: WalkConfig | None = None,
) -> None:
    """Reset ankles `ids` of a batch to new episodes: each draws its subject from the
    randomisation ranges (or a `mixture` component), then its stride seed, then (a `walk`
    with a chain) its walk, from its own episode generator (what the environments and the
    scenario sets share, so both meet the same subjects and walks)."""
    subjects, seeds, plans = [], [], []
    for rng in rngs:
        conditions = episode_randomisation(randomisation, mixture or [], rng)
        subject = SubjectParameters.draw(
            batch.cfg, conditions, rng, batch.gait.speed_range_m_s, batch.gait.conditions,
            batch.gait.condition_masses_kg,
        )
        subjects.append(subject)
        seeds.append(int(rng.integers(2**31)))
        if walk is not None:
            plans.append(draw_plan(batch.walk_library, walk, rng, float(subject.walking_speed_m_s[0])))
    batch.reset(seeds, SubjectParameters.stack(subjects), ids, plans if walk is not None else None)


class AnkleEnvCore:
    """n environments: `reset(ids)`, `step(actions)`; results in `obs`, `rewards`, `truncated`.
    `feedforward` and `phase` are the project's controllers.feedforward and
    controllers.phase_estimate: the residual action's base command and the sensed phase."""

    def __init__(
        self,
        dynamics: DynamicsConfig,
        env: EnvConfig,
        n_envs: int,
        force_sensing: ForceSensing | None = None,
        feedforward: FeedforwardConfig | None = None,
        phase: PhaseEstimateConfig | None = None,
    ) -> None:
        if env.action.reads_schedule and feedforward is None:
            raise ValueError(
                f"env.action (mode={env.action.mode}, schedule_alone_from_pct="
                f"{env.action.schedule_alone_from_pct:g}): the environment needs the feedforward "
                "schedule (pass feedforward=cfg.controllers.feedforward)"
            )
        self.dynamics_cfg, self.cfg, self.n_envs = dynamics, env, n_envs
        self.feedforward = feedforward or FeedforwardConfig()
        self.phase_cfg = phase or PhaseEstimateConfig()
        self.batch = AnkleBatch(dynamics, n_envs, force_sensing=force_sensing)
        control_dt_s = self.batch.control_dt_s
        obs = env.observation
        self.names = observation_names(obs)
        reference = observation_reference_deg(obs, dynamics, self.batch.gait, env.action)
        self.obs_params = observation_params(obs, control_dt_s, reference, env.action)
        self.phase_params = phase_params(self.phase_cfg)
        self.action_params = action_params(env.action, dynamics.servo, self.feedforward, control_dt_s)
        self.low, self.high = self.obs_params.low, self.obs_params.high
        self.obs = np.zeros((n_envs, len(self.names)), dtype=np.float32)
        self.rewards = np.zeros(n_envs)
        self.obs_state = np.zeros((n_envs, observation_state_width(self.phase_cfg)))
        self.clipped = np.zeros(n_envs, dtype=np.int64)
        self.saturated = np.zeros(n_envs, dtype=np.int64)
        self.last_correction_deg = np.zeros(n_envs)
        self.np_randoms = [np.random.default_rng() for _ in range(n_envs)]
        parallel = n_envs >= PARALLEL_MIN_ENVS
        self.kernel = BoundKernel(_env_step_parallel if parallel else _env_step_serial)
        self._observe_kernel = BoundKernel(_observe_rows)
        self._reset_kernel = BoundKernel(_reset_rows)
        self._arrays: EnvArrays | None = None
        r = env.reward
        residual = env.action.mode == "residual"
        self.p_env = EnvParams(
            tracking_weight_per_deg2=float(r.tracking_weight_per_deg2),
            early_mid_stance_weight=float(r.early_mid_stance_weight),
            other_stance_weight=float(r.other_stance_weight),
            effort_weight_per_deg=float(r.effort_weight_per_deg),
            action_scale_deg=(
                self.action_params.residual_range_deg if residual else self.action_params.half_travel_deg
            ),
            servo_travel_weight_per_deg=float(r.servo_travel_weight_per_deg),
            residual_weight_per_deg=float(r.residual_weight_per_deg),
            end_stop_penalty=float(r.end_stop_penalty),
            early_mid_lo_pct=float(EARLY_MID_STANCE_PCT[0]),
            early_mid_hi_pct=float(EARLY_MID_STANCE_PCT[1]),
            control_dt_s=float(control_dt_s),
            chunks=get_num_threads() if parallel else 1,
        )
        # never replaced
        self._reset_kernel.bind(self.obs_state, self.clipped, self.saturated, self.last_correction_deg)
        self._bind()

    def seed(self, i: int, seed: int | None) -> None:
        """Seed environment i's episode generator (subjects and stride seeds come from it)."""
        self.np_randoms[i] = episode_generator(seed)

    def _bind(self) -> None:
        """Gather the kernel's arrays (again whenever a table or delay line was replaced)."""
        b = self.batch
        self._arrays = reuse_record(self._arrays, EnvArrays(
            obs=self.obs, rewards=self.rewards, obs_state=self.obs_state, clipped=self.clipped,
            saturated=self.saturated,
            last_command_deg=b.last_command_deg, last_correction_deg=self.last_correction_deg,
            gait_pct=b.gait_pct, theta_ref_deg=b.theta_ref_deg,
            stance_pct=b.current_stance_pct, sensed_rear_N=b.sensed_rear_N,
            sensed_fore_N=b.sensed_fore_N,
        ))
        ankle_arrays = b.kernel_arrays()
        bound = self.kernel.bound
        if not bound or bound[0] is not self._arrays or bound[1] is not ankle_arrays:
            self.kernel.bind(
                self._arrays, ankle_arrays, self.p_env, b.p_ankle, b.p_damper, self.obs_params,
                self.phase_params, self.action_params,
            )
            self._observe_kernel.bind(self._arrays, ankle_arrays, self.obs_params, self.phase_params)

    def _observe(self, ids: np.ndarray) -> None:
        self._observe_kernel(np.ascontiguousarray(ids, dtype=np.int64))

    def reset(self, ids: np.ndarray) -> None:
        """New episodes for environments `ids`: a subject drawn from the randomisation ranges
        and a stride seed, both from each environment's own episode generator; the
        observation builder's state (heel-strike clock, phase, velocity, history) starts anew."""
        ids = np.ascontiguousarray(ids, dtype=np.int64)
        reset_episodes(
            self.batch, self.cfg.randomisation, [self.np_randoms[i] for i in ids], ids,
            self.cfg.randomisation_mixture, self.cfg.walk,
        )
        self._reset_kernel(ids)
        self._bind()
        self._observe(ids)

    def step(self, actions: np.ndarray) -> np.ndarray | None:
        """Advance every environment; returns the ids whose episode is over (or None)."""
        b = self.batch
        actions = np.ascontiguousarray(actions, dtype=np.float64)
        if actions.ndim != 1:
            actions = actions.reshape(-1)
        result = self.kernel(actions)
        if result < 0:
            i = -result - 1
            raise ValueError(f"action[{i}]={actions[i]}: must be a finite number in [-1, 1]")
        if result == 0:
            return None
        done = np.flatnonzero(b.step_index >= b.steps_in_stride)
        b.next_strides(done)
        self._bind()
        self._observe(done)
        length = b.walk_strides[done] if self.cfg.walk is not None else self.cfg.strides_per_episode
        over = done[b.stride_count[done] >= length]
        return over if over.size else None


def configured_core(
    dynamics: DynamicsConfig | None, env: EnvConfig | None, force_sensing: str | None, n_envs: int,
    feedforward: FeedforwardConfig | None = None, phase: PhaseEstimateConfig | None = None,
) -> AnkleEnvCore:
    """The core behind both Gymnasium classes: defaults filled in, the registered variant's
    force sensing applied to a copy of the environment configuration."""
    from envs.force_sensing import make_force_sensing

    dynamics = dynamics or DynamicsConfig()
    env = (env or EnvConfig()).model_copy(deep=True)
    if force_sensing is not None:
        env.observation.force_sensing = force_sensing
    sensing = make_force_sensing(env.observation, dynamics)
    return AnkleEnvCore(dynamics, env, n_envs, sensing, feedforward, phase)
