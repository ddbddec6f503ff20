"""The deployer under faults a board or a policy can produce: a lost ankle angle, a stuck
channel, a broken controller, a board restart during a stall, a bundle that assumes another
servo, and a log from an earlier run at the same path. Cycles are driven by hand on
in-memory links, so the clock is the test's."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agents.controllers import Controller, ControllerInput
from agents.project_config import ProjectConfig
from configs.schema import ConfigError
from hardware.deploy import CycleLog, Deployer, check_servo_matches, tare_record_path
from hardware.force_models import force_model_dir
from hardware.framed import PacketType, encode, sensor_payload
from hardware.hardware_config import HardwareConfig
from hardware.safety import safe_servo_deg
from sensing.pipeline import SensingPipeline

PERIOD_S = 0.01


class MemoryLink:
    """A link whose incoming bytes the test writes and whose outgoing packets it reads."""

    def __init__(self) -> None:
        self.inbox = bytearray()
        self.sent: list[bytes] = []
        self.opens = 1

    def read_available(self) -> bytes:
        data = bytes(self.inbox)
        self.inbox.clear()
        return data

    def write(self, data: bytes) -> bool:
        self.sent.append(data)
        return True

    def fileno(self) -> None:
        return None

    def close(self) -> None:
        pass


class Recording(Controller):
    """Observes the ankle angle (as a policy may) and keeps every reading; a NaN in its input
    poisons its state, as a policy's history would, until reset. `nan_once` makes its next
    answer NaN."""

    name = "recording"

    def __init__(self) -> None:
        self.readings: list[ControllerInput] = []
        self.resets = 0
        self.poisoned = False
        self.nan_once = False

    @property
    def observation_names(self) -> list[str]:
        return ["theta_rad"]

    def reset(self, n_envs: int) -> None:
        self.resets += 1
        self.poisoned = False

    def act(self, reading: ControllerInput) -> np.ndarray:
        self.readings.append(reading)
        self.poisoned |= not np.isfinite(reading.theta_deg).all()
        if self.nan_once:
            self.nan_once, self.poisoned = False, True
        return np.full(1, np.nan if self.poisoned else 20.0)


def deployer(cfg: ProjectConfig, tmp_path: Path, controller: Controller) -> tuple[Deployer, MemoryLink]:
    model_dir, _ = force_model_dir(cfg)
    pipeline = SensingPipeline.load(model_dir / "rear", model_dir / "fore", cfg.sensing.stance)
    sensor = MemoryLink()
    d = Deployer(cfg, HardwareConfig(), controller, pipeline, sensor, MemoryLink(), tmp_path / "log.csv")
    d.cycle(0, 0.0)  # the first read of a fresh connection: backlog
    return d, sensor


def frame(seq: int, ankle_deg: float = 5.0, stuck: bool = False) -> bytes:
    rng = np.random.default_rng(0 if stuck else seq)
    values = np.hstack([np.full((10, 1), 25.0), rng.normal(0.0, 50.0, (10, 3))])
    return encode(PacketType.SENSOR, seq, sensor_payload(values, ankle_deg, 10 * seq))


class Clock:
    """Feeds frames and runs one cycle per frame at the loop's period."""

    def __init__(self, d: Deployer, sensor: MemoryLink) -> None:
        self.d, self.sensor, self.k = d, sensor, 0

    def cycle(self, data: bytes = b"", wait_s: float = PERIOD_S) -> float:
        self.k += 1
        self.sensor.inbox += data
        self.d.cycle(self.k, self.k * PERIOD_S + wait_s - PERIOD_S, due=True)
        return self.d.guard.last_sent_deg

    def frames(self, seqs: range, **kwargs: object) -> float:
        for seq in seqs:
            sent = self.cycle(frame(seq, **kwargs))
        return sent


def test_a_lost_ankle_angle_holds_the_safe_setting_and_never_reaches_the_controller(quick_cfg, tmp_path):
    controller = Recording()
    d, sensor = deployer(quick_cfg, tmp_path, controller)
    clock = Clock(d, sensor)
    clock.frames(range(1, 21))
    assert not d.guard.in_safe
    assert clock.cycle(frame(21, ankle_deg=math.nan)) == d.guard.safe_servo_deg and d.guard.in_safe
    assert d.guard.counters.sensing_faults == 1
    seen = [(r.theta_deg, r.theta_dot_deg_s) for r in controller.readings]
    assert np.isfinite(seen).all()  # the bad frame never reached it, nor did a NaN velocity after it
    assert clock.frames(range(22, 30)) != d.guard.safe_servo_deg and not d.guard.in_safe  # control resumes
    assert d.guard.counters.nan_commands == 0


def test_a_non_finite_request_restarts_the_controller_once_and_control_resumes(quick_cfg, tmp_path):
    controller = Recording()
    d, sensor = deployer(quick_cfg, tmp_path, controller)
    clock = Clock(d, sensor)
    clock.frames(range(1, 21))
    resets = controller.resets
    controller.nan_once = True  # from now on its state answers NaN, until it is reset
    assert clock.cycle(frame(21)) == d.guard.safe_servo_deg and d.guard.in_safe
    for _ in range(3):  # ticks with no frame: the one NaN is not asked again
        clock.cycle()
    assert d.guard.counters.nan_commands == 1 and controller.resets == resets + 1
    assert clock.frames(range(22, 30)) != d.guard.safe_servo_deg and not d.guard.in_safe


def test_stuck_channels_hold_the_safe_setting_until_the_field_moves_again(quick_cfg, tmp_path):
    d, sensor = deployer(quick_cfg, tmp_path, Recording())
    clock = Clock(d, sensor)
    clock.frames(range(1, 21))
    clock.frames(range(21, 90), stuck=True)  # the same field in every frame: a frozen chip
    assert d.guard.in_safe and d.guard.counters.sensing_faults > 0
    assert d.guard.counters.watchdog_trips == 0  # frames kept coming: not a stall
    assert clock.frames(range(90, 100)) != d.guard.safe_servo_deg and not d.guard.in_safe


def test_a_board_that_restarts_during_a_stall_is_followed_from_its_new_count(quick_cfg, tmp_path):
    d, sensor = deployer(quick_cfg, tmp_path, Recording())
    clock = Clock(d, sensor)
    clock.frames(range(30000, 30020))
    for _ in range(10):  # no frame for 100 ms: the watchdog trips
        clock.cycle()
    assert d.guard.in_safe
    clock.frames(range(30020, 30023))  # the old count, once more
    for _ in range(10):
        clock.cycle()
    clock.frames(range(1, 11))  # then the board restarts and counts from 1
    assert not d.guard.in_safe and d.sensors.last_seq == 10
    counters = d.sensors.reader.counters
    assert counters.restarts == 1 and counters.lost == 0  # a new count, not 30000 frames lost


def test_frames_lost_across_a_stall_are_still_counted(quick_cfg, tmp_path):
    d, sensor = deployer(quick_cfg, tmp_path, Recording())
    clock = Clock(d, sensor)
    clock.frames(range(1, 21))
    for _ in range(10):
        clock.cycle()
    clock.frames(range(31, 41))  # the count goes on after 10 frames that never came
    assert not d.guard.in_safe and d.sensors.drops()["lost"] == 10
    assert d.sensors.reader.counters.restarts == 0


def test_the_servo_limits_are_the_hardwares_not_the_bundles(quick_cfg):
    hw = HardwareConfig()
    wide = quick_cfg.model_copy(update={"servo": quick_cfg.servo.model_copy(update={"travel_deg": 180.0})})
    with pytest.raises(ConfigError, match=r"servo.travel_deg=180 .* prototype's is 120"):
        check_servo_matches(wide, hw)
    geared = quick_cfg.model_copy(update={"servo": quick_cfg.servo.model_copy(update={"gear_ratio": 1.5})})
    with pytest.raises(ConfigError, match=r"servo.gear_ratio=1.5"):
        check_servo_matches(geared, hw)
    check_servo_matches(quick_cfg, hw)
    assert safe_servo_deg(quick_cfg, hw) == pytest.approx(0.0)  # valve 135 deg: mid travel
    unreachable = HardwareConfig(safety={"safe_damper_deg": 300.0})
    with pytest.raises(ConfigError, match=r"safety.safe_damper_deg=300: valve degrees, 0 to 270"):
        safe_servo_deg(quick_cfg, unreachable)


def test_a_new_log_keeps_the_earlier_runs_log_and_tare_record(tmp_path):
    path = tmp_path / "log.csv"
    first = CycleLog(path, 1)
    first.write(["first run"])
    first.close()
    tare_record_path(path).write_text("{}")
    second = CycleLog(path, 1)
    second.close()
    assert second.previous is not None and second.previous.read_text().splitlines()[1] == "first run"
    assert tare_record_path(second.previous).read_text() == "{}" and not tare_record_path(path).exists()
    assert path.read_text().splitlines()[0].startswith("time_s,cycle")


def test_the_emulated_servo_board_behaves_as_its_firmware(quick_cfg):
    """hardware/firmware/servo_receiver: it starts at the safe angle, applies and acknowledges
    fresh commands only (a replay neither moves the servo nor counts as a sign of life), and
    100 ms without one takes it back to the safe angle with the sequence forgotten."""
    import os

    from hardware.emulator import Emulator
    from hardware.framed import FramedReader, servo_payload

    emulator = Emulator(quick_cfg, HardwareConfig())
    host = os.open(emulator.servo.name, os.O_RDWR | os.O_NOCTTY)
    acks = FramedReader()

    def command(seq: int, angle_deg: float, t_s: float) -> int:
        """Send one command, let the board read it; the number of ACKs that came back."""
        os.write(host, encode(PacketType.SERVO, seq, servo_payload(angle_deg)))
        emulator._read_commands(t_s)
        os.set_blocking(host, False)
        try:
            data = os.read(host, 4096)
        except BlockingIOError:
            data = b""
        return sum(p.type == PacketType.ACK for p in acks.feed(data))

    try:
        safe = safe_servo_deg(quick_cfg, HardwareConfig())
        assert emulator.command_deg == safe
        assert command(5, 30.0, 0.00) == 1 and emulator.command_deg == 30.0
        assert command(5, -40.0, 0.01) == 0 and command(4, -40.0, 0.02) == 0  # a duplicate, a replay
        assert emulator.command_deg == 30.0 and emulator.refused_commands == 2
        assert command(6, 999.0, 0.03) == 1 and emulator.command_deg == quick_cfg.servo.max_deg  # clamped
        assert command(7, math.nan, 0.04) == 1 and emulator.command_deg == safe
        assert command(8, 20.0, 0.05) == 1
        emulator._check_command_timeout(0.06)  # each model step checks: commanded, not silent
        emulator._check_command_timeout(0.16)  # 110 ms of silence
        assert emulator.command_deg == safe and emulator.command_timeouts == 1
        assert command(1, 10.0, 0.17) == 1 and emulator.command_deg == 10.0  # a restarted host is heard
    finally:
        os.close(host)
        emulator.close()


def test_a_sensing_fault_keeps_duplicates_and_replays_out(quick_cfg, tmp_path):
    """Frames keep coming through a fault: the link is not silent, so the sequence is not
    forgotten, and a duplicated or replayed frame is still not fresh."""
    d, sensor = deployer(quick_cfg, tmp_path, Recording())
    clock = Clock(d, sensor)
    clock.frames(range(1, 21))
    clock.frames(range(21, 90), stuck=True)  # a fault far longer than the watchdog's 50 ms
    assert d.guard.in_safe
    clock.cycle(frame(89) + frame(5))  # a duplicate and a replay
    counters = d.sensors.reader.counters
    assert counters.duplicates == 1 and counters.stale == 1 and counters.restarts == 0
    clock.frames(range(90, 92))
    assert d.sensors.drops()["lost"] == 0


def test_the_stop_row_is_logged_and_the_review_counts_cycles_only(quick_cfg, tmp_path):
    from hardware.review import review

    d, sensor = deployer(quick_cfg, tmp_path, Recording())
    clock = Clock(d, sensor)
    clock.frames(range(1, 21))
    d._stop_safe()
    d.log.close()
    rows = (tmp_path / "log.csv").read_text().splitlines()
    assert "stop: safe setting sent" in rows[-1]
    text = review(tmp_path / "log.csv", tmp_path / "review")
    assert f"cycles in the safe setting: {d.guard.counters.cycles_in_safe};" in text


def test_sigterm_during_the_tare_stops_with_its_own_name():
    import os
    import signal

    from hardware.deploy import sigterm_interrupts
    from hardware.loop import ControlLoop

    loop = ControlLoop(100.0)
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt), sigterm_interrupts(loop):
        os.kill(os.getpid(), signal.SIGTERM)
    loop.stop("SIGINT")  # what the deployer's KeyboardInterrupt handler then says
    assert loop.stop_reason == "SIGTERM" and signal.getsignal(signal.SIGTERM) is before
