"""Damper controllers behind one interface: reset, then act on readings, return servo angles.

Every controller works on a batch of n ankles at once (n = 1 on the prototype) and returns the
servo command in degrees, one per ankle. What a controller may read is `ControllerInput`:
quantities the prototype can measure, plus `gait_pct`, the simulator's true gait clock, which is
NaN on hardware (only the paper's feedforward set-up reads it).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from agents.config import FeedforwardConfig
from envs.damper import Damper


@dataclass
class ControllerInput:
    """What the controller sees at one control step, one entry per ankle."""

    time_s: np.ndarray
    gait_pct: np.ndarray
    force_rear_N: np.ndarray
    force_fore_N: np.ndarray
    theta_deg: np.ndarray
    theta_dot_deg_s: np.ndarray
    last_command_deg: np.ndarray


class Controller(ABC):
    """Base class: `act` maps readings of n ankles to n servo commands in degrees."""

    name: str = "controller"

    def reset(self, n_envs: int) -> None:  # noqa: B027 - stateless controllers need nothing
        """Forget any state; called before each run with the number of ankles."""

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

    Phase source here is the simulator's true gait clock (the paper's set-up).
    """

    name = "feedforward"

    def __init__(self, damper: Damper, schedule: FeedforwardConfig) -> None:
        self.pct = np.array([p.gait_pct for p in schedule.points])
        self.servo_deg = damper.servo_deg_for_damper([p.damper_deg for p in schedule.points])

    def servo_for_phase(self, gait_pct: np.ndarray) -> np.ndarray:
        """Servo angle the schedule asks for at each gait % (before the first point, the last
        point's setting still holds: the schedule wraps around the cycle)."""
        k = np.searchsorted(self.pct, gait_pct, side="right") - 1
        return self.servo_deg[k]  # k = -1 picks the last point

    def act(self, reading: ControllerInput) -> np.ndarray:
        return self.servo_for_phase(reading.gait_pct)


CONTROLLER_NAMES = ("feedforward", "fixed:DEG")


def make_controller(spec: str, damper: Damper, feedforward: FeedforwardConfig) -> Controller:
    """A controller from its command-line name; unknown names list the valid ones."""
    name, _, arg = spec.partition(":")
    if name == "feedforward" and not arg:
        return FeedforwardController(damper, feedforward)
    if name == "fixed":
        try:
            angle = float(arg)
        except ValueError:
            raise ValueError(f"controller {spec!r}: fixed needs an angle, e.g. fixed:135") from None
        return FixedController(damper, angle)
    raise ValueError(f"unknown controller {spec!r}; valid: {', '.join(CONTROLLER_NAMES)}")
