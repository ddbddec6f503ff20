"""Typed configuration of the hardware (`configs/hardware.yaml`) and its loader.

Every float is finite (the foundation's StrictModel refuses inf and NaN, so neither the
watchdog nor the rate limit can be switched off by `.inf`) and every range ordered.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from configs.schema import Range, StrictModel
from envs.env_config import ServoGeometry

DEFAULT_HARDWARE_YAML = "configs/hardware.yaml"  # found as configs.find_config says


class SensorStreamConfig(StrictModel):
    """The sensing board's stream: AnySkin's unframed binary format or the project's framed one."""

    protocol: Literal["anyskin", "framed"] = "framed"
    chips_per_module: int = Field(5, ge=1, le=16)
    modules: int = Field(2, ge=1, le=2)
    # Position of each chip of the board's stream in the pipeline's order (rear m1..m5, fore m1..m5).
    chip_order: list[int] | None = None
    max_field_uT: float = Field(50_000.0, gt=0.0)  # MLX90393's largest field
    temperature_range_degC: Range = (-40.0, 125.0)  # the chip's operating range
    baud: int = Field(115_200, gt=0)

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
    safe_damper_deg: float = Field(135.0, ge=0.0)
    watchdog_s: float = Field(0.05, gt=0.0)  # no valid sensor frame for this long: safe setting
    healthy_frames_to_recover: int = Field(5, ge=1)  # valid frames in a row before control resumes
    max_rate_deg_per_s: float = Field(400.0, gt=0.0)  # servo-side rate limit of commands


class ServoHardwareConfig(ServoGeometry):
    """The prototype's servo and gear as built. The safety guard clamps to this travel, and
    the deployer refuses a project configuration (a bundle's own included) that assumes
    another servo: the limits that protect the hardware must not come from a file a policy
    brings."""


class LinkConfig(StrictModel):
    """Serial link timing: nothing on a link may hold the control loop."""

    read_timeout_s: float = Field(0.001, ge=0.0)
    write_timeout_s: float = Field(0.01, gt=0.0)
    reconnect_interval_s: float = Field(0.5, gt=0.0)
    connect_timeout_s: float = Field(10.0, ge=0.0)  # a port not there by then: the deploy stops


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
    log_flush_every: int = Field(10, ge=1)  # cycles between log flushes
    ankle_angle_in_frames: bool = True  # the framed sensor frame carries the ankle encoder


def load_hardware(
    path: Path | str | None = DEFAULT_HARDWARE_YAML, overrides: list[str] | None = None
) -> HardwareConfig:
    """The hardware configuration (`--hardware-config`, `--hw-set` overrides)."""
    from agents.project_config import load_config

    return load_config(
        path, overrides, model=HardwareConfig, option="--hardware-config", override_option="--hw-set"
    )
