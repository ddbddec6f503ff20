"""Firmware in the loop: the servo receiver built for the Uno runs in simavr (the C harness
hardware/firmware/simavr/ankle_simavr.c), its UART on a pseudo-terminal that the unchanged
Python link and encoder open, its servo pulse measured on the simulated pin 9."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import shutil
import struct
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path

import numpy as np
import pytest

from hardware.framed import (
    SEQ_MODULUS,
    FramedReader,
    PacketType,
    SensorFrame,
    encode,
    hello_payload,
    parse_sensor,
    parse_welcome,
    servo_payload,
)
from hardware.hardware_config import LinkConfig
from hardware.link import SerialLink
from hardware.vectors import streams
from tests.conftest import ROOT

FIRMWARE = ROOT / "hardware" / "firmware"
NEEDS = {
    "avr-gcc (gcc-avr)": shutil.which("avr-gcc"),
    "simavr headers (libsimavr-dev)": Path("/usr/include/simavr/sim_avr.h").exists(),
    "arduino-core-avr": Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino").exists(),
}
MISSING = [name for name, ok in NEEDS.items() if not ok]
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(bool(MISSING), reason=f"missing {', '.join(MISSING)}"),
]
TRAVEL_DEG = 120.0


@pytest.fixture(scope="module")
def build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("firmware")
    subprocess.run(["make", "-s", "-C", str(FIRMWARE), f"BUILD={out}"], check=True, capture_output=True)
    return out


def expected_us(angle_deg: float) -> float:
    """The receiver's map: NaN -> the safe 0 deg, clamped to +-travel/2, 1000..2000 us."""
    a = 0.0 if math.isnan(angle_deg) else min(max(angle_deg, -TRAVEL_DEG / 2), TRAVEL_DEG / 2)
    return 1500.0 + 1000.0 * a / TRAVEL_DEG


def launch_harness(build: Path, args: list[str], stdin: int | None = None) -> tuple[subprocess.Popen, dict]:
    """The simavr harness with `args`, and the JSON line it prints once its ports are open."""
    proc = subprocess.Popen(
        [str(build / "ankle-simavr"), *args], stdin=stdin, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
    )
    line = ""
    while not line.startswith("{"):
        line = proc.stdout.readline()
        assert line, proc.stderr.read()
    return proc, json.loads(line)


class SimBoard:
    """The harness process: its pty, and the pulses and UART input it reports (sim time)."""

    def __init__(self, build: Path) -> None:
        self.link: SerialLink | None = None
        self.proc, banner = launch_harness(build, [str(build / "servo_receiver.elf")])
        self.port = banner["servo_port"]
        self.pulses: list[tuple[float, float]] = []  # (rise s, width us)
        self.inputs: list[tuple[float, int]] = []  # (s, bytes) handed to the UART
        threading.Thread(target=self._read, daemon=True).start()
        # a generous write timeout: pyserial checks it after writing, which a loaded machine can miss
        self.link = SerialLink(self.port, 115200, LinkConfig(write_timeout_s=0.5), role="servo")
        self.link.connect(5.0)
        self.acks = FramedReader()
        self.welcomes: list[tuple[int, int]] = []  # (nonce, base) of every WELCOME

    def _read(self) -> None:
        for line in self.proc.stdout:
            kind, t, value = line.split()
            (self.pulses if kind == "pulse" else self.inputs).append((float(t), float(value)))

    def send(self, data: bytes) -> float:
        """Write; the simulated time at which the UART got the last of these bytes."""
        n0 = len(self.inputs)
        assert self.link.write(data)
        end = time.monotonic() + 10.0
        while sum(n for _, n in self.inputs[n0:]) < len(data):
            assert time.monotonic() < end, "the harness took no input"
            time.sleep(0.002)
        return self.inputs[-1][0]

    def received(self, t_in: float, count: int) -> list[tuple[int, float]]:
        """(seq, applied deg) of the ACKs after input at sim time t_in: waits for `count` of
        them, or (count 0) until the board has run 20 ms past the input."""
        out: list[tuple[int, float]] = []
        end = time.monotonic() + 10.0
        while time.monotonic() < end:
            for p in self.acks.feed(self.link.read_available()):
                if p.type == PacketType.WELCOME:
                    self.welcomes.append(parse_welcome(p.payload))
                    continue
                assert p.type == PacketType.ACK
                seq, angle = struct.unpack("<Hf", p.payload)
                assert seq == p.seq
                out.append((seq, angle))
            if count and len(out) >= count:
                break
            if not count and self.pulses and self.pulses[-1][0] > t_in + 0.02:
                out += [(p.seq, 0.0) for p in self.acks.feed(self.link.read_available())]
                break
            time.sleep(0.002)
        return out

    def handshake(self, nonce: int) -> int:
        """HELLO; the base of the new count the board's WELCOME (echoing the nonce) offers."""
        n0 = len(self.welcomes)
        self.received(self.send(encode(PacketType.HELLO, 0, hello_payload(nonce))), 0)
        assert [w[0] for w in self.welcomes[n0:]] == [nonce]
        return self.welcomes[-1][1]

    def width_after(self, t_s: float, timeout_s: float = 1.0) -> float:
        """The width of the first pulse that starts after sim time t_s."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            later = [w for t, w in list(self.pulses) if t > t_s]
            if later:
                return later[0]
            time.sleep(0.005)
        raise AssertionError(f"no pulse after {t_s:.3f} s")

    def close(self) -> None:
        """Stop the harness (also when a test failed half-way)."""
        if self.link is not None:
            self.link.close()
        self.proc.terminate()
        assert self.proc.wait(timeout=5) == 0


@pytest.fixture()
def board(build: Path):
    b = SimBoard(build)
    yield b
    b.close()


def command(seq: int, angle_deg: float) -> bytes:
    return encode(PacketType.SERVO, seq, servo_payload(angle_deg, seq))


def test_firmware_builds_for_the_uno(build):
    for name in ("servo_receiver", "sensor_streamer"):
        head = (build / f"{name}.elf").read_bytes()[:20]
        assert head[:4] == b"\x7fELF" and int.from_bytes(head[18:20], "little") == 83  # EM_AVR
        assert (build / f"{name}.hex").read_text().startswith(":")
    size = subprocess.run(["avr-size", str(build / "servo_receiver.elf")], capture_output=True, text=True)
    text, data, bss = (int(v) for v in size.stdout.splitlines()[1].split()[:3])
    assert text + data <= 32256 - 512 and data + bss <= 2048 - 256  # Uno flash (minus boot) and RAM


def test_commands_map_to_pulse_widths_within_one_percent_and_are_acknowledged(board):
    base = board.handshake(0x1234)
    for k, angle in enumerate((-60.0, -30.0, 0.0, 17.5, 45.0, 60.0, 90.0, -200.0, float("nan"), 12.5), 1):
        seq = (base + k) % SEQ_MODULUS
        t = board.send(command(seq, angle))
        acks = board.received(t, 1)
        applied = 0.0 if math.isnan(angle) else min(max(angle, -60.0), 60.0)
        assert acks == [(seq, pytest.approx(applied))], (seq, angle)
        width = board.width_after(t + 0.002)
        assert abs(width - expected_us(angle)) <= 0.01 * expected_us(angle), (angle, width)


def test_nothing_is_applied_before_a_handshake(board):
    """A board fresh from reset has no count: a command (a genuine host's, or a replayed one)
    is refused until a HELLO was answered and a command continues the WELCOME's base."""
    for seq in (1, 2, 500, 40000):
        t = board.send(command(seq, 45.0))
        assert board.received(t, 0) == [], seq
    assert board.width_after(t + 0.002) == pytest.approx(expected_us(0.0), rel=0.01)
    base = board.handshake(0xBEEF)
    t = board.send(command(base + 1, 45.0))
    assert board.received(t, 1) == [(base + 1, pytest.approx(45.0))]


def test_corrupted_truncated_and_replayed_commands_are_refused(board):
    b = board.handshake(7)
    t = board.send(command(b + 1, 30.0))
    assert board.received(t, 1) == [(b + 1, pytest.approx(30.0))]
    flipped = bytearray(command(b + 2, -30.0))
    flipped[9] ^= 0x08
    cases = [
        ("corrupted", bytes(flipped)),
        ("truncated", command(b + 3, -30.0)[:10]),
        ("replayed", command(b + 1, -30.0)),  # an old seq with a good CRC
        ("duplicated", command(b + 1, 30.0)),
    ]
    for seq, (name, data) in enumerate(cases, b + 4):
        t = board.send(data)
        assert board.received(t, 0) == [], name
        assert board.width_after(t + 0.002) == pytest.approx(expected_us(30.0), rel=0.01), name
        t = board.send(command(seq, 30.0))  # a fresh command keeps the board out of its timeout
        assert board.received(t, 1) == [(seq, pytest.approx(30.0))], name  # nothing lost after the bad one


def test_after_the_timeout_a_replay_is_refused_and_the_genuine_host_heard(board):
    """The issue's attack on the board: after its 100 ms timeout an old command (seq - 2000)
    was applied and then the genuine host's next one refused. The count now survives the
    timeout: the replay is stale, the host's next command continues the count; a replayed
    HELLO changes nothing; a restarted host is heard after its own handshake, and the old
    session's commands are stale from then on."""
    b = board.handshake(0xA11CE)
    for k in range(1, 5):
        t = board.send(command(b + k, 20.0))
        assert board.received(t, 1) == [(b + k, pytest.approx(20.0))]
    while board.pulses[-1][0] < t + 0.15:  # past the command timeout
        time.sleep(0.01)
    assert board.width_after(t + 0.13) == pytest.approx(expected_us(0.0), rel=0.01)  # safe
    for old in (b + 4 - 2000, b + 2, b + 4):
        t = board.send(command(old % SEQ_MODULUS, 60.0))
        assert board.received(t, 0) == [], old
    assert board.width_after(t + 0.002) == pytest.approx(expected_us(0.0), rel=0.01)
    t = board.send(command(b + 5, -20.0))  # the genuine host, after a pause
    assert board.received(t, 1) == [(b + 5, pytest.approx(-20.0))]
    board.handshake(0xA11CE)  # the old HELLO, replayed
    t = board.send(command(b + 6, -25.0))
    assert board.received(t, 1) == [(b + 6, pytest.approx(-25.0))]
    new = board.handshake(0x5EED)  # a restarted host
    t = board.send(command(1, 10.0))  # counting from 1 on its own: refused
    assert board.received(t, 0) == []
    t = board.send(command(new + 1, 10.0))
    assert board.received(t, 1) == [(new + 1, pytest.approx(10.0))]
    t = board.send(command(b + 7, 50.0))  # the old session's next: stale now
    assert board.received(t, 0) == []


def test_the_command_timeout_drives_the_safe_angle_and_a_restarted_host_is_heard(board):
    b = board.handshake(99)
    t_command = board.send(command(b + 500, 45.0))
    assert board.received(t_command, 1) == [(b + 500, pytest.approx(45.0))]
    while not board.pulses or board.pulses[-1][0] < t_command + 0.3:
        time.sleep(0.01)
    pulses = [(t, w) for t, w in board.pulses if t > t_command + 0.002]  # 15 bytes: 1.3 ms
    assert abs(pulses[0][1] - expected_us(45.0)) <= 0.01 * expected_us(45.0)
    t_safe = next(t for t, w in pulses if abs(w - 1500.0) <= 15.0)
    assert all(abs(w - 1500.0) <= 15.0 for t, w in pulses if t >= t_safe)
    # the safe angle is set 100 ms after the last command and the pulse after that carries it
    assert 0.100 <= t_safe - t_command <= 0.100 + 0.020 + 0.005
    new = board.handshake(100)  # a new host: heard after its handshake
    t = board.send(command(new + 1, -20.0))
    assert board.received(t, 1) == [(new + 1, pytest.approx(-20.0))]


def test_the_shared_damaged_streams_through_the_firmware(board):
    """The servo receiver acknowledges exactly the fresh SERVO packets of every vector, each
    sent on the count of a new session (a handshake before each: its first fresh seq follows
    the WELCOME's base)."""
    for k, plain in enumerate(streams()):
        first = next((s for t, s, f in plain.decoded if t == PacketType.SERVO and f), 1)
        shift = (board.handshake(k) + 1 - first) % SEQ_MODULUS
        case = next(c for c in streams(shift) if c.name == plain.name)
        t_in = board.send(case.stream)
        expected = [s for t, s, fresh in case.decoded if t == PacketType.SERVO and fresh]
        got = [seq for seq, _ in board.received(t_in, len(expected))]
        assert got == expected, case.name


def test_deploy_end_to_end_on_the_simulated_board(build, tmp_path):
    """`ankle deploy` with the emulator's sensor stream and the simulated servo board."""
    from hardware.emulator import spawn_emulator

    quick = ["--set", "sensing.force_model.epochs=50"]  # ~10 s to train once, then cached
    cli = [sys.executable, "-m", "ankle.cli"]
    subprocess.run(
        [*cli, "emulate", "--make-force-models", *quick], check=True, capture_output=True, cwd=ROOT
    )
    sim = SimBoard(build)
    sim.link.close()  # the deployer opens the port itself
    sim.link = None
    emulator, ports = spawn_emulator(90.0, tmp_path, quick)  # stopped after the deploy
    log = tmp_path / "log.csv"
    try:
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "ankle.cli",
                "deploy",
                "--controller",
                "feedforward:sensed",
                "--sensor-port",
                ports["sensor_port"],
                "--servo-port",
                sim.port,
                "--duration",
                "4",
                "--log",
                str(log),
                "--quiet",
                *quick,
            ],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=ROOT,
        )
        assert result.returncode == 0, result.stderr
        time.sleep(0.1)
    finally:
        emulator.terminate()
        emulator.wait(timeout=10)
        sim.close()
    acks = int(result.stdout.split("servo acks ")[1].split()[0])
    rows = list(csv.DictReader(log.open()))
    sent = [r for r in rows if r["sent"] == "1"]
    assert len(sent) > 100 and acks >= 0.95 * len(sent), (acks, len(sent))  # commands acknowledged
    widths = [w for _, w in sim.pulses]
    commands_us = {round(expected_us(float(r["command_servo_deg"]))) for r in sent}
    # within travel; an edge may come a few us late when a UART interrupt is running (0.3 % seen)
    assert all(0.99 * 1000.0 <= w <= 1.01 * 2000.0 for w in widths), sorted(widths)[:3] + sorted(widths)[-3:]
    moving = [w for w in widths if abs(w - 1500.0) > 5]
    assert len(moving) > 20  # the controller moved the servo
    assert all(min(abs(w - c) for c in commands_us) <= 0.01 * w for w in moving)
    assert abs(widths[-1] - 1500.0) <= 15.0  # the safe setting on exit


# ---- the sensing board: the streamer with ten simulated MLX90393 behind a TCA9548A ----
GAIN_LSB_XY_UT, GAIN_LSB_Z_UT = 2.403, 3.872  # datasheet, GAIN_SEL 1, RES 2 (as the streamer sets)
ENCODER_LSB_DEG = 180.0 / 1024.0


class SensorBoard:
    """The harness with the streamer alone, in lockstep with this test as its plant: a field
    per chip (a slow ramp and a +-3 uT dither drawn per sample, as sensor noise, so reads
    differ: six alike in a row are a stuck ADC to the streamer), 31 degC, a 12 deg
    ankle; `send(line)` queues a fault command for the next step. Decodes the pty's frames."""

    def __init__(self, build: Path) -> None:
        self.proc, banner = launch_harness(
            build, ["--sensor", str(build / "sensor_streamer.elf"), "--plant"], stdin=subprocess.PIPE
        )
        self.fd = os.open(banner["sensor_port"], os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.fd)
        self.reader = FramedReader(10)
        self.frames: list[tuple[int, SensorFrame]] = []  # (seq, frame)
        self.sim_s = 0.0
        self.commands: list[str] = []
        self.lock = threading.Lock()
        self._write(self.sample(0.0))
        threading.Thread(target=self._plant, daemon=True).start()

    @staticmethod
    def base_uT(t_s: float) -> np.ndarray:
        return np.array([150.0 * (k - 14) + 10.0 * t_s for k in range(30)])

    def sample(self, t_s: float) -> str:
        dither = np.random.default_rng(int(round(t_s * 1e4))).uniform(-3.0, 3.0, 30)
        field = self.base_uT(t_s) + dither
        return f"sample {t_s:.6f} 12.0 31.0 " + " ".join(f"{v:.3f}" for v in field) + "\n"

    def _write(self, text: str) -> None:
        self.proc.stdin.write(text)
        self.proc.stdin.flush()

    def _plant(self) -> None:
        for line in self.proc.stdout:
            if line.startswith("step"):
                t = float(line.split()[1])
                with self.lock:
                    queued, self.commands = self.commands, []
                with contextlib.suppress(ValueError, BrokenPipeError):  # closed: the test ended
                    self._write("".join(queued) + self.sample(t + 0.01))
                self.sim_s = t

    def send(self, command: str) -> None:
        with self.lock:
            self.commands.append(command + "\n")

    def poll(self) -> None:
        with contextlib.suppress(BlockingIOError):
            for p in self.reader.feed(os.read(self.fd, 65536)):
                if p.type == PacketType.SENSOR:
                    self.frames.append((p.seq, parse_sensor(p.payload, 10)))

    def run_for(self, sim_s: float) -> list[SensorFrame]:
        """The frames of the next sim_s seconds of simulated time."""
        n0, end_sim = len(self.frames), self.sim_s + sim_s
        deadline = time.monotonic() + 20 * sim_s + 5
        while self.sim_s < end_sim:
            assert time.monotonic() < deadline, "the harness fell behind"
            self.poll()
            time.sleep(0.005)
        self.poll()
        return [f for _, f in self.frames[n0:]]

    def close(self) -> str:
        os.close(self.fd)
        self.proc.stdin.close()
        assert self.proc.wait(timeout=5) == 0
        return self.proc.stderr.read()


@pytest.fixture()
def sensor_board(build: Path):
    b = SensorBoard(build)
    yield b
    b.close()


def test_the_streamer_reads_ten_chips_through_the_mux_at_100_hz(sensor_board):
    """The values are the field the plant gave at the conversion's end, quantised at the
    datasheet's LSB for the gain and resolution the streamer wrote; the temperature and the
    ankle encoder likewise; one 177-byte packet per 10 ms at 500000 baud."""
    frames = sensor_board.run_for(1.0)[5:]
    assert 95 <= len(frames) + 5 <= 101
    times = np.array([f.time_ms for f in frames], dtype=float)
    assert np.all(np.abs(np.diff(times) - 10.0) <= 1.0)
    for f in frames:
        assert f.values.shape == (10, 4) and np.isfinite(f.values).all()
        xyz = f.values[:, 1:].reshape(-1)
        lsb = np.tile([GAIN_LSB_XY_UT, GAIN_LSB_XY_UT, GAIN_LSB_Z_UT], 10)
        expected = SensorBoard.base_uT(f.time_ms / 1e3)
        # the dither (3 uT), half an LSB, and the ramp's 10 uT/s over the conversion's age
        assert np.all(np.abs(xyz - expected) <= 3.0 + 0.5 * lsb + 0.2), f.time_ms
        assert np.all(np.abs(np.round(xyz / lsb) * lsb - xyz) < 1e-3)  # whole LSBs
        assert np.all(np.abs(f.values[:, 0] - 31.0) <= 0.5 / 45.2 + 1e-4)
        assert abs(f.ankle_deg - 12.0) <= ENCODER_LSB_DEG


def test_board_faults_are_flagged_in_the_packet_not_sent_as_stale_values(sensor_board):
    """NACK, ERROR status: that chip NaN in the next frame; a stuck ADC: NaN within six reads;
    a hung bus: the whole frame NaN (the I2C timeout keeps the 100 Hz); a brown-out: the
    streamer restarts counting from 0 and reads again."""
    board = sensor_board
    assert np.isfinite(board.run_for(0.3)[-1].values).all()
    for chip, kind in ((3, "nack"), (5, "error")):
        board.send(f"fault chip {chip} {kind}")
        frames = board.run_for(0.2)
        flagged = [np.isnan(f.values).any(axis=1) for f in frames]
        assert all(flags[chip] for flags in flagged[2:]), kind  # applied at the next step
        assert not any(flags[np.arange(10) != chip].any() for flags in flagged), kind
        board.send(f"fault chip {chip} none")
        assert np.isfinite(board.run_for(0.1)[-1].values).all(), kind
    board.send("fault chip 7 stuck")
    frames = board.run_for(0.2)
    stuck = [bool(np.isnan(f.values[7]).any()) for f in frames]
    first = stuck.index(True)
    assert first <= 7 and all(stuck[first:])
    board.send("fault chip 7 none")
    board.run_for(0.1)
    board.send("fault bus hang")
    frames = board.run_for(0.3)
    hung = [bool(np.isnan(f.values).all()) for f in frames]
    assert all(hung[2:]) and len(frames) >= 25  # flagged, and still at ~100 Hz
    board.send("fault bus none")
    assert np.isfinite(board.run_for(0.1)[-1].values).all()
    seq_before = board.frames[-1][0]
    board.send("reset sensor")
    board.run_for(0.2)
    seqs = [s for s, _ in board.frames]
    restart = seqs.index(0, seqs.index(seq_before))
    assert restart > 0 and seqs[restart:] == list(range(len(seqs) - restart))
    assert np.isfinite(board.frames[-1][1].values).all()


def test_the_whole_prototype_in_the_loop_and_faults_at_the_board_drive_the_safe_setting(build, tmp_path):
    """`ankle emulate --board simavr` (both firmwares, ten simulated chips, the walk as their
    plant) under the unchanged `ankle deploy`: the walk's frames reach the host at ~100 Hz and
    its commands move the servo; a chip's NACK, a hung bus, a noisy streamer UART and a
    brown-out of the streamer each put the servo pulse at the safe 1500 us within 0.3 s, and
    the deployer takes control back after each (its log's recoveries)."""
    quick = ["--set", "sensing.force_model.epochs=50"]  # the force models cached by the deploy test
    cli = [sys.executable, "-m", "ankle.cli"]
    make = [*cli, "emulate", "--make-force-models", *quick]
    subprocess.run(make, check=True, capture_output=True, cwd=ROOT)
    faults = {"chip3-nack": 0.8, "bus-hang": 1.8, "sensor-noise=0.05": 2.8, "sensor-reset": 3.8}
    truth = tmp_path / "truth.csv"
    emulate = subprocess.Popen(
        [*cli, "emulate", "--board", "simavr", "--firmware-dir", str(build), "--duration", "4.5",
         "--clock-from-first-command", "--truth", str(truth), *quick,
         *(a for kind, t in faults.items() for a in ("--board-fault", f"{kind}@{t}+0.4"))],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )
    try:
        ports = json.loads(emulate.stdout.readline())
        deploy = subprocess.run(
            [*cli, "deploy", "--controller", "feedforward:sensed", "--sensor-port", ports["sensor_port"],
             "--servo-port", ports["servo_port"], "--duration", "5", "--log", str(tmp_path / "log.csv"),
             "--quiet", *quick],
            capture_output=True, text=True, timeout=120, cwd=ROOT,
        )
        assert deploy.returncode == 0, deploy.stderr
        assert emulate.wait(timeout=30) == 0, emulate.stderr.read()
    finally:
        emulate.kill()
    chain = json.loads(truth.with_suffix(".chain.json").read_text())
    t0 = chain["commands"][0][0]  # the faults' clock: from the first command
    pulses = np.array(chain["pulses"])
    rise, width = pulses[:, 0] - t0, pulses[:, 1]
    frames = np.array([f[0] for f in chain["frames"]]) - t0
    assert np.count_nonzero((frames > 0.1) & (frames < 0.8)) >= 60  # ~100 Hz to the host
    safe = np.abs(width - 1500.0) <= 15.0
    assert (~safe[(rise > 0.1) & (rise < 0.8)]).sum() >= 10  # the controller moves the servo
    for kind, t in faults.items():
        if kind == "sensor-reset":  # a restart: the watchdog, then the new count is heard
            assert safe[(rise > t) & (rise < t + 0.3)].any(), kind
            continue
        during = (rise > t + 0.3) & (rise < t + 0.4)
        assert during.any() and safe[during].all(), kind  # safe within 0.3 s, while it lasts
    rows = list(csv.DictReader((tmp_path / "log.csv").open()))
    first = next(k for k, r in enumerate(rows) if r["sent"] == "1")
    recovered = [r for r in rows[first:] if "recovered" in r["events"]]
    assert len(recovered) >= len(faults)  # and control came back after each


class _PtyLink:
    """The streamer's pty as the host's sensor link (what SensorStream reads and writes); it
    keeps what it read (`record`), and `replay` bytes come out ahead of the next read's."""

    opens = 1

    def __init__(self, fd: int) -> None:
        self.fd, self.record, self.replay = fd, bytearray(), b""

    def read_available(self) -> bytes:
        replayed, self.replay = self.replay, b""
        try:
            data = os.read(self.fd, 65536)
        except BlockingIOError:
            data = b""
        self.record += data
        return replayed + data

    def write(self, data: bytes) -> bool:
        os.write(self.fd, data)
        return True


def test_the_host_follows_a_restarted_streamer_only_through_its_handshake(sensor_board):
    """The streamer's own frames replayed into the host (what it sent 0.2-0.5 s before) are
    none of them fresh, and the live stream goes on through them. The streamer answers HELLO
    with a WELCOME echoing the nonce and its last seq. After a brown-out it counts from 0 on a
    clock from 0: the host's SensorStream (the board's time against the host's, here the
    simulated time) takes none of those frames until its HELLO, sent once the refused frames
    outlast the watchdog, is answered; then the new count is followed."""
    from hardware.hardware_config import HardwareConfig
    from hardware.sensor_stream import SensorStream

    board = sensor_board
    link = _PtyLink(board.fd)
    stream = SensorStream(link, HardwareConfig().sensor, 0.05)
    fresh: list[tuple[float, int]] = []  # (sim s, seq) of every fresh frame
    last_fresh_s = [0.0]

    def run_for(sim_s: float) -> None:
        end, deadline = board.sim_s + sim_s, time.monotonic() + 20 * sim_s + 5
        while board.sim_s < end:
            assert time.monotonic() < deadline, "the harness fell behind"
            now = board.sim_s
            for _ in stream.poll(now, now - last_fresh_s[0] > 0.05):
                fresh.append((now, stream.last_seq))
                last_fresh_s[0] = now
            time.sleep(0.003)

    run_for(0.5)
    assert len(fresh) >= 40 and stream.foreign_welcomes == 0  # (the HELLO on connecting may come before boot)
    old = bytes(link.record[: len(link.record) // 2])
    replayed = len(FramedReader(10).feed(old))
    stale = stream.drops()["stale"] + stream.drops()["duplicates"]
    n0 = len(fresh)
    link.replay = old
    run_for(0.2)
    assert stream.drops()["stale"] + stream.drops()["duplicates"] - stale >= replayed - 1 >= 15
    seqs = [seq for _, seq in fresh]
    assert len(fresh) - n0 >= 15 and all(b >= a for a, b in zip(seqs, seqs[1:]))  # only the live ones
    new_counts = stream.reader.counters.new_counts
    before, t_reset = len(fresh), board.sim_s
    hellos = stream.hellos
    board.send("reset sensor")
    run_for(0.6)
    last_old = fresh[before - 1][1]
    after = [(t, seq) for t, seq in fresh[before:] if seq < last_old]  # the new count's
    assert after and stream.hellos > hellos and stream.reader.counters.new_counts == new_counts + 1
    gap_s = after[0][0] - t_reset
    assert 0.05 < gap_s < 0.3  # nothing fresh until the watchdog's time and the handshake
    assert stream.drops()["time_behind"] + stream.drops()["stale"] >= 3  # the refused new-count frames
    assert len(after) >= 25  # and then the stream is followed
