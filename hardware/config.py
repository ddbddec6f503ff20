"""Typed configuration of the hardware (`configs/hardware.yaml`)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from envs.config import StrictModel


class SensorStreamConfig(StrictModel):
    """The sensing board's stream: AnySkin's unframed binary format or the project's framed one."""

    protocol: Literal["anyskin", "framed"] = "framed"
    chips_per_module: int = Field(5, ge=1, le=16)
    modules: int = Field(2, ge=1, le=2)
    # Position of each chip of the board's stream in the pipeline's order (rear m1..m5, fore m1..m5).
    chip_order: list[int] | None = None
    max_field_uT: float = Field(50_000.0, gt=0.0)  # MLX90393's largest field
    temperature_range_degC: tuple[float, float] = (-40.0, 125.0)  # the chip's operating range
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

    safe_damper_deg: float = Field(135.0, ge=0.0, le=270.0)  # mid damping: neither free nor locked
    watchdog_s: float = Field(0.05, gt=0.0)  # no valid sensor frame for this long: safe setting
    healthy_frames_to_recover: int = Field(5, ge=1)  # valid frames in a row before control resumes
    max_rate_deg_per_s: float = Field(400.0, gt=0.0)  # servo-side rate limit of commands


class LinkConfig(StrictModel):
    read_timeout_s: float = Field(0.001, ge=0.0)
    write_timeout_s: float = Field(0.01, gt=0.0)
    reconnect_interval_s: float = Field(0.5, gt=0.0)


class HardwareConfig(StrictModel):
    sensor: SensorStreamConfig = SensorStreamConfig()
    safety: SafetyConfig = SafetyConfig()
    link: LinkConfig = LinkConfig()
    loop_rate_hz: float = Field(100.0, gt=0.0, le=2000.0)
    log_flush_every: int = Field(10, ge=1)  # cycles between log flushes
    ankle_angle_in_frames: bool = True  # the framed sensor frame carries the ankle encoder
