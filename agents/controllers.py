"""Damper controllers behind one interface: reset, then act on readings, return servo angles.

Every controller works on a batch of n ankles at once (n = 1 on the prototype) and returns the
servo command in degrees, one per ankle. What a controller may read is `ControllerInput`:
quantities the prototype can measure (sensed forces, ankle angle and velocity, its last
command, the time), plus `gait_pct`, the simulator's true gait clock, which is NaN on hardware
and read only by the paper's feedforward set-up. Controllers that plan with knowledge of the
future (the oracle) get the simulator in `plan` before the run.

What callers may ask of any controller is declared here (`observation_names`,
`last_observation`, `report`), so the deployer and `ankle compare` never reach into one.
Names on the command line and `make_controller` live in `agents/registry.py`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from agents.project_config import FeedforwardConfig, PhaseEstimateConfig, RuleBasedConfig
from envs.damper import Damper
from envs.phase import PhaseEstimator
from envs.schedule import schedule_servo_rows
from sensing.sensing_config import StanceConfig
from sensing.stance import Stance, StanceTracker

if TYPE_CHECKING:
    from envs.simulator import AnkleBatch


@dataclass
class PlanReport:
    """A planning controller's diagnostics, per ankle and stride: the best cost it found (RMSE
    10-55 %, deg) and how far its optimiser's restarts disagree (best minus worst, deg)."""

    best_rmse_deg: list[list[float]] = field(default_factory=list)
    restart_spread_deg: list[list[float]] = field(default_factory=list)


@dataclass
class ControllerInput:
    """What the controller sees at one control step, one entry per ankle."""

    time_s: np.ndarray
    gait_pct: np.ndarray  # the simulator's gait clock; NaN on hardware
    force_rear_N: np.ndarray  # sensed
    force_fore_N: np.ndarray  # sensed
    theta_deg: np.ndarray
    theta_dot_deg_s: np.ndarray
    last_command_deg: np.ndarray


class Controller(ABC):
    """Base class: `act` maps readings of n ankles to n servo commands in degrees.

    Controllers that build an observation vector (policies) override `observation_names` and
    `last_observation`; planners (the oracle) fill `report`. The defaults say "none".
    """

    name: str = "controller"
    report: PlanReport | None = None

    @property
    def observation_names(self) -> list[str]:
        """Names of the observation entries the controller builds (empty: it builds none)."""
        return []

    @property
    def last_observation(self) -> np.ndarray | None:
        """The observations (n, d) behind the last `act`, for logs (None: it builds none)."""
        return None

    def reset(self, n_envs: int) -> None:  # noqa: B027 - stateless controllers need nothing
        """Forget any state; called before each run with the number of ankles."""

    def plan(self, batch: AnkleBatch, n_strides: int) -> None:  # noqa: B027 - most do not plan
        """Look at the freshly reset simulator before the run (only the oracle does)."""

    @abstractmethod
    def act(self, reading: ControllerInput) -> np.ndarray: ...


class FixedController(Controller):
    """Constant damper adjustment angle (deg of valve, 0..270)."""

    def __init__(self, damper: Damper, damper_deg: float) -> None:
        if not 0.0 <= damper_deg <= damper.adjustment_max_deg:
            raise ValueError(
                f"fixed:{damper_deg:g}: the damper angle must lie in 0..{damper.adjustment_max_deg:g}"
            )
        self.name = f"fixed:{damper_deg:g}"
        self.servo_deg = float(damper.servo_deg_for_damper(damper_deg))

    def act(self, reading: ControllerInput) -> np.ndarray:
        return np.full(reading.time_s.shape, self.servo_deg)


class FeedforwardController(Controller):
    """The paper's schedule: each point sets the damper from its gait % until the next one.

    Phase source `clock`: the simulator's true gait clock (the paper's set-up); `sensed`: the
    phase estimated from the sensed forces (what the prototype can do).
    """

    def __init__(
        self, damper: Damper, schedule: FeedforwardConfig, phase_source: str = "clock",
        phase: PhaseEstimateConfig | None = None,
    ) -> None:
        self.pct = np.array([p.gait_pct for p in schedule.points], dtype=float)
        self.servo_deg = damper.servo_deg_for_damper([p.damper_deg for p in schedule.points])
        self.phase_source = phase_source
        self.name = "feedforward" if phase_source == "clock" else "feedforward:sensed"
        self.estimator = PhaseEstimator(phase or PhaseEstimateConfig()) if phase_source == "sensed" else None

    def servo_for_phase(self, gait_pct: np.ndarray) -> np.ndarray:
        """Servo angle the schedule asks for at each gait % (before the first point, the last
        point's setting still holds: the schedule wraps around the cycle; so does NaN)."""
        phase = np.ascontiguousarray(gait_pct, dtype=float).reshape(-1)
        return schedule_servo_rows(self.pct, self.servo_deg, phase)  # the env's residual base too

    def reset(self, n_envs: int) -> None:
        if self.estimator is not None:
            self.estimator.reset(n_envs)

    def act(self, reading: ControllerInput) -> np.ndarray:
        if self.estimator is None:
            return self.servo_for_phase(reading.gait_pct)
        phase = self.estimator.update(reading.time_s, reading.force_rear_N, reading.force_fore_N)
        return self.servo_for_phase(phase)


class RuleBasedController(Controller):
    """The stance classifier's label (debounced) mapped to a damper setting (map in config)."""

    name = "rule-based"

    def __init__(self, damper: Damper, rules: RuleBasedConfig, stance: StanceConfig) -> None:
        self.stance = stance
        self.servo_by_code = np.array([
            damper.servo_deg_for_damper(rules.damper_deg[s.label]) for s in Stance
        ], dtype=float)
        self.reset(1)

    def reset(self, n_envs: int) -> None:
        self.trackers = [StanceTracker(self.stance) for _ in range(n_envs)]

    def act(self, reading: ControllerInput) -> np.ndarray:
        codes = [
            t.update(float(r), float(f))
            for t, r, f in zip(self.trackers, reading.force_rear_N, reading.force_fore_N)
        ]
        return self.servo_by_code[np.asarray(codes, dtype=int)]
