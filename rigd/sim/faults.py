"""Faults the simulated rig can inject (also reachable as ``rigd sim`` flags)."""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field


class FaultPlan(BaseModel):
    """Times are seconds since the simulated MCU booted; None = never."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    start_deg: float = Field(0.0, ge=-30.0, le=30.0, description="beam let go from here at boot")
    shake_at_s: float | None = Field(None, ge=0.0, description="a hand shakes the stand")
    shake_deg: float = Field(3.0, gt=0.0, le=30.0, description="about two horizontal axes")
    tip_at_s: float | None = Field(None, ge=0.0, description="the stand starts to tip over")
    tip_rate_deg_s: float = Field(300.0, gt=0.0, le=10_000.0, description="slow lean ≈ 5")
    tip_max_deg: float = Field(80.0, gt=0.0, le=90.0)
    mount_tilt_deg: float = Field(0.0, ge=-90.0, le=90.0, description="axis tilt at start")
    freeze_at_s: float | None = Field(None, ge=0.0, description="sensor freezes")
    stick_at_s: float | None = Field(
        None, ge=0.0, description="the sensor's readings stick, the MCU clock runs on"
    )
    stop_at_s: float | None = Field(None, ge=0.0, description="orientation frames stop")
    close_at_s: float | None = Field(None, ge=0.0, description="the device is unplugged")
    blocked: bool = Field(False, description="the beam cannot move")
    push_at_s: float | None = Field(None, ge=0.0, description="a hand pushes the beam up")
    push_deg_s: float = Field(90.0, gt=0.0, le=10_000.0, description="how fast it pushes")
    push_for_s: float | None = Field(None, gt=0.0, description="then lets go; None: to the stop")
    sensor_fault_at_s: float | None = Field(None, ge=0.0, description="STATUS sensor-fault bit")
    invalid_at_s: float | None = Field(None, ge=0.0, description="burst of non-rotations")
    invalid_frames: int = Field(20, ge=1, le=1_000_000)
    corrupt_rate: float = Field(0.0, ge=0.0, le=1.0, description="per byte")
    drop_rate: float = Field(0.0, ge=0.0, le=1.0, description="per frame")
    # Broken firmware, for `rigd device-check` to catch (it breaks the device rules)
    no_watchdog: bool = Field(False, description="the device never cuts the motor by itself")
    arm_any_throttle: bool = Field(False, description="ARM is honoured at any throttle")
    rate_scale: float = Field(
        1.0, ge=-10.0, le=10.0, description="the rate it sends, times this (−1: the wrong sign)"
    )

    def tip_rad(self, t_s: float) -> float:
        if self.tip_at_s is None or t_s < self.tip_at_s:
            return 0.0
        return math.radians(min(self.tip_max_deg, (t_s - self.tip_at_s) * self.tip_rate_deg_s))

    def shake(self, t_s: float) -> tuple[float, float]:
        """The stand's turn about the axis across the bearing and about the bearing
        (rad): two incommensurate wobbles, as a hand or a carried stand makes."""
        if self.shake_at_s is None or t_s < self.shake_at_s:
            return 0.0, 0.0
        a, tau = math.radians(self.shake_deg), t_s - self.shake_at_s
        return a * math.sin(2 * math.pi * 0.9 * tau), a * math.sin(2 * math.pi * 1.7 * tau + 1.0)

    def pushing(self, t_s: float) -> bool:
        at, length = self.push_at_s, self.push_for_s
        return at is not None and t_s >= at and (length is None or t_s < at + length)

    @staticmethod
    def active(at_s: float | None, t_s: float) -> bool:
        return at_s is not None and t_s >= at_s
