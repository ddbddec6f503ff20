"""The observation vector: what a policy sees, built by one compiled function for the
environments, the policy controller (`ankle compare`, bundles) and the hardware deployer alike.

Entries (float32; each term switchable in `ObservationConfig`, in this order):
    force_rear_kN, force_fore_kN   sensed plantar forces
    theta_rad                      ankle angle, dorsiflexion positive (the encoder's, quantised
                                   to `encoder.resolution_deg` when set)
    theta_dot_rad_s                ankle angular velocity (`theta_dot_est_rad_s` when estimated
                                   from the encoder angle, `envs/encoder.py`)
    last_command                   last action applied, in [-1, 1]
    time_since_heel_strike_s       since the sensed total force last rose past the threshold
                                   (the step that read it, with no bounce filter: the first
                                   version's term, kept so its bundles stay valid; the phase's
                                   strike is timed between steps)
    gait_phase, stride_period_s    the sensed gait phase (0..1, 0 before the first heel strike)
                                   and stride-time estimate (`envs/phase.py`)
    theta_ref_rad, tracking_error_rad   the configured gait's reference angle at the sensed
                                   phase, and the measured angle minus it
    last_stance_peak_kN, last_stride_error_mean_rad, last_stride_error_rms_rad
                                   the last whole stride (sensed strike to strike): its peak
                                   total sensed force, and the mean and RMS of the tracking error
                                   over its sensed 10-55 % (0 until one stride is complete)
With `history_length` K > 1 the last K observations are stacked, newest first: the names of
the older ones carry "@t-1" .. "@t-(K-1)". Values are clipped into OBSERVATION_BOUNDS.

The builder's state for one ankle is a row of `obs_state` (columns O_*, then the phase
estimator's row); `reset_observation_state` starts an episode. The history lives in the
observation row itself: each build shifts it by one observation.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numba import njit

from envs.encoder import quantise_angle, velocity_alpha, velocity_update
from envs.env_config import ActionConfig, DynamicsConfig, ObservationConfig, PhaseEstimateConfig
from envs.kernel_args import BoundKernel, BoundRecords
from envs.metrics import EARLY_MID_STANCE_PCT
from envs.phase import (
    PH_STRIKES,
    PhaseParams,
    phase_params,
    phase_reset,
    phase_state_width,
    phase_update,
)
from envs.simulator import interp_pct
from sensing.stance import foot_loaded

if TYPE_CHECKING:
    from envs.gait import GaitModel

OBSERVATION_TERMS = (
    ("forces", ("force_rear_kN", "force_fore_kN")),
    ("ankle_angle", ("theta_rad",)),
    ("ankle_velocity", ("theta_dot_rad_s",)),
    ("last_command", ("last_command",)),
    ("time_since_heel_strike", ("time_since_heel_strike_s",)),
    ("gait_phase", ("gait_phase", "stride_period_s")),
    ("reference", ("theta_ref_rad", "tracking_error_rad")),
    ("last_stride", ("last_stance_peak_kN", "last_stride_error_mean_rad", "last_stride_error_rms_rad")),
)
ESTIMATED_VELOCITY_NAME = "theta_dot_est_rad_s"
OBSERVATION_BOUNDS = {
    "force_rear_kN": (-1.0, 5.0),
    "force_fore_kN": (-1.0, 5.0),
    "theta_rad": (-math.pi / 2, math.pi / 2),
    "theta_dot_rad_s": (-100.0, 100.0),
    ESTIMATED_VELOCITY_NAME: (-100.0, 100.0),
    "last_command": (-1.0, 1.0),
    "time_since_heel_strike_s": (0.0, 10.0),
    "gait_phase": (0.0, 1.0),
    "stride_period_s": (0.0, 5.0),
    "theta_ref_rad": (-math.pi / 2, math.pi / 2),
    "tracking_error_rad": (-math.pi, math.pi),
    "last_stance_peak_kN": (0.0, 10.0),
    "last_stride_error_mean_rad": (-math.pi, math.pi),
    "last_stride_error_rms_rad": (0.0, math.pi),
}
# The entries computed from the measured ankle angle (a deployment must stream the angle).
ANGLE_READING_NAMES = frozenset({
    "theta_rad", ESTIMATED_VELOCITY_NAME, "tracking_error_rad", "last_stride_error_mean_rad",
    "last_stride_error_rms_rad",
})
# Columns of one ankle's observation state (`obs_state`); the phase estimator's row follows.
# O_STRIDE_*: this stride's running peak load and error sums; O_LAST_*: the last whole stride's.
(
    O_LAST_ACTION, O_TIME_SINCE_STRIKE, O_LOADED, O_FRESH, O_THETA_PREV, O_VELOCITY,
    O_PHASE_PCT, O_STRIDE_S, O_STRIDE_PEAK_N, O_STRIDE_ERR_SUM, O_STRIDE_ERR_SQ, O_STRIDE_ERR_N,
    O_LAST_PEAK_N, O_LAST_ERR_MEAN, O_LAST_ERR_RMS, O_PHASE,
) = range(16)


class ObservationParams(NamedTuple):
    """The builder's configuration as the compiled code reads it (`observation_params`)."""

    flags: np.ndarray  # one per OBSERVATION_TERMS entry: switched on
    low: np.ndarray  # bounds of every entry, history included
    high: np.ndarray
    n_terms: int  # entries of one observation
    history_length: int
    control_dt_s: float
    reference_deg: np.ndarray  # the reference angle over 0..100 % (PCT_GRID)
    encoder_resolution_rad: float
    velocity_estimated: bool
    velocity_alpha: float
    track_phase: bool  # run the phase estimator (phase, reference or last-stride terms, residual actions)
    track_stride_error: bool  # the last stride's error figures (the last-stride term, earned authority)


def reads_ankle_angle(names: list[str]) -> bool:
    """Whether an observation with these entries needs the measured ankle angle."""
    return any(n.split("@")[0] in ANGLE_READING_NAMES for n in names)


def observation_names(cfg: ObservationConfig) -> list[str]:
    """Names of the observation vector's entries, in order, for this configuration."""
    names = [n for key, names in OBSERVATION_TERMS if getattr(cfg, key) for n in names]
    if not names:
        raise ValueError("env.observation: every term is switched off; enable at least one")
    if cfg.encoder.velocity == "estimated":
        names = [ESTIMATED_VELOCITY_NAME if n == "theta_dot_rad_s" else n for n in names]
    return names + [f"{n}@t-{j}" for j in range(1, cfg.history_length) for n in names]


def observation_params(
    cfg: ObservationConfig, control_dt_s: float, reference_deg: np.ndarray | None = None,
    action: ActionConfig | None = None,
) -> ObservationParams:
    """The builder's record; `reference_deg` (over PCT_GRID) is needed when a term or the
    action's earned authority reads the reference (`reads_reference`); the sensed phase is
    tracked when a term or the action's mapping (`ActionConfig.reads_schedule`) needs it."""
    names = observation_names(cfg)
    low, high = np.array([OBSERVATION_BOUNDS[n.split("@")[0]] for n in names], dtype=np.float32).T
    if reads_reference(cfg, action) and reference_deg is None:
        raise ValueError("env.observation.reference, last_stride: the builder needs the gait's reference")
    reads_schedule = action is not None and action.reads_schedule
    enc = cfg.encoder
    return ObservationParams(
        flags=np.array([getattr(cfg, key) for key, _ in OBSERVATION_TERMS], dtype=np.bool_),
        low=low.copy(),
        high=high.copy(),
        n_terms=len(names) // cfg.history_length,
        history_length=int(cfg.history_length),
        control_dt_s=float(control_dt_s),
        reference_deg=np.zeros(101) if reference_deg is None else np.asarray(reference_deg, dtype=float),
        encoder_resolution_rad=math.radians(enc.resolution_deg),
        velocity_estimated=enc.velocity == "estimated",
        velocity_alpha=velocity_alpha(control_dt_s, enc.velocity_time_constant_s),
        track_phase=bool(cfg.gait_phase or reads_reference(cfg, action) or reads_schedule),
        track_stride_error=bool(cfg.last_stride or (action is not None and action.authority is not None)),
    )


def reads_reference(cfg: ObservationConfig, action: ActionConfig | None = None) -> bool:
    """Whether a term compares the angle with the reference (`reference`, `last_stride`), or
    the action's earned authority does."""
    return bool(cfg.reference or cfg.last_stride or (action is not None and action.authority is not None))


def observation_reference_deg(
    cfg: ObservationConfig, dynamics: DynamicsConfig, gait: GaitModel | None = None,
    action: ActionConfig | None = None,
) -> np.ndarray | None:
    """The configured gait's mean reference angle over PCT_GRID (what the prototype knows),
    when a term or the action reads it (else None); `gait`: that gait's model, when one is
    built already."""
    if not reads_reference(cfg, action):
        return None
    from envs.gait import GaitModel

    gait = gait or GaitModel(dynamics.gait)
    stride = gait.sample_stride(np.random.default_rng(0), variability=0.0)
    return np.asarray(stride.theta_ref_deg, dtype=float)


def observation_state_width(phase: PhaseEstimateConfig) -> int:
    """Length of one ankle's observation state row."""
    return O_PHASE + phase_state_width(phase)


@njit(cache=True)
def reset_observation_state(row: np.ndarray, time_since_strike_s: float) -> None:
    """A new episode for one ankle: minimum damping last commanded, no heel strike seen, the
    history and the velocity estimate to be started by the next build."""
    row[:O_PHASE] = 0.0
    row[O_LAST_ACTION] = -1.0  # the environment starts at minimum damping
    row[O_TIME_SINCE_STRIKE] = time_since_strike_s
    row[O_FRESH] = 1.0
    row[O_PHASE_PCT] = np.nan
    phase_reset(row[O_PHASE:])


@njit(cache=True)
def update_stride_summary(
    row: np.ndarray, struck: bool, had_struck: bool, total_N: float, phase_pct: float,
    error_rad: float,
) -> None:
    """At a sensed heel strike that closes a whole stride, its running figures become the last
    stride's (a strike that opens the first stride only starts them); then this step counts
    toward the stride under way. A stride with no step in 10-55 % keeps the error figures
    of the one before (0 is not a measurement)."""
    if struck:
        n = row[O_STRIDE_ERR_N]
        if had_struck:
            row[O_LAST_PEAK_N] = row[O_STRIDE_PEAK_N]
            if n > 0.0:
                row[O_LAST_ERR_MEAN] = row[O_STRIDE_ERR_SUM] / n
                row[O_LAST_ERR_RMS] = math.sqrt(row[O_STRIDE_ERR_SQ] / n)
        row[O_STRIDE_PEAK_N] = 0.0
        row[O_STRIDE_ERR_SUM] = 0.0
        row[O_STRIDE_ERR_SQ] = 0.0
        row[O_STRIDE_ERR_N] = 0.0
    row[O_STRIDE_PEAK_N] = max(row[O_STRIDE_PEAK_N], total_N)
    if EARLY_MID_STANCE_PCT[0] <= phase_pct <= EARLY_MID_STANCE_PCT[1]:  # False for NaN
        row[O_STRIDE_ERR_SUM] += error_rad
        row[O_STRIDE_ERR_SQ] += error_rad * error_rad
        row[O_STRIDE_ERR_N] += 1.0


@njit(cache=True)
def observe_into(
    out: np.ndarray, row: np.ndarray, time_s: float, rear_N: float, fore_N: float, theta_rad: float,
    omega_rad_s: float, p: ObservationParams, ph: PhaseParams,
) -> None:
    """Update one ankle's detectors (heel-strike clock, phase, encoder velocity) and write its
    observation row (shifting the history). One compiled pass over the terms in their order:
    it runs every control step of every ankle, so it is not split into calls."""
    loaded = foot_loaded(rear_N, fore_N, ph.heel_strike_N)  # the one detector, at the phase's threshold
    if loaded and row[O_LOADED] == 0.0:
        row[O_TIME_SINCE_STRIKE] = 0.0
    row[O_LOADED] = 1.0 if loaded else 0.0
    phase_pct, stride_s = np.nan, ph.initial_stride_time_s
    strikes_before = row[O_PHASE + PH_STRIKES]
    if p.track_phase:
        phase_pct, stride_s = phase_update(row[O_PHASE:], time_s, rear_N, fore_N, ph)
        row[O_PHASE_PCT] = phase_pct
        row[O_STRIDE_S] = stride_s
    fresh = row[O_FRESH] != 0.0
    theta = quantise_angle(theta_rad, p.encoder_resolution_rad)
    known = math.isfinite(phase_pct)
    theta_ref = 0.0
    if p.flags[6] or p.track_stride_error:
        theta_ref = math.radians(interp_pct(p.reference_deg, phase_pct if known else 0.0))
    if p.track_stride_error:
        update_stride_summary(row, row[O_PHASE + PH_STRIKES] > strikes_before, strikes_before > 0.0,
                              rear_N + fore_N, phase_pct, theta - theta_ref)
    omega = omega_rad_s
    if p.velocity_estimated:
        omega = 0.0 if fresh else velocity_update(
            row[O_THETA_PREV], row[O_VELOCITY], theta, p.control_dt_s, p.velocity_alpha
        )
        row[O_VELOCITY] = omega
    row[O_THETA_PREV] = theta
    d = p.n_terms
    if not fresh:
        for j in range(d * p.history_length - 1, d - 1, -1):
            out[j] = out[j - d]
    flags = p.flags
    k = 0
    if flags[0]:
        out[0] = rear_N * 1e-3
        out[1] = fore_N * 1e-3
        k = 2
    if flags[1]:
        out[k] = theta
        k += 1
    if flags[2]:
        out[k] = omega
        k += 1
    if flags[3]:
        out[k] = row[O_LAST_ACTION]
        k += 1
    if flags[4]:
        out[k] = row[O_TIME_SINCE_STRIKE]
        k += 1
    if flags[5]:
        out[k] = phase_pct * 0.01 if known else 0.0
        out[k + 1] = stride_s
        k += 2
    if flags[6]:
        out[k] = theta_ref
        out[k + 1] = theta - theta_ref
        k += 2
    if flags[7]:
        out[k] = row[O_LAST_PEAK_N] * 1e-3
        out[k + 1] = row[O_LAST_ERR_MEAN]
        out[k + 2] = row[O_LAST_ERR_RMS]
        k += 3
    for j in range(k):
        out[j] = min(max(out[j], p.low[j]), p.high[j])
    if fresh:
        for j in range(k, d * p.history_length):
            out[j] = out[j % d]
        row[O_FRESH] = 0.0


@njit(cache=True)
def _build_rows(
    time_s: np.ndarray, rear_N: np.ndarray, fore_N: np.ndarray, theta_rad: np.ndarray,
    omega_rad_s: np.ndarray, last_action: np.ndarray, bound: BoundRecords,
) -> None:
    """One step's observations of every ankle; `bound`: out, state, ObservationParams,
    PhaseParams."""
    out, state, p, ph = bound.records
    for i in range(state.shape[0]):
        state[i, O_TIME_SINCE_STRIKE] += p.control_dt_s
        state[i, O_LAST_ACTION] = last_action[i]
        observe_into(out[i], state[i], time_s[i], rear_N[i], fore_N[i], theta_rad[i], omega_rad_s[i], p, ph)


class ObservationBuilder:
    """Observations of n ankles from measured quantities, step by step, exactly as the
    environment builds them (for policy controllers in simulation and on the prototype).
    `reset(n)` starts every ankle's episode: heel-strike clock, phase, velocity, history."""

    def __init__(
        self, cfg: ObservationConfig, dynamics: DynamicsConfig, phase: PhaseEstimateConfig | None = None,
        action: ActionConfig | None = None,
    ) -> None:
        self.cfg = cfg
        self.names = observation_names(cfg)
        self.phase_cfg = phase or PhaseEstimateConfig()
        self.control_dt_s = dynamics.integrator.control_dt_s
        reference = observation_reference_deg(cfg, dynamics, action=action)
        self.params = observation_params(cfg, self.control_dt_s, reference, action)
        self.phase = phase_params(self.phase_cfg)
        self._kernel = BoundKernel(_build_rows)
        self.reset(1)

    def reset(self, n_envs: int) -> None:
        """New episodes for n ankles."""
        self.state = np.zeros((n_envs, observation_state_width(self.phase_cfg)))
        for row in self.state:
            reset_observation_state(row, -self.control_dt_s)  # 0 at the first build
        self.out = np.zeros((n_envs, len(self.names)), dtype=np.float32)
        self._kernel.bind(self.out, self.state, self.params, self.phase)

    def reset_ankles(self, ids: np.ndarray) -> None:
        """New episodes for some ankles only (the others keep their phase and history)."""
        for i in np.atleast_1d(ids):
            reset_observation_state(self.state[i], -self.control_dt_s)

    @property
    def phase_pct(self) -> np.ndarray:
        """The sensed gait phase (%) of each ankle at the last build (NaN before a strike)."""
        return self.state[:, O_PHASE_PCT].copy()

    def build(
        self, time_s: np.ndarray, rear_N: np.ndarray, fore_N: np.ndarray, theta_rad: np.ndarray,
        omega_rad_s: np.ndarray, last_action: np.ndarray,
    ) -> np.ndarray:
        """One control step's observations (n, d); `last_action` in [-1, 1]; `omega_rad_s` is
        ignored when the velocity is estimated from the angle."""

        def f64(x: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(x, dtype=np.float64).reshape(-1)

        self._kernel(
            f64(time_s), f64(rear_N), f64(fore_N), f64(theta_rad), f64(omega_rad_s), f64(last_action)
        )
        return self.out.copy()
