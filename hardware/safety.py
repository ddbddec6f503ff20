"""The safety layer between any controller and the servo, whatever the controller says:
a NaN guard, a clamp to the servo's travel, a rate limit, and a watchdog that drives the
damper to the safe setting when no fresh sensor frame has arrived for `watchdog_s`, when the
sensing reports a fault (a stuck or saturated channel, an unreadable ankle angle), when the
controller asks for a non-finite angle, or when anything raised, holding it until
`healthy_frames_to_recover` fresh, fault-free frames came in a row.

Angles here are servo degrees (-60..60 on the prototype), not valve degrees (0..270).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from configs.schema import ConfigError
from envs.servo import servo_deg_for_valve, valve_deg_from_servo
from hardware.hardware_config import HardwareConfig, SafetyConfig

if TYPE_CHECKING:
    from agents.project_config import ProjectConfig


@dataclass
class SafetyCounters:
    """What the guard did, counted over the run; `events` holds this cycle's, for the log."""

    nan_commands: int = 0
    clamped: int = 0
    rate_limited: int = 0
    watchdog_trips: int = 0  # stalls of the sensor stream only (faults are counted apart)
    exceptions: int = 0
    sensing_faults: int = 0  # frames the sensing could not vouch for
    cycles_in_safe: int = 0
    events: list[str] = field(default_factory=list)


# Event names as they appear in the deploy log's `events` column (`ankle review` counts them).
EVENT_KINDS = ("nan guard", "clamped", "rate limited", "watchdog", "fault", "recovered", "sensing", "stop")


class SafetyGuard:
    """Turns a controller's request (or none) into the servo angle that may be sent now.

    Every command passes the NaN guard, the clamp to [servo_min_deg, servo_max_deg] and a rate
    limit of `max_rate_deg_per_s` over the time since the last command (at most one loop period
    of travel, as the loop may run faster than its period when frames come faster). Going to
    the safe setting is never rate limited: the servo's own slew moves it.
    """

    def __init__(
        self,
        cfg: SafetyConfig,
        servo_min_deg: float,
        servo_max_deg: float,
        safe_servo_deg: float,
        loop_period_s: float,
    ) -> None:
        self.cfg = cfg
        self.lo, self.hi = servo_min_deg, servo_max_deg
        if not self.lo <= safe_servo_deg <= self.hi:
            raise ValueError(
                f"safety: the safe setting is servo {safe_servo_deg:.1f} deg, outside the servo's "
                f"{self.lo:g}..{self.hi:g} deg"
            )
        self.safe_servo_deg = safe_servo_deg
        self.period_s = loop_period_s
        self.last_sent_deg = self.safe_servo_deg
        self.last_command_s = -math.inf
        self.last_fresh_frame_s = -math.inf
        self.healthy_run = 0
        self.in_safe = True  # start safe until the stream proves healthy
        self.counters = SafetyCounters()

    def frame_arrived(self, now_s: float) -> None:
        """A fresh sensor frame (valid and with a new sequence number) came in at now_s."""
        self.last_fresh_frame_s = now_s
        self.healthy_run += 1

    def sensing_fault(self, reason: str) -> None:
        """A fresh frame whose sensing cannot be trusted (a stuck or saturated channel, an
        ankle angle the controller needs and the frame lacks): the safe setting from this
        cycle on, and recovery needs a healthy run again. The frame feeds no watchdog."""
        self.counters.sensing_faults += 1
        self.counters.events.append(f"sensing: {reason}")
        self._enter_safe()

    def watchdog_expiry_s(self) -> float:
        """When the watchdog trips if no fresh frame comes first (the loop wakes by then)."""
        return self.last_fresh_frame_s + self.cfg.watchdog_s

    def stalled(self, now_s: float) -> bool:
        """No fresh frame for longer than the watchdog allows."""
        return now_s - self.last_fresh_frame_s > self.cfg.watchdog_s

    def fault(self, reason: str) -> float:
        """Anything raised: the safe setting now (returned, and recorded as sent), and recovery
        needs a healthy run again."""
        self.counters.exceptions += 1
        self.counters.events.append(f"fault: {reason}")
        self._enter_safe()
        self.counters.cycles_in_safe += 1
        self.last_sent_deg = self.safe_servo_deg
        return self.safe_servo_deg

    def _enter_safe(self) -> None:
        self.in_safe = True
        self.healthy_run = 0

    def sensing_ok(self, now_s: float) -> bool:
        """The watchdog: True while frames keep coming and the recovery run is complete."""
        if self.stalled(now_s):
            if not self.in_safe:
                self.counters.watchdog_trips += 1
                self.counters.events.append("watchdog: sensor stream stalled")
            self._enter_safe()
            return False
        if self.in_safe and self.healthy_run >= self.cfg.healthy_frames_to_recover:
            self.in_safe = False
            self.counters.events.append("recovered: sensor stream healthy")
        return not self.in_safe

    def command(self, requested_deg: float | None, now_s: float) -> float:
        """The servo angle to send this cycle (requested None: no controller output, which
        means the safe setting). A non-finite request is a broken controller: the safe
        setting, held until a healthy run (the deployer restarts the controller's state)."""
        target = requested_deg
        going_safe = True
        if target is not None and not math.isfinite(target):
            self.counters.nan_commands += 1
            self.counters.events.append(f"nan guard: {target}")
            self._enter_safe()
            target = None
        if not self.sensing_ok(now_s) or target is None:
            target = self.safe_servo_deg
        else:
            going_safe = False
        if target < self.lo or target > self.hi:
            self.counters.clamped += 1
            self.counters.events.append(f"clamped: {target:.1f}")
            target = min(max(target, self.lo), self.hi)
        max_step_deg = self.cfg.max_rate_deg_per_s * min(max(now_s - self.last_command_s, 0.0), self.period_s)
        step = target - self.last_sent_deg
        if not going_safe and abs(step) > max_step_deg:
            self.counters.rate_limited += 1
            limited = self.last_sent_deg + math.copysign(max_step_deg, step)
            self.counters.events.append(f"rate limited: {target:.1f} -> {limited:.1f}")
            target = limited
        if self.in_safe:
            self.counters.cycles_in_safe += 1
        self.last_sent_deg = target
        self.last_command_s = now_s
        return target

    def take_events(self) -> list[str]:
        events, self.counters.events = self.counters.events, []
        return events


def safe_servo_deg(cfg: ProjectConfig, hw: HardwareConfig) -> float:
    """The safe setting in servo degrees; refused (ConfigError) where the prototype's servo
    cannot reach it, rather than clipped."""
    servo, safe_valve_deg = hw.servo, hw.safety.safe_damper_deg
    reachable = float(valve_deg_from_servo(servo.max_deg, servo.min_deg, servo.gear_ratio))
    limit = min(cfg.damper.adjustment_max_deg, reachable)
    if not 0.0 <= safe_valve_deg <= limit:
        raise ConfigError(
            f"safety.safe_damper_deg={safe_valve_deg:g}: valve degrees, 0 to {limit:g} "
            f"(damper.adjustment_max_deg={cfg.damper.adjustment_max_deg:g}; the servo reaches {reachable:g})"
        )
    return float(servo_deg_for_valve(safe_valve_deg, servo.min_deg, servo.max_deg, servo.gear_ratio))
