"""A batch of simulated ankles, each walking its own sequence of strides.

`AnkleBatch` owns the state of n ankles (angle, velocity, servo, accumulators) and the inputs of
each one's current stride, tabulated at the control rate (reference, forces) and at the
integrator rate (external torque). `step(command_deg)` advances every ankle by one control
period in a single compiled call; when an ankle's stride ends, its next stride is drawn from
its own random generator, so ankle i of a batch reproduces a lone ankle seeded the same way.
One environment is a batch of one; `ankle simulate`, the Gymnasium environments and
`ankle compare` all run on this class.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from envs.damper import Damper, damping_law_Ns_per_m
from envs.dynamics import AnkleParams, integrate_interval, pack_ankle_params
from envs.env_config import DynamicsConfig, RandomisationConfig
from envs.force_sensing import ForceSensing, ForceSession, GaussianForceSensing
from envs.gait import PACKED_SLICES, GaitModel
from envs.kernel_args import BoundKernel, BoundRecords, reuse_record
from envs.servo import servo_advance, valve_deg_from_servo
from envs.walks import NOT_A_WALK, WalkLibrary, WalkPlan

# Columns of AnkleBatch.state.
S_THETA, S_OMEGA, S_SERVO, S_DAMPER_DEG, S_DAMPING, S_CONTACT, S_ENERGY, S_HITS, S_TRAVEL = range(9)
N_STATE = 9
# Everything AnkleBatch keeps per ankle (one row or entry each), besides generators and subjects.
PER_ANKLE_ARRAYS = (
    "state", "delay_line", "step_index", "steps_in_stride", "stride_count", "current_stance_pct",
    "time_s", "last_command_deg", "gait_pct", "theta_ref_deg", "force_rear_N", "force_fore_N",
    "tau_ext_Nm", "sensed_rear_N", "sensed_fore_N", "tau_ext_sub_Nm", "stride_label",
)
PACKED_SIZE = max(stop for _, stop in PACKED_SLICES.values())  # one row of GaitModel.packed_curves
# Second seed word of each ankle's sensor-noise generator (independent of its gait draws).
SENSOR_STREAM = 1


class DamperParams(NamedTuple):
    """The damper law's coefficients and the servo's travel and gear, as the kernel reads them."""

    fit_A_Ns_per_m: float
    fit_k_per_deg: float
    fit_c_Ns_per_m: float
    servo_min_deg: float
    servo_max_deg: float
    gear_ratio: float


class AnkleArrays(NamedTuple):
    """The batch's arrays the step kernel reads and writes, passed by name (built only by
    `AnkleBatch.kernel_arrays`, again whenever a table or the delay line is replaced)."""

    state: np.ndarray  # (n, N_STATE), columns S_*
    delay_line: np.ndarray  # (n, longest latency + 1) servo commands, newest first
    latency_steps: np.ndarray
    max_servo_step_deg: np.ndarray
    damping_scale: np.ndarray
    step_index: np.ndarray  # control step within the current stride
    steps_in_stride: np.ndarray
    time_s: np.ndarray
    tau_ext_sub_Nm: np.ndarray  # (n, steps * n_sub) external torque at the integrator's steps
    n_sub: int  # integrator sub-steps per control step
    control_dt_s: float


@njit(cache=True)
def advance_ankle(
    i: int, command_deg: float, a: AnkleArrays, ankle: AnkleParams, damper: DamperParams
) -> None:
    """Ankle i through one control period: servo (latency, slew), damping, dynamics, clock."""
    state = a.state
    servo_old = state[i, S_SERVO]
    servo = servo_advance(
        a.delay_line[i], a.latency_steps[i], command_deg, servo_old,
        a.max_servo_step_deg[i], damper.servo_min_deg, damper.servo_max_deg,
    )
    damper_deg = valve_deg_from_servo(servo, damper.servo_min_deg, damper.gear_ratio)
    damping = a.damping_scale[i] * damping_law_Ns_per_m(
        damper_deg, damper.fit_A_Ns_per_m, damper.fit_k_per_deg, damper.fit_c_Ns_per_m
    )
    theta, omega, dissipated, touched = integrate_interval(
        state[i, S_THETA], state[i, S_OMEGA], a.tau_ext_sub_Nm[i], a.step_index[i] * a.n_sub,
        a.n_sub, damping, ankle,
    )
    if touched and state[i, S_CONTACT] == 0.0:
        state[i, S_HITS] += 1.0
    state[i, S_THETA] = theta
    state[i, S_OMEGA] = omega
    state[i, S_SERVO] = servo
    state[i, S_DAMPER_DEG] = damper_deg
    state[i, S_DAMPING] = damping
    state[i, S_CONTACT] = 1.0 if touched else 0.0
    state[i, S_ENERGY] += dissipated
    state[i, S_TRAVEL] += abs(servo - servo_old)
    a.step_index[i] += 1
    a.time_s[i] += a.control_dt_s


@njit(cache=True)
def _step_kernel(command_deg: np.ndarray, bound: BoundRecords) -> int:
    """Every ankle through one control period; returns how many finished their stride.
    `bound`: AnkleArrays, AnkleParams, DamperParams."""
    a, ankle, damper = bound.records
    n_done = 0
    for i in range(a.state.shape[0]):
        advance_ankle(i, command_deg[i], a, ankle, damper)
        if a.step_index[i] >= a.steps_in_stride[i]:
            n_done += 1
    return n_done


@njit(cache=True)
def interp_pct(curve: np.ndarray, pct: float) -> float:
    """Linear interpolation of a curve given at 0, 1, ..., 100 % (PCT_GRID)."""
    k = min(int(pct), 99)
    return curve[k] + (pct - k) * (curve[k + 1] - curve[k])


@njit(cache=True)
def _tabulate_kernel(
    ids: np.ndarray, n_steps: np.ndarray, duration_s: np.ndarray, control_dt_s: float, n_sub: int,
    curves: np.ndarray, gait_pct: np.ndarray, theta_ref_deg: np.ndarray,
    force_rear_N: np.ndarray, force_fore_N: np.ndarray, tau_ext_Nm: np.ndarray,
    tau_ext_sub_Nm: np.ndarray,
) -> None:
    """Rows `ids` of the stride tables: curves[r] (reference, rear, fore, torque over
    PCT_GRID) at control times 0..n_steps[r], and the torque at the integrator's mid-steps."""
    sub_dt_s = control_dt_s / n_sub
    for r in range(ids.shape[0]):
        i, c, d = ids[r], curves[r], duration_s[r]
        for k in range(n_steps[r] + 1):
            pct = min(100.0 * k * control_dt_s / d, 100.0)
            gait_pct[i, k] = pct
            theta_ref_deg[i, k] = interp_pct(c[0], pct)
            force_rear_N[i, k] = interp_pct(c[1], pct)
            force_fore_N[i, k] = interp_pct(c[2], pct)
            tau_ext_Nm[i, k] = interp_pct(c[3], pct)
        for j in range(n_steps[r] * n_sub):
            pct = min(100.0 * (j + 0.5) * sub_dt_s / d, 100.0)
            tau_ext_sub_Nm[i, j] = interp_pct(c[3], pct)


def draw_condition(chosen: list[str] | None, names: list[str], rng: np.random.Generator) -> np.ndarray:
    """The index (into `names`) of one of the `chosen` gait conditions, uniformly; -1 if none."""
    if not chosen:
        return np.array([-1], dtype=np.int64)
    pick = chosen[int(rng.integers(len(chosen)))]
    if pick not in names:
        valid = ", ".join(names)
        raise ValueError(f"randomisation.conditions: {pick!r} is not a gait condition; valid: {valid}")
    return np.array([names.index(pick)], dtype=np.int64)


@dataclass
class SubjectParameters:
    """Per-ankle conditions (one value per ankle), the target of domain randomisation."""

    body_mass_kg: np.ndarray
    walking_speed_m_s: np.ndarray  # NaN: the configured task's own speed
    stride_variability: np.ndarray
    servo_slew_deg_per_s: np.ndarray
    servo_latency_s: np.ndarray
    damping_scale: np.ndarray  # multiplies b(phi): the damper fit's error
    force_noise_N: np.ndarray  # sensed-force error (Gaussian sensing)
    force_offset_N: np.ndarray
    force_drift_N_per_s: np.ndarray
    condition: np.ndarray  # index into the gait dataset's conditions; -1: the configured task/speed

    @classmethod
    def nominal(cls, cfg: DynamicsConfig, n: int) -> SubjectParameters:
        """n copies of the configured subject (no randomisation)."""
        speed = cfg.gait.walking_speed_m_s
        return cls(
            body_mass_kg=np.full(n, cfg.gait.body_mass_kg),
            walking_speed_m_s=np.full(n, np.nan if speed is None else speed),
            stride_variability=np.full(n, cfg.gait.stride_variability),
            servo_slew_deg_per_s=np.full(n, cfg.servo.slew_deg_per_s),
            servo_latency_s=np.full(n, cfg.servo.latency_s),
            damping_scale=np.ones(n),
            force_noise_N=np.full(n, RandomisationConfig().force_noise_N[0]),
            force_offset_N=np.zeros(n),
            force_drift_N_per_s=np.zeros(n),
            condition=np.full(n, -1, dtype=np.int64),
        )

    @classmethod
    def draw(
        cls, cfg: DynamicsConfig, randomisation: RandomisationConfig, rng: np.random.Generator,
        speed_range_m_s: tuple[float, float], conditions: list[str] | None = None,
        condition_masses_kg: list[float] | None = None,
    ) -> SubjectParameters:
        """One subject drawn from the randomisation ranges (fields in declaration order, so a
        seed gives the same subject whatever the batch). `conditions`: the gait dataset's
        condition names, which `randomisation.conditions` draws from (last, so sets without
        conditions draw exactly as before); `condition_masses_kg`, their subjects' masses, which
        `randomisation.body_mass_kg: condition` gives the subject (no draw of its own)."""
        r = randomisation
        if r.walking_speed_m_s == "all" and np.isnan(speed_range_m_s[0]):
            raise ValueError(
                "randomisation.walking_speed_m_s=all: the gait dataset has no speed_conditions; "
                "draw its conditions instead (randomisation.conditions)"
            )
        speeds = speed_range_m_s if r.walking_speed_m_s == "all" else r.walking_speed_m_s

        def draw(span: tuple[float, float] | None, default: float) -> np.ndarray:
            if span is None:
                return np.array([default])
            lo, hi = span
            return np.array([lo if lo == hi else rng.uniform(lo, hi)])

        speed = cfg.gait.walking_speed_m_s
        mass_span = None if r.body_mass_kg == "condition" else r.body_mass_kg
        subject = cls(
            body_mass_kg=draw(mass_span, cfg.gait.body_mass_kg),
            walking_speed_m_s=draw(speeds, np.nan if speed is None else speed),
            stride_variability=draw(r.stride_variability, cfg.gait.stride_variability),
            servo_slew_deg_per_s=draw(r.servo_slew_deg_per_s, cfg.servo.slew_deg_per_s),
            servo_latency_s=draw(r.servo_latency_s, cfg.servo.latency_s),
            damping_scale=draw(r.damping_scale, 1.0),
            force_noise_N=draw(r.force_noise_N, 0.0),
            force_offset_N=draw(r.force_offset_N, 0.0),
            force_drift_N_per_s=draw(r.force_drift_N_per_s, 0.0),
            condition=draw_condition(r.conditions, conditions or [], rng),
        )
        if r.body_mass_kg == "condition" and subject.condition[0] >= 0 and condition_masses_kg:
            subject.body_mass_kg = np.array([condition_masses_kg[int(subject.condition[0])]])
        return subject

    @staticmethod
    def stack(subjects: list[SubjectParameters]) -> SubjectParameters:
        """One batch's parameters from single subjects, in order."""
        return SubjectParameters(**{
            f: np.concatenate([getattr(s, f) for s in subjects])
            for f in SubjectParameters.__dataclass_fields__
        })


class AnkleBatch:
    """n ankles stepped together at the control rate (see module docstring)."""

    def __init__(
        self, cfg: DynamicsConfig, n_envs: int, gait: GaitModel | None = None,
        force_sensing: ForceSensing | None = None,
    ) -> None:
        self.cfg = cfg
        self.force_sensing = force_sensing or GaussianForceSensing()
        self.n_envs = n_envs
        self.gait = gait or GaitModel(cfg.gait)
        self.damper = Damper(cfg.damper, cfg.servo)
        self.control_dt_s = float(cfg.integrator.control_dt_s)
        self.n_sub = int(cfg.integrator.substeps)
        self.p_ankle = pack_ankle_params(cfg.ankle, self.control_dt_s / self.n_sub)
        self.p_damper = DamperParams(
            fit_A_Ns_per_m=float(cfg.damper.fit_A_Ns_per_m),
            fit_k_per_deg=float(cfg.damper.fit_k_per_deg),
            fit_c_Ns_per_m=float(cfg.damper.fit_c_Ns_per_m),
            servo_min_deg=float(cfg.servo.min_deg),
            servo_max_deg=float(cfg.servo.max_deg),
            gear_ratio=float(cfg.servo.gear_ratio),
        )
        self.state = np.zeros((n_envs, N_STATE))
        self.step_index = np.zeros(n_envs, dtype=np.int64)
        self.steps_in_stride = np.zeros(n_envs, dtype=np.int64)
        self.stride_count = np.zeros(n_envs, dtype=np.int64)
        self.current_stance_pct = np.zeros(n_envs)
        self.time_s = np.zeros(n_envs)
        self.last_command_deg = np.zeros(n_envs)
        self._none_done = np.zeros(n_envs, dtype=bool)
        self._none_done.flags.writeable = False  # returned by step() when no stride ended
        self.rngs = [np.random.default_rng(i) for i in range(n_envs)]
        # one sensor session per ankle, opened anew whenever its episode starts from a seed
        self.sensor_sessions: list[ForceSession] = [
            self.force_sensing.open_session(np.random.default_rng([i, SENSOR_STREAM])) for i in range(n_envs)
        ]
        self.subjects = SubjectParameters.nominal(cfg, n_envs)
        # walks (envs/walks.py): each ankle's plan (None: it walks its subject's strides), the
        # label of its current stride (the truth of every control step) and the walk's length
        self.walk_plans: list[WalkPlan | None] = [None] * n_envs
        self.stride_label = np.full(n_envs, NOT_A_WALK, dtype=np.int64)
        self.walk_strides = np.zeros(n_envs, dtype=np.int64)
        self._walk_library: WalkLibrary | None = None
        self._packed_curves = np.zeros((n_envs, PACKED_SIZE))
        self.latency_steps = np.zeros(n_envs, dtype=np.int64)
        self.max_servo_step_deg = np.zeros(n_envs)
        self.delay_line = np.zeros((n_envs, 1))
        self._apply_subjects(np.arange(n_envs))
        self._arrays: AnkleArrays | None = None
        self._step = BoundKernel(_step_kernel)
        self._capacity = 0
        self._allocate_tables(int(math.ceil(2.0 / self.control_dt_s)))

    @property
    def walk_library(self) -> WalkLibrary:
        """The stride rows of walks under this batch's gait model (made when first needed)."""
        if self._walk_library is None:
            self._walk_library = WalkLibrary(self.gait)
        return self._walk_library

    @property
    def integrator_dt_s(self) -> float:
        """The integrator's sub-step (s)."""
        return self.p_ankle.step_s

    def _allocate_tables(self, capacity: int) -> None:
        """Per-ankle tables of the current stride; grown when a longer stride comes."""
        old = self._capacity
        self._capacity = capacity
        n = self.n_envs

        def grow(name: str, shape: tuple[int, ...]) -> None:
            new = np.zeros(shape)
            if old:
                prev = getattr(self, name)
                new[:, : prev.shape[1]] = prev
            setattr(self, name, new)

        for name in ("gait_pct", "theta_ref_deg", "force_rear_N", "force_fore_N", "tau_ext_Nm",
                     "sensed_rear_N", "sensed_fore_N"):
            grow(name, (n, capacity + 1))
        grow("tau_ext_sub_Nm", (n, (capacity + 1) * self.n_sub))

    def _apply_subjects(self, ids: np.ndarray) -> None:
        """What the chosen ankles' subjects imply: their curves, latency in steps and slew per
        step. The delay line is as long as the longest latency needs and only ever grows (an
        ankle reads only its own latency's entry)."""
        s = self.subjects
        self._packed_curves[ids] = self.gait.packed_curves(s.walking_speed_m_s[ids], s.condition[ids])
        self.latency_steps[ids] = np.rint(s.servo_latency_s[ids] / self.control_dt_s).astype(np.int64)
        self.max_servo_step_deg[ids] = s.servo_slew_deg_per_s[ids] * self.control_dt_s
        width = int(self.latency_steps.max()) + 1
        if width > self.delay_line.shape[1]:
            grown = np.zeros((self.n_envs, width))
            grown[:, : self.delay_line.shape[1]] = self.delay_line
            self.delay_line = grown

    def reset(
        self,
        seeds: list[int | None] | None = None,
        subjects: SubjectParameters | None = None,
        env_ids: np.ndarray | None = None,
        walks: list[WalkPlan | None] | None = None,
    ) -> None:
        """Reset the chosen ankles (all by default): state at rest on the plantarflexion
        stop (or 0 deg without stops), servo at minimum damping, a new stride drawn (with
        `walks`, one plan per chosen ankle: its strides come from the plan)."""
        ids = np.arange(self.n_envs) if env_ids is None else np.asarray(env_ids)
        for k, i in enumerate(ids):
            plan = None if walks is None else walks[k]
            self.walk_plans[i] = plan
            self.walk_strides[i] = 0 if plan is None else plan.strides
        if subjects is not None:
            for field in SubjectParameters.__dataclass_fields__:
                getattr(self.subjects, field)[ids] = getattr(subjects, field)
            self._apply_subjects(ids)
        stops = self.cfg.ankle.end_stops
        theta0 = math.radians(stops.plantarflexion_deg) if stops.enabled else 0.0
        servo0 = self.cfg.servo.min_deg
        if seeds is not None:
            for k, i in enumerate(ids):
                if seeds[k] is not None:
                    self.rngs[i] = np.random.default_rng(seeds[k])
                    self.sensor_sessions[i] = self.force_sensing.open_session(
                        np.random.default_rng([seeds[k], SENSOR_STREAM])
                    )
        self.state[ids] = 0.0
        self.state[ids, S_THETA] = theta0
        self.state[ids, S_SERVO] = servo0
        damping0_Ns_per_m = float(self.damper.damping_Ns_per_m(0.0))
        self.state[ids, S_DAMPING] = self.subjects.damping_scale[ids] * damping0_Ns_per_m
        self.delay_line[ids] = servo0
        self.last_command_deg[ids] = servo0
        self.time_s[ids] = 0.0
        self.stride_count[ids] = 0
        self._begin_strides(ids)

    def _begin_strides(self, ids: np.ndarray) -> None:
        """Draw the next stride of each chosen ankle and tabulate its inputs and sensed forces
        (in one go: at the scale of thousands of ankles this is a visible share of a step)."""
        s = self.subjects
        packed = self._packed_curves[ids]
        self.stride_label[ids] = NOT_A_WALK
        walking = self.walk_strides[ids] > 0  # a steady batch skips the loop
        for k in np.flatnonzero(walking):
            i = ids[k]
            plan = self.walk_plans[i]  # past its end, a walk repeats its last stride
            j = min(int(self.stride_count[i]), plan.strides - 1)
            packed[k] = plan.rows[j]
            self.stride_label[i] = plan.labels[j]
        stride = self.gait.sample_strides(
            [self.rngs[i] for i in ids], s.body_mass_kg[ids], s.walking_speed_m_s[ids],
            s.stride_variability[ids], packed=packed,
        )
        n_steps = np.maximum(2, np.rint(stride.duration_s / self.control_dt_s)).astype(np.int64)
        if n_steps.max() > self._capacity:
            self._allocate_tables(int(n_steps.max()) + 16)
        curves = np.stack(
            [stride.theta_ref_deg, stride.force_rear_N, stride.force_fore_N, stride.tau_ext_Nm], axis=1
        )
        _tabulate_kernel(
            np.asarray(ids, dtype=np.int64), n_steps, stride.duration_s, self.control_dt_s,
            self.n_sub, curves, self.gait_pct, self.theta_ref_deg, self.force_rear_N,
            self.force_fore_N, self.tau_ext_Nm, self.tau_ext_sub_Nm,
        )
        true_N = np.stack([self.force_rear_N[ids], self.force_fore_N[ids]], axis=-1)
        # as Python numbers once: per ankle, numpy's scalar indexing cost more than the sensing
        per_ankle = zip(
            np.asarray(ids).tolist(), (n_steps + 1).tolist(), self.time_s[ids].tolist(),
            s.force_noise_N[ids].tolist(), s.force_offset_N[ids].tolist(),
            s.force_drift_N_per_s[ids].tolist(),
        )
        for k, (i, n, t0_s, noise_N, offset_N, drift_N_per_s) in enumerate(per_ankle):
            sensed = self.sensor_sessions[i].sense(
                true_N[k, :n], t0_s, self.control_dt_s, noise_N, offset_N, drift_N_per_s
            )
            self.sensed_rear_N[i, :n] = sensed[:, 0]
            self.sensed_fore_N[i, :n] = sensed[:, 1]
        self.steps_in_stride[ids] = n_steps
        self.current_stance_pct[ids] = stride.stance_pct
        self.step_index[ids] = 0

    def clone_ankle(self, i: int, n: int) -> AnkleBatch:
        """n copies of ankle i in its present state, down to its random generators: each copy
        walks the strides ankle i would walk (the oracle tries commands on them)."""
        twin = AnkleBatch(self.cfg, n, gait=self.gait, force_sensing=self.force_sensing)
        twin.subjects = SubjectParameters(**{
            f: np.repeat(getattr(self.subjects, f)[i : i + 1], n)
            for f in SubjectParameters.__dataclass_fields__
        })
        twin._apply_subjects(np.arange(n))
        twin.delay_line = np.zeros((n, self.delay_line.shape[1]))  # the same width as the original
        twin._allocate_tables(self._capacity)
        for name in PER_ANKLE_ARRAYS:
            getattr(twin, name)[:] = getattr(self, name)[i]
        twin.walk_plans = [self.walk_plans[i]] * n
        twin.walk_strides[:] = self.walk_strides[i]
        twin._walk_library = self._walk_library
        twin.rngs = [copy.deepcopy(self.rngs[i]) for _ in range(n)]
        # a copy of the sensor's generator, and a session of the copy's own (the twin re-tares)
        twin.sensor_sessions = [
            self.force_sensing.open_session(copy.deepcopy(self.sensor_sessions[i].rng)) for _ in range(n)
        ]
        return twin

    def current(self, table: np.ndarray) -> np.ndarray:
        """This control step's entry of a per-stride table, for every ankle."""
        return table[np.arange(self.n_envs), self.step_index]

    def step(self, command_deg: np.ndarray) -> np.ndarray:
        """Advance every ankle by one control period under the servo commands (deg).

        Returns a boolean array: True where that ankle finished a stride with this step
        (its next stride has been drawn already).
        """
        command = np.ascontiguousarray(command_deg, dtype=np.float64)
        self.last_command_deg[:] = command
        arrays = self.kernel_arrays()
        if not self._step.bound or self._step.bound[0] is not arrays:
            self._step.bind(arrays, self.p_ankle, self.p_damper)
        n_done = self._step(command)
        done = self.step_index >= self.steps_in_stride if n_done else self._none_done
        if n_done:
            self.next_strides(np.flatnonzero(done))
        return done

    def kernel_arrays(self) -> AnkleArrays:
        """The arrays `advance_ankle` works on, by name (the same record while none was
        replaced: a table grew, the delay line widened, a clone took new subjects)."""
        self._arrays = reuse_record(self._arrays, AnkleArrays(
            state=self.state, delay_line=self.delay_line, latency_steps=self.latency_steps,
            max_servo_step_deg=self.max_servo_step_deg, damping_scale=self.subjects.damping_scale,
            step_index=self.step_index, steps_in_stride=self.steps_in_stride, time_s=self.time_s,
            tau_ext_sub_Nm=self.tau_ext_sub_Nm, n_sub=self.n_sub, control_dt_s=self.control_dt_s,
        ))
        return self._arrays

    def next_strides(self, ids: np.ndarray) -> None:
        """The chosen ankles finished their stride: count it and draw the next one."""
        self.stride_count[ids] += 1
        self._begin_strides(ids)
