"""What keeps frame-in to command-out short, as mechanisms rather than timings (timings on a
shared 2-core machine are `ankle bench deploy`'s business): the latency measure counts every
frame, the emulator stamps a frame as it leaves, the loops run on a frozen heap, a pty link
reads and writes with one system call, and a cycle writes its command before anything else."""

from __future__ import annotations

import contextlib
import gc
import os
import select
import struct
import termios
import threading
import time

import numpy as np
import pytest
import serial

from agents.project_config import load_config
from ankle.bench_deploy import latencies_ms
from hardware.emulator import Emulator, PseudoTerminal
from hardware.framed import FramedReader, PacketType, encode, sensor_payload
from hardware.hardware_config import HardwareConfig
from hardware.link import SerialLink, direct_fd
from hardware.loop import ControlLoop, cpu_wakeup_latency
from tests.conftest import PAPER_YAML, pty_deployer


def _write_truth(path, frames: list[tuple[int, float]], commands: list[tuple[float, int]]) -> None:
    """A truth CSV (seq, t_sent_s, ...) and its .commands.csv (t_received_s, servo_deg, seq)."""
    path.write_text(
        "seq,t_sent_s,force_rear_N,force_fore_N,ankle_deg\n"
        + "".join(f"{s},{t},0,0,0\n" for s, t in frames)
    )
    path.with_suffix(".commands.csv").write_text(
        "t_received_s,servo_deg,sensor_seq\n" + "".join(f"{t},0,{s}\n" for t, s in commands)
    )


def test_latency_counts_every_frame_a_superseded_one_by_the_newer_frames_command(tmp_path):
    truth = tmp_path / "truth.csv"
    frames = [(1, 0.000), (2, 0.010), (3, 0.020), (4, 0.021), (5, 0.030), (6, 0.040)]
    # frame 1 was sent before the deployer answered anything (start-up); 3 and 4 came in one
    # read and the cycle answered 4; a tick's command repeats 4; frame 6 is never answered
    commands = [(0.005, 1), (0.0104, 2), (0.0232, 4), (0.026, 4), (0.0306, 5)]
    _write_truth(truth, frames, commands)
    latency_ms, superseded = latencies_ms(truth)
    np.testing.assert_allclose(latency_ms, [0.4, 3.2, 2.2, 0.6], atol=1e-9)
    assert superseded == 1


def test_latency_follows_the_16_bit_sequence_number_across_its_wrap(tmp_path):
    truth = tmp_path / "truth.csv"
    frames = [(65535, 1.000), (65536, 1.001), (65537, 1.002)]
    commands = [(0.999, 65534), (1.0003, 65535), (1.0015, 0), (1.0021, 1)]  # what the servo sees
    _write_truth(truth, frames, commands)
    latency_ms, superseded = latencies_ms(truth)
    np.testing.assert_allclose(latency_ms, [0.3, 0.5, 0.1], atol=1e-9)
    assert superseded == 0


def test_the_control_loop_runs_on_a_frozen_heap_and_thaws_it_after():
    before = gc.get_freeze_count()
    seen: list[int] = []

    def step(k: int, now_s: float, due: bool) -> bool:
        seen.append(gc.get_freeze_count())
        return True

    ControlLoop(1000.0, duration_s=0.02).run(step)
    assert seen and min(seen) > before  # what existed before the loop is out of the collector's reach
    assert gc.get_freeze_count() == before


def test_the_cpu_wakeup_latency_request_is_held_for_the_block_or_refused_in_a_line(tmp_path):
    device = tmp_path / "cpu_dma_latency"  # stands in for the kernel's device: a plain file
    device.write_bytes(b"")

    def holders() -> int:  # this process's descriptors open on the device
        count = 0
        for fd in os.listdir("/proc/self/fd"):
            with contextlib.suppress(OSError):  # the listing's own descriptor, gone already
                count += os.readlink(f"/proc/self/fd/{fd}") == str(device)
        return count

    with cpu_wakeup_latency(0, str(device)) as note:
        assert "<= 0 us" in note
        assert struct.unpack("=i", device.read_bytes()) == (0,)
        assert holders() == 1  # the kernel keeps the request while this stays open
    assert holders() == 0
    with cpu_wakeup_latency(None, str(device)) as note:
        assert note == ""
    with cpu_wakeup_latency(5, str(tmp_path / "absent")) as note:
        assert note.startswith("cpu_wakeup_latency_us=5: not applied") and "\n" not in note
    with pytest.raises(ValueError, match="cpu_wakeup_latency_us"):
        HardwareConfig(cpu_wakeup_latency_us=-1)


def test_the_emulator_stamps_a_frame_when_it_leaves_not_when_its_step_began(monkeypatch):
    """A model step or a stride's synthesis before the frame (2-3 ms at a stride's start) is
    the board's work before sending, not latency: the truth stamps the write."""
    emulator = Emulator(load_config(PAPER_YAML), HardwareConfig(), frame_rate_hz=200.0)
    built = emulator._frame
    began_s: list[float] = []
    frozen: list[int] = []

    def slow_frame(t_s: float, fraction: float):
        began_s.append(t_s)  # the loop's time when this iteration began
        frozen.append(gc.get_freeze_count())
        time.sleep(0.004)
        return built(t_s, fraction)

    monkeypatch.setattr(emulator, "_frame", slow_frame)
    try:
        emulator.run(1.0)  # a loaded machine can spend 0.2 s on the first stride's synthesis
    finally:
        emulator.close()
    sent_s = np.array([row[1] for row in emulator.truth])
    assert len(sent_s) == len(began_s) >= 3
    assert np.all(sent_s - np.array(began_s) >= 0.0039)  # the sleep, less float rounding
    assert min(frozen) > 0  # the emulator's loop, as the deployer's, runs on a frozen heap


def test_a_pty_link_is_raw_and_reads_and_writes_with_one_call_each(monkeypatch):
    board = PseudoTerminal()
    link = SerialLink(board.name, 115200, HardwareConfig().link)
    link.connect()
    try:
        fd = direct_fd(link.port)
        assert fd is not None and direct_fd(serial.serial_for_url("loop://")) is None
        lflag, cc = termios.tcgetattr(fd)[3], termios.tcgetattr(fd)[6]
        assert not lflag & (termios.ICANON | termios.ECHO | termios.ISIG)  # raw: bytes as they come
        assert (cc[termios.VMIN], cc[termios.VTIME]) == (0, 0)

        def refuse(*_args: object) -> None:
            raise AssertionError("pyserial's read/write path on the frame-to-command path")

        monkeypatch.setattr(serial.Serial, "read", refuse)
        monkeypatch.setattr(serial.Serial, "write", refuse)
        frame = encode(PacketType.SENSOR, 1, sensor_payload(np.zeros((10, 4))))
        board.write(frame)
        select.select([fd], [], [], 1.0)
        assert link.read_available() == frame
        assert link.write(b"\xa5\x5a command")
        select.select([board.fileno()], [], [], 1.0)
        assert board.read() == b"\xa5\x5a command"
    finally:
        link.close()
        board.close()


def test_a_cycle_writes_its_command_before_the_log_the_acks_and_the_view(quick_cfg, tmp_path):
    """Only sensing, control and safety stand between a frame and its command, and the loop
    thread is the only one with Python work: the links' helper threads wait on empty queues."""
    from agents.registry import make_controller

    others = set(threading.enumerate())  # threads earlier tests left behind are not this deploy's
    hw = HardwareConfig(view={"update_hz": 100.0})  # the view is fed every cycle
    order: list[str] = []
    threads: list[set[str]] = []

    class Sink:
        def publish(self, snapshot: object) -> None:
            order.append("view")

    controller = make_controller("feedforward:sensed", quick_cfg)
    deploy = pty_deployer(quick_cfg, hw, controller, tmp_path / "log.csv", view=Sink())
    with deploy as (d, sensor, servo, links):

        def spy(obj: object, name: str, tag: str) -> None:
            inner = getattr(obj, name)

            def call(*args: object, **kwargs: object) -> object:
                order.append(tag)
                if tag == "command":
                    threads.append({t.name for t in set(threading.enumerate()) - others})
                    assert all(link._worker.jobs.empty() for link in links)
                return inner(*args, **kwargs)

            setattr(obj, name, call)

        d.cycle(0, 0.0)  # the start-up backlog
        spy(d.servo.link, "write", "command")
        spy(d.servo.link, "read_available", "acks")
        spy(d, "_sensed", "log fields")
        spy(d.log, "write", "log")
        for k in range(1, 4):
            order.clear()
            sensor.write(encode(PacketType.SENSOR, k, sensor_payload(np.zeros((10, 4)), 0.0, 10 * k)))
            select.select([d.sensors.link.fileno()], [], [], 1.0)
            time.sleep(0.01)  # the whole frame is there
            assert d.cycle(k, 0.01 * k)
            assert order == ["command", "log fields", "acks", "log", "view"], order
        assert threads[-1] == {"link-port"}  # the two links' helpers (both named after the role)
        commands, reader, give_up = 0, FramedReader(), time.monotonic() + 2.0
        while commands < 4 and time.monotonic() < give_up:  # the backlog cycle's and three frames'
            select.select([servo.fileno()], [], [], 0.1)
            commands += [p.type for p in reader.feed(servo.read())].count(PacketType.SERVO)
        assert commands == 4
