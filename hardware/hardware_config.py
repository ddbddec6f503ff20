"""Typed configuration of the hardware (`configs/hardware.yaml`) and its loader.

Every float is finite (the foundation's StrictModel refuses inf and NaN, so neither the
watchdog nor the rate limit can be switched off by `.inf`) and every range ordered. Every
safety field also has a physically sensible range, so that a unit slip is refused, not obeyed:
`watchdog_s=50` (50 ms meant) would hold the last command through a 50 s stall, and a rate
limit above the servo's own slew, or a write timeout longer than the watchdog, limits nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from configs.schema import Range, StrictModel
from envs.env_config import ServoGeometry

DEFAULT_HARDWARE_YAML = "configs/hardware.yaml"  # found as configs.find_config says
MLX90393_FULL_SCALE_UT = 50_000.0
CHIP_TEMPERATURE_DEGC = (-40.0, 125.0)
MAX_WATCHDOG_S = 0.5  # half a stride: the foot has landed and left again by then


class SensorStreamConfig(StrictModel):
    """The sensing board's stream: AnySkin's unframed binary format or the project's framed one."""

    protocol: Literal["anyskin", "framed"] = "framed"
    chips_per_module: int = Field(5, ge=1, le=16)
    modules: int = Field(2, ge=1, le=2)
    # Position of each chip of the board's stream in the pipeline's order (rear m1..m5, fore m1..m5).
    chip_order: list[int] | None = None
    # MLX90393's largest field: a limit above it would pass values no chip can read
    max_field_uT: float = Field(MLX90393_FULL_SCALE_UT, gt=0.0, le=MLX90393_FULL_SCALE_UT)
    temperature_range_degC: Range = CHIP_TEMPERATURE_DEGC  # within the chip's operating range
    # the streamer's UART, up to USB full speed: a 177-byte 10-chip packet takes 3.5 ms at 500000
    baud: int = Field(500_000, ge=300, le=12_000_000)
    # AnySkin frames carry no checksum: each channel may change between frames by at most what
    # the foot can do (hardware/anyskin.py), here the fastest plantar loading, N/s per module
    # (a walking heel strike reaches ~27 kN/s in the gait data) at the board's frame rate
    max_loading_rate_N_per_s: float = Field(30_000.0, gt=0.0, le=1_000_000.0)
    frame_rate_hz: float = Field(100.0, gt=0.0, le=5000.0)

    @model_validator(mode="after")
    def _temperature_within_the_chip(self) -> SensorStreamConfig:
        low, high = self.temperature_range_degC
        if low < CHIP_TEMPERATURE_DEGC[0] or high > CHIP_TEMPERATURE_DEGC[1]:
            raise ValueError(
                f"sensor.temperature_range_degC={[low, high]}: allowed within {list(CHIP_TEMPERATURE_DEGC)} "
                "degC (the MLX90393's operating range; a reading outside it is corrupt)"
            )
        return self

    @property
    def chips(self) -> int:
        return self.chips_per_module * self.modules

    @model_validator(mode="after")
    def _order_is_a_permutation(self) -> SensorStreamConfig:
        if self.chip_order is not None and sorted(self.chip_order) != list(range(self.chips)):
            raise ValueError(f"sensor.chip_order={self.chip_order}: must order chips 0..{self.chips - 1}")
        return self


class SafetyConfig(StrictModel):
    """What stands between any controller and the servo."""

    # valve degrees (0..damper.adjustment_max_deg, checked when the deployer is built): mid
    # damping, the ankle neither collapses nor locks
    safe_damper_deg: float = Field(135.0, ge=0.0, le=360.0)
    # no valid sensor frame for this long: safe setting
    watchdog_s: float = Field(0.05, gt=0.0, le=MAX_WATCHDOG_S)
    # valid frames in a row before control resumes (at 100 Hz: 10 ms to 1 s)
    healthy_frames_to_recover: int = Field(5, ge=1, le=100)
    # servo-side rate limit of commands, servo deg/s; at most servo.slew_deg_per_s (checked
    # by HardwareConfig)
    max_rate_deg_per_s: float = Field(400.0, gt=0.0, le=10_000.0)
    # a framed frame's board time may lag (or lead) the host's clock, along the fastest path
    # seen, by at most this (hardware/board_clock.py): older data is stale, never control
    frame_window_s: float = Field(0.05, gt=0.0, le=0.5)


class ServoHardwareConfig(ServoGeometry):
    """The prototype's servo and gear as built. The safety guard clamps to this travel, and
    the deployer refuses a project configuration (a bundle's own included) that assumes
    another servo: the limits that protect the hardware must not come from a file a policy
    brings."""

    # the servo's own no-load speed (servo deg/s): the rate limit may not exceed it
    slew_deg_per_s: float = Field(400.0, gt=0.0, le=10_000.0)
    baud: int = Field(115_200, ge=300, le=12_000_000)  # the servo board's UART (its firmware's Serial.begin)


class LinkConfig(StrictModel):
    """Serial link timing: nothing on a link may hold the control loop."""

    # a blocked read or write holds the loop: each at most the watchdog (HardwareConfig checks)
    read_timeout_s: float = Field(0.001, ge=0.0, le=MAX_WATCHDOG_S)
    write_timeout_s: float = Field(0.01, gt=0.0, le=MAX_WATCHDOG_S)
    reconnect_interval_s: float = Field(0.5, gt=0.0, le=60.0)
    connect_timeout_s: float = Field(10.0, ge=0.0, le=600.0)  # a port not there by then: the deploy stops
    # the servo board's WELCOME to the start-up HELLO (an Uno resets when its port opens: its
    # bootloader waits ~1-2 s), and commands unacknowledged this long ask for a new session
    handshake_timeout_s: float = Field(4.0, gt=0.0, le=60.0)
    ack_timeout_s: float = Field(0.25, gt=0.0, le=5.0)


class ViewConfig(StrictModel):
    """The live browser view (`--view web`): where it listens and what it keeps."""

    host: Literal["127.0.0.1", "localhost", "::1"] = "127.0.0.1"  # never reachable from outside
    port: int = Field(8765, ge=0, le=65535)  # 0: any free port (printed)
    update_hz: float = Field(20.0, gt=0.0, le=100.0)  # pushes to the page per second
    history_s: float = Field(10.0, gt=0.0, le=600.0)  # seconds of force history in the plot


class HardwareConfig(StrictModel):
    """Everything about the prototype's boards, links, loop and safety (configs/hardware.yaml)."""

    sensor: SensorStreamConfig = SensorStreamConfig()
    servo: ServoHardwareConfig = ServoHardwareConfig()
    safety: SafetyConfig = SafetyConfig()
    link: LinkConfig = LinkConfig()
    view: ViewConfig = ViewConfig()
    loop_rate_hz: float = Field(100.0, gt=0.0, le=2000.0)
    # SCHED_FIFO priority of the deploy and emulate processes (0: the normal scheduler); on a
    # busy host it keeps other jobs from delaying a cycle; needs the right to raise priority
    realtime_priority: int = Field(0, ge=0, le=99)
    # while deploying, hold the kernel's PM QoS request (/dev/cpu_dma_latency) that no CPU sleeps
    # in an idle state slower than this to wake (None: no request); 0 keeps idle CPUs polling, so
    # a frame's wake-up skips the halt and, in a VM, the host's wake-up; idle CPUs then burn power
    cpu_wakeup_latency_us: int | None = Field(None, ge=0, le=2_000_000_000)
    log_flush_every: int = Field(10, ge=1, le=1000)  # cycles between log flushes
    ankle_angle_in_frames: bool = True  # the framed sensor frame carries the ankle encoder

    @model_validator(mode="after")
    def _limits_that_limit(self) -> HardwareConfig:
        """The bounds that depend on another section: a rate limit above the servo's own slew
        limits nothing, and a link timeout past the watchdog delays the safe setting past it."""
        rate, slew = self.safety.max_rate_deg_per_s, self.servo.slew_deg_per_s
        if rate > slew:
            raise ValueError(
                f"safety.max_rate_deg_per_s={rate:g}: allowed 0 < max_rate_deg_per_s <= {slew:g} "
                "(servo.slew_deg_per_s, the servo's own speed)"
            )
        watchdog = self.safety.watchdog_s
        for name in ("read_timeout_s", "write_timeout_s"):
            value = getattr(self.link, name)
            if value > watchdog:
                raise ValueError(
                    f"link.{name}={value:g}: allowed at most safety.watchdog_s={watchdog:g} s "
                    "(a blocked link would hold the loop past the watchdog)"
                )
        return self


def load_hardware(
    path: Path | str | None = DEFAULT_HARDWARE_YAML, overrides: list[str] | None = None
) -> HardwareConfig:
    """The hardware configuration (`--hardware-config`, `--hw-set` overrides)."""
    from agents.project_config import load_config

    return load_config(
        path, overrides, model=HardwareConfig, option="--hardware-config", override_option="--hw-set"
    )
