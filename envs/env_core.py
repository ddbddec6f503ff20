"""Episode logic of n ankle environments on one `AnkleBatch`: actions, rewards, observations,
resets and domain randomisation.

One compiled kernel steps all n environments, so the single Gymnasium environment (n = 1) and
the batched one (n in the thousands) run the same code; environment i of a batch seeded with
s + i walks exactly the trajectory of a single environment seeded with s + i.

Reward per control step (weights in `RewardConfig`): minus the squared tracking error (deg^2)
weighted over stance (10-55 % weighs most), minus servo effort |delta command| (deg), minus a
penalty per new end-stop contact.
"""

from __future__ import annotations

import math
from types import FunctionType

import numpy as np
from gymnasium.utils import seeding
from numba import njit, prange

from envs.config import DynamicsConfig, EnvConfig
from envs.force_sensing import ForceSensing
from envs.metrics import EARLY_MID_STANCE_PCT
from envs.observation import (
    O_LAST_ACTION,
    O_TIME_SINCE_STRIKE,
    observation_bounds,
    observation_flags,
    observation_names,
    observe_into,
)
from envs.simulator import S_HITS, S_OMEGA, S_THETA, AnkleBatch, SubjectParameters, advance_ankle

# Entries of the environment parameter vector handed to the kernel.
(E_DT, E_SERVO_MIN, E_HALF_TRAVEL, E_TRACK, E_EARLY, E_OTHER, E_EFFORT, E_STOP, E_LO, E_HI, E_THRESHOLD) = (
    range(11)
)


def _env_step(
    actions: np.ndarray,
    obs: np.ndarray,
    rewards: np.ndarray,
    obs_state: np.ndarray,
    clipped: np.ndarray,
    time_s: np.ndarray,
    last_command_deg: np.ndarray,
    steps_in_stride: np.ndarray,
    gait_pct: np.ndarray,
    theta_ref_deg: np.ndarray,
    stance_pct: np.ndarray,
    sensed_rear_N: np.ndarray,
    sensed_fore_N: np.ndarray,
    p_env: np.ndarray,
    flags: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    state: np.ndarray,
    delay_line: np.ndarray,
    latency_steps: np.ndarray,
    max_servo_step_deg: np.ndarray,
    damping_scale: np.ndarray,
    step_index: np.ndarray,
    tau_ext_sub: np.ndarray,
    n_sub: int,
    p_ankle: np.ndarray,
    p_damper: np.ndarray,
) -> int:
    """Step every environment. Returns -(i + 1) if action i is not finite (nothing stepped),
    else the number of environments whose stride ended (their observation is left to the
    caller, who draws the next stride first)."""
    n = state.shape[0]
    for i in range(n):
        if not math.isfinite(actions[i]):
            return -(i + 1)
    n_done = 0
    for i in prange(n):
        a = actions[i]
        if a < -1.0 or a > 1.0:
            clipped[i] += 1
            a = min(max(a, -1.0), 1.0)
        k = step_index[i]
        pct = gait_pct[i, k]
        hits_before = state[i, S_HITS]
        command = p_env[E_SERVO_MIN] + (a + 1.0) * p_env[E_HALF_TRAVEL]
        last_command_deg[i] = command
        advance_ankle(
            i,
            command,
            state,
            delay_line,
            latency_steps,
            max_servo_step_deg,
            damping_scale,
            step_index,
            tau_ext_sub,
            n_sub,
            p_ankle,
            p_damper,
        )
        error_deg = math.degrees(state[i, S_THETA]) - theta_ref_deg[i, k + 1]
        if p_env[E_LO] <= pct <= p_env[E_HI]:
            weight = p_env[E_EARLY]
        elif pct <= stance_pct[i]:
            weight = p_env[E_OTHER]
        else:
            weight = 0.0
        effort_deg = abs(a - obs_state[i, O_LAST_ACTION]) * p_env[E_HALF_TRAVEL]
        rewards[i] = (
            -p_env[E_TRACK] * weight * error_deg * error_deg
            - p_env[E_EFFORT] * effort_deg
            - p_env[E_STOP] * (state[i, S_HITS] - hits_before)
        )
        obs_state[i, O_LAST_ACTION] = a
        obs_state[i, O_TIME_SINCE_STRIKE] += p_env[E_DT]
        time_s[i] += p_env[E_DT]
        if k + 1 >= steps_in_stride[i]:
            n_done += 1
        else:
            observe_into(
                obs[i],
                obs_state[i],
                sensed_rear_N[i, k + 1],
                sensed_fore_N[i, k + 1],
                state[i, S_THETA],
                state[i, S_OMEGA],
                flags,
                low,
                high,
                p_env[E_THRESHOLD],
            )
    return n_done


@njit(cache=True)
def _observe_rows(
    ids: np.ndarray,
    obs: np.ndarray,
    obs_state: np.ndarray,
    sensed_rear_N: np.ndarray,
    sensed_fore_N: np.ndarray,
    state: np.ndarray,
    step_index: np.ndarray,
    flags: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    threshold_N: float,
) -> None:
    """Observations of environments `ids` at their current step (after a reset or a new
    stride, where the step kernel leaves them to the caller)."""
    for i in ids:
        k = step_index[i]
        observe_into(
            obs[i],
            obs_state[i],
            sensed_rear_N[i, k],
            sensed_fore_N[i, k],
            state[i, S_THETA],
            state[i, S_OMEGA],
            flags,
            low,
            high,
            threshold_N,
        )


def _renamed(fn: FunctionType, name: str) -> FunctionType:
    """The same function under another name: numba's on-disk cache is keyed by name, so the
    serial and the parallel compilation of one function need two."""
    twin = FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    twin.__qualname__ = name
    return twin


_env_step_serial = njit(cache=True)(_env_step)
_env_step_parallel = njit(cache=True, parallel=True)(_renamed(_env_step, "_env_step_parallel"))
# Below this many environments, starting threads costs more than it saves.
PARALLEL_MIN_ENVS = 64


class AnkleEnvCore:
    """n environments: `reset(ids)`, `step(actions)`; results in `obs`, `rewards`, `truncated`."""

    def __init__(
        self,
        dynamics: DynamicsConfig,
        env: EnvConfig,
        n_envs: int,
        force_sensing: ForceSensing | None = None,
    ) -> None:
        self.dynamics_cfg, self.cfg, self.n_envs = dynamics, env, n_envs
        self.batch = AnkleBatch(dynamics, n_envs, force_sensing=force_sensing)
        self.names = observation_names(env.observation)
        self.flags = observation_flags(env.observation)
        self.low, self.high = observation_bounds(self.names)
        self.obs = np.zeros((n_envs, len(self.names)), dtype=np.float32)
        self.rewards = np.zeros(n_envs)
        self.obs_state = np.zeros((n_envs, 3))
        self.clipped = np.zeros(n_envs, dtype=np.int64)
        self.np_randoms = [np.random.default_rng() for _ in range(n_envs)]
        self._kernel = _env_step_parallel if n_envs >= PARALLEL_MIN_ENVS else _env_step_serial
        r, servo = env.reward, dynamics.servo
        self.p_env = np.array(
            [
                self.batch.control_dt_s,
                servo.min_deg,
                0.5 * servo.travel_deg,
                r.tracking_weight_per_deg2,
                r.early_mid_stance_weight,
                r.other_stance_weight,
                r.effort_weight_per_deg,
                r.end_stop_penalty,
                *EARLY_MID_STANCE_PCT,
                env.observation.heel_strike_threshold_N,
            ]
        )
        self._bind()

    def seed(self, i: int, seed: int | None) -> None:
        """Seed environment i's episode generator (subjects and stride seeds come from it)."""
        self.np_randoms[i], _ = seeding.np_random(seed)

    def _bind(self) -> None:
        """Gather the kernel's arguments (again whenever a table or delay line was replaced)."""
        b = self.batch
        self._args = (
            self.obs,
            self.rewards,
            self.obs_state,
            self.clipped,
            b.time_s,
            b.last_command_deg,
            b.steps_in_stride,
            b.gait_pct,
            b.theta_ref_deg,
            b.current_stance_pct,
            b.sensed_rear_N,
            b.sensed_fore_N,
            self.p_env,
            self.flags,
            self.low,
            self.high,
            *b.kernel_arrays(),
        )

    def _observe(self, ids: np.ndarray) -> None:
        b = self.batch
        _observe_rows(
            np.asarray(ids, dtype=np.int64),
            self.obs,
            self.obs_state,
            b.sensed_rear_N,
            b.sensed_fore_N,
            b.state,
            b.step_index,
            self.flags,
            self.low,
            self.high,
            self.p_env[E_THRESHOLD],
        )

    def reset(self, ids: np.ndarray) -> None:
        """New episodes for environments `ids`: a subject drawn from the randomisation ranges
        and a stride seed, both from each environment's own episode generator."""
        subjects, seeds = [], []
        for i in ids:
            rng = self.np_randoms[i]
            subjects.append(
                SubjectParameters.draw(
                    self.dynamics_cfg, self.cfg.randomisation, rng, self.batch.gait.speed_range_m_s
                )
            )
            seeds.append(int(rng.integers(2**31)))
        self.batch.reset(seeds, SubjectParameters.stack(subjects), ids)
        self.obs_state[ids] = 0.0
        self.obs_state[ids, O_LAST_ACTION] = -1.0
        self.clipped[ids] = 0
        self._bind()
        self._observe(ids)

    def step(self, actions: np.ndarray) -> np.ndarray | None:
        """Advance every environment; returns the ids whose episode is over (or None)."""
        result = self._kernel(actions, *self._args)
        if result < 0:
            i = -result - 1
            raise ValueError(f"action[{i}]={actions[i]}: must be a finite number in [-1, 1]")
        if result == 0:
            return None
        b = self.batch
        done = np.flatnonzero(b.step_index >= b.steps_in_stride)
        b.next_strides(done)
        self._bind()
        self._observe(done)
        over = done[b.stride_count[done] >= self.cfg.strides_per_episode]
        return over if over.size else None


def configured_core(
    dynamics: DynamicsConfig | None, env: EnvConfig | None, force_sensing: str | None, n_envs: int
) -> AnkleEnvCore:
    """The core behind both Gymnasium classes: defaults filled in, the registered variant's
    force sensing applied to a copy of the environment configuration."""
    from envs.force_sensing import make_force_sensing

    dynamics = dynamics or DynamicsConfig()
    env = (env or EnvConfig()).model_copy(deep=True)
    if force_sensing is not None:
        env.observation.force_sensing = force_sensing
    return AnkleEnvCore(dynamics, env, n_envs, make_force_sensing(env.observation, dynamics))
