"""The firmware's protocol code and the Python one agree on the shared vectors (packets byte
for byte, damaged streams packet for packet), and the firmware builds for the Uno."""

from __future__ import annotations

import shutil
import subprocess

import pytest

from hardware.framed import FramedReader, PacketType
from hardware.vectors import FALSE_HEADER, VECTORS, packets, servo, streams

FIRMWARE = VECTORS.parent


def committed(tag: str) -> list[list[str]]:
    return [line.split()[1:] for line in VECTORS.read_text().splitlines() if line.startswith(tag + " ")]


def decode(stream: bytes, chips: int | None = None) -> list[tuple[int, int, bool]]:
    return [(int(p.type), p.seq, p.fresh) for p in FramedReader(chips).feed(stream)]


def test_python_encoder_reproduces_the_committed_vectors():
    rows = committed("packet")
    assert rows == [[kind, str(seq), payload.hex(), packet.hex()] for kind, seq, payload, packet in packets()]
    reader = FramedReader()
    got = reader.feed(b"".join(bytes.fromhex(v[3]) for v in rows))
    assert [(p.type.name.lower(), p.seq) for p in got] == [(v[0], int(v[1])) for v in rows]
    assert got[0].type == PacketType.SENSOR and reader.counters.crc_errors == 0


def test_python_decoder_returns_exactly_the_intact_packets_of_every_damaged_stream():
    rows = committed("stream")
    cases = streams()
    assert [row[0] for row in rows] == [c.name for c in cases]
    for (name, _chips, stream_hex, expected), case in zip(rows, cases):
        assert bytes.fromhex(stream_hex) == case.stream, name
        got = ",".join(f"{t}:{s}:{int(f)}" for t, s, f in decode(case.stream, case.chips)) or "-"
        assert got == expected, name


def test_the_issues_cases_by_hand():
    """Written out independently of vectors.py's expectations."""
    assert [s for _, s, _ in decode(servo(1)[:8] + servo(2) + servo(3) + servo(4))] == [2, 3, 4]
    stream = FALSE_HEADER + b"".join(servo(k) for k in range(1, 101))
    assert len(decode(stream)) == 100
    reader = FramedReader()
    got = reader.feed(b"".join(servo(k) for k in (5, 6, 6, 4, 7)))
    assert [p.fresh for p in got] == [True, True, False, False, True]
    assert (reader.counters.duplicates, reader.counters.stale, reader.counters.lost) == (1, 1, 0)
    assert [p.fresh for p in reader.feed(servo(1) + servo(2))] == [False, False]  # old: never forgotten
    reader.resync(PacketType.SERVO, 0)  # a handshake's new count (the sender restarted)
    assert [p.fresh for p in reader.feed(servo(1) + servo(2))] == [True, True]


def test_a_false_header_holds_back_at_most_one_real_packet():
    """A header with the one length a type can have delays the stream by less than a packet;
    any other length is refused at once (7 bytes)."""
    real = b"".join(servo(k) for k in range(1, 4))
    reader = FramedReader()
    assert [p.seq for p in reader.feed(bytes.fromhex("a55a0205000600") + real[:8])] == []
    assert [p.seq for p in reader.feed(real[8:15])] == [1]  # as soon as packet 1 is complete
    assert reader.counters.crc_errors == 1
    reader = FramedReader(sensor_chips=10)
    assert [p.seq for p in reader.feed(bytes.fromhex("a55a0100000802") + real[:15])] == [1]
    assert reader.counters.bad_lengths == 1


@pytest.mark.skipif(shutil.which("g++") is None, reason="g++ is not installed")
def test_cpp_encoder_and_decoder_agree_with_the_vectors(tmp_path):
    binary = tmp_path / "host_test"
    subprocess.run(
        [
            "g++",
            "-std=c++17",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-o",
            str(binary),
            str(FIRMWARE / "host_test.cpp"),
        ],
        check=True,
    )
    result = subprocess.run([str(binary), str(VECTORS)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f"{len(packets())} packets and {len(streams())} streams checked, 0 failed"
    # the issue's cases through the C++ decoder's streaming mode
    stream = (
        servo(1)[:8]
        + servo(2)
        + servo(3)
        + servo(4)
        + FALSE_HEADER
        + b"".join(servo(k) for k in range(5, 105))
    )
    out = subprocess.run([str(binary), "--soak"], input=stream, capture_output=True, check=True).stdout
    assert out.decode().split() == [f"2:{k}:1" for k in range(2, 105)]
