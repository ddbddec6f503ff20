"""The safety layer between any controller and the servo, whatever the controller says:
a NaN guard, a clamp to the servo's travel, a rate limit, and a watchdog that drives the
damper to the safe setting when no valid sensor frame has arrived for `watchdog_s` or
anything raised, holding it until `healthy_frames_to_recover` valid frames came in a row."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hardware.config import SafetyConfig


@dataclass
class SafetyCounters:
    nan_commands: int = 0
    clamped: int = 0
    rate_limited: int = 0
    watchdog_trips: int = 0
    exceptions: int = 0
    cycles_in_safe: int = 0
    events: list[str] = field(default_factory=list)  # this cycle's events, for the log


class SafetyGuard:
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
        self.safe_servo_deg = min(max(safe_servo_deg, self.lo), self.hi)
        self.max_step_deg = cfg.max_rate_deg_per_s * loop_period_s
        self.last_sent_deg = self.safe_servo_deg
        self.last_valid_frame_s = -math.inf
        self.healthy_run = 0
        self.in_safe = True  # start safe until the stream proves healthy
        self.counters = SafetyCounters()

    def frame_arrived(self, now_s: float) -> None:
        self.last_valid_frame_s = now_s
        self.healthy_run += 1

    def fault(self, reason: str) -> None:
        """Anything raised: safe setting now, recovery needs a healthy run again."""
        self.counters.exceptions += 1
        self.counters.events.append(f"fault: {reason}")
        self._enter_safe()

    def _enter_safe(self) -> None:
        if not self.in_safe:
            self.counters.watchdog_trips += 1
        self.in_safe = True
        self.healthy_run = 0

    def sensing_ok(self, now_s: float) -> bool:
        """The watchdog: True while frames keep coming and the recovery run is complete."""
        if now_s - self.last_valid_frame_s > self.cfg.watchdog_s:
            if not self.in_safe:
                self.counters.events.append("watchdog: sensor stream stalled")
            self._enter_safe()
            return False
        if self.in_safe and self.healthy_run >= self.cfg.healthy_frames_to_recover:
            self.in_safe = False
            self.counters.events.append("recovered: sensor stream healthy")
        return not self.in_safe

    def command(self, requested_deg: float | None, now_s: float) -> float:
        """The servo angle to send this cycle (requested None: no controller output, which
        means the safe setting)."""
        target = requested_deg
        going_safe = True  # the safe setting is sent at once; the servo's own slew moves it
        if not self.sensing_ok(now_s) or target is None:
            target = self.safe_servo_deg
        elif not math.isfinite(target):
            self.counters.nan_commands += 1
            self.counters.events.append(f"nan guard: {target}")
            target = self.safe_servo_deg
        else:
            going_safe = False
        if target < self.lo or target > self.hi:
            self.counters.clamped += 1
            self.counters.events.append(f"clamped {target:.1f}")
            target = min(max(target, self.lo), self.hi)
        step = target - self.last_sent_deg
        if not going_safe and abs(step) > self.max_step_deg:
            self.counters.rate_limited += 1
            target = self.last_sent_deg + math.copysign(self.max_step_deg, step)
        if self.in_safe:
            self.counters.cycles_in_safe += 1
        self.last_sent_deg = target
        return target

    def take_events(self) -> list[str]:
        events, self.counters.events = self.counters.events, []
        return events
