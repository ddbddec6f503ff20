"""Shared test vectors of the framed protocol (hardware/firmware/test_vectors.txt), checked by
the Python tests, by the firmware's host test (g++) and by the servo receiver running in
simavr, all against the same file.

Two kinds of line:
- `packet KIND SEQ PAYLOAD_HEX PACKET_HEX`: a packet both encoders must produce byte for byte;
- `stream NAME CHIPS STREAM_HEX DECODED`: a damaged byte stream and what a decoder must return
  (CHIPS: the SENSOR chip count it is told, `-` for any; DECODED: `type:seq:fresh` per packet,
  `-` for none). The expected packets come from how the stream was built (the intact packets
  in it), never from running a decoder.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hardware.framed import (
    SEQ_MODULUS,
    PacketType,
    ack_payload,
    crc16,
    encode,
    hello_payload,
    sensor_payload,
    servo_payload,
    welcome_payload,
)

VECTORS = Path(__file__).resolve().parent / "firmware" / "test_vectors.txt"
FALSE_HEADER = bytes.fromhex("a55a0200000004")  # SERVO, seq 0, length 1024: the case


@dataclass(frozen=True)
class StreamCase:
    """A damaged stream and the packets (type, seq, fresh) a lossless decoder returns."""

    name: str
    chips: int | None
    stream: bytes
    decoded: list[tuple[int, int, bool]]


def packets() -> list[tuple[str, int, bytes, bytes]]:
    """Deterministic packets: 5- and 10-chip sensor frames, servo commands, acks, edge seqs."""
    rng = np.random.default_rng(2026)
    cases: list[tuple[PacketType, int, bytes]] = []
    for chips, seq in ((5, 0), (10, 1), (10, 65535)):
        values = np.column_stack([rng.uniform(20, 35, chips), rng.uniform(-2000, 2000, (chips, 3))])
        cases.append(
            (PacketType.SENSOR, seq, sensor_payload(values, float(rng.uniform(-5, 20)), 123456 + seq))
        )
    cases.append((PacketType.SENSOR, 7, sensor_payload(np.zeros((5, 4)), float("nan"), 0)))
    for seq, angle in ((1, -60.0), (2, 0.0), (300, 59.75), (65535, 12.5)):
        cases.append((PacketType.SERVO, seq, servo_payload(angle, seq // 2)))
    cases.append((PacketType.ACK, 9, ack_payload(9, -12.25)))
    cases.append((PacketType.HELLO, 0, hello_payload(0xC0FFEE42)))
    cases.append((PacketType.WELCOME, 0, welcome_payload(0xC0FFEE42, 40000)))
    return [(kind.name.lower(), seq, payload, encode(kind, seq, payload)) for kind, seq, payload in cases]


def servo(seq: int, angle_deg: float = 10.0) -> bytes:
    return encode(PacketType.SERVO, seq, servo_payload(angle_deg, seq))


def _sensor(seq: int, chips: int, rng: np.random.Generator) -> bytes:
    values = np.column_stack([rng.uniform(20, 35, chips), rng.uniform(-2000, 2000, (chips, 3))])
    return encode(PacketType.SENSOR, seq, sensor_payload(values, 3.0, seq))


def _servo_run(seqs: list[int]) -> list[tuple[int, int, bool]]:
    return [(int(PacketType.SERVO), s, True) for s in seqs]


def _mixed(rng: np.random.Generator, base: int) -> StreamCase:
    """Servo packets with random damage between and inside them (truncated, bit-flipped,
    duplicated, garbage with sync bytes): the intact ones are the expected output."""
    stream, decoded = bytearray(), []
    for seq in range(1 + base, 61 + base):
        seq %= SEQ_MODULUS
        p = bytearray(servo(seq, float(rng.uniform(-60, 60))))
        damage = rng.integers(6)
        if damage == 1:
            p = p[: rng.integers(1, len(p))]
        elif damage == 2:
            p[rng.integers(len(p))] ^= 1 << int(rng.integers(8))
        else:
            decoded.append((int(PacketType.SERVO), seq, True))
            if damage == 3:  # sent twice: the copy is not fresh
                p = p + p
                decoded.append((int(PacketType.SERVO), seq, False))
        stream += p
        if rng.random() < 0.4:
            stream += [b"\xa5", b"\xa5\x5a", b"\xa5\x5a\x02", rng.bytes(5)][rng.integers(4)]
    return StreamCase("mixed_servo_damage", None, bytes(stream), decoded)


def _false_header_passing_crc(base: int) -> bytes:
    """A false SERVO header whose 15-byte candidate, made of it and the start of the real
    packet after it, passes the CRC by chance (found by search: about 1 in 65536)."""
    for angle in np.arange(0.0, 30.0, 0.5):
        real = servo((1 + base) % SEQ_MODULUS, float(angle))
        for seq in range(SEQ_MODULUS):
            header = bytes.fromhex("a55a02") + seq.to_bytes(2, "little") + bytes.fromhex("0600")
            candidate = header + real[:8]
            if crc16(candidate[2:13]) == int.from_bytes(candidate[13:15], "little"):
                return header + real
    raise RuntimeError("no false header found")  # pragma: no cover - the search always finds one


def _ending_in_sync_byte(seq: int) -> bytes:
    """A servo packet of this seq whose last byte (its CRC's high byte) is 0xA5: the first
    answered-frame seq in its payload that gives one."""
    packets = (encode(PacketType.SERVO, seq, servo_payload(10.0, k)) for k in range(SEQ_MODULUS))
    return next(p for p in packets if p[-1] == 0xA5)


def streams(base: int = 0) -> list[StreamCase]:
    """The damaged streams of the shared vectors (the issue's cases first), every servo seq
    `base` on (the vectors file has base 0; a board in a session is sent them on its count).
    Long on purpose: one case after another, each a few lines, read as a list of vectors."""

    def sv(seq: int, angle_deg: float = 10.0) -> bytes:
        return servo((seq + base) % SEQ_MODULUS, angle_deg)

    def run(seqs: list[int]) -> list[tuple[int, int, bool]]:
        return _servo_run([(s + base) % SEQ_MODULUS for s in seqs])

    rng = np.random.default_rng(13)
    servo_t, sensor_t = int(PacketType.SERVO), int(PacketType.SENSOR)
    s5 = [_sensor(k, 5, rng) for k in range(1, 5)]
    false_sensor = bytes.fromhex("a55a0100000802")  # SENSOR, length 520 (32 chips)
    return [
        StreamCase(
            "truncated_to_8_then_2_3_4",
            None,
            sv(1)[:8] + sv(2) + sv(3) + sv(4),
            run([2, 3, 4]),
        ),
        StreamCase(
            "false_header_then_100",
            None,
            FALSE_HEADER + b"".join(sv(k) for k in range(1, 101)),
            run(list(range(1, 101))),
        ),
        StreamCase(
            "false_header_right_length",
            None,
            bytes.fromhex("a55a0205000600") + b"".join(sv(k) for k in range(1, 6)),
            run([1, 2, 3, 4, 5]),
        ),
        StreamCase(
            "false_sensor_header_any_chips",
            None,
            false_sensor + b"".join(sv(k) for k in range(1, 41)),
            run(list(range(1, 41))),
        ),
        StreamCase(
            "false_sensor_header_5_chips",
            5,
            false_sensor + b"".join(sv(k) for k in range(1, 41)),
            run(list(range(1, 41))),
        ),
        StreamCase(
            "duplicated_and_replayed",
            None,
            b"".join(sv(k) for k in (1, 2, 2, 3, 1, 4, 3, 5)),
            [
                (servo_t, (s + base) % SEQ_MODULUS, f)
                for s, f in (
                    (1, True),
                    (2, True),
                    (2, False),
                    (3, True),
                    (1, False),
                    (4, True),
                    (3, False),
                    (5, True),
                )
            ],
        ),
        StreamCase(
            "bit_flip_costs_one",
            None,
            sv(1) + bytes([sv(2)[0]]) + bytes([sv(2)[1] ^ 4]) + sv(2)[2:] + sv(3),
            run([1, 3]),
        ),
        StreamCase(
            "seq_wraps",
            None,
            b"".join(sv(k) for k in (65534, 65535, 0, 1)),
            run([65534, 65535, 0, 1]),
        ),
        StreamCase(
            "sync_bytes_inside_payload",
            None,
            encode(PacketType.SERVO, (7 + base) % SEQ_MODULUS, bytes.fromhex("a55a02070006")) + sv(8),
            run([7, 8]),
        ),
        StreamCase(
            "empty_and_unknown_types",
            None,
            encode(PacketType.SERVO, (3 + base) % SEQ_MODULUS, b"") + encode(9, 4, bytes(6)) + sv(4),  # type: ignore[arg-type]
            run([4]),
        ),
        StreamCase(
            "sensor_truncated_then_more",
            5,
            s5[0][:40] + s5[1] + s5[2][:60] + s5[3],
            [(sensor_t, 2, True), (sensor_t, 4, True)],
        ),
        StreamCase("sensor_wrong_chip_count", 5, _sensor(1, 10, rng) + s5[1], [(sensor_t, 2, True)]),
        StreamCase(
            "false_header_passing_crc",
            None,
            _false_header_passing_crc(base) + b"".join(sv(k) for k in (2, 3)),
            run([1, 2, 3]),
        ),
        StreamCase(  # the next packet's first sync byte completes the cut one: both kept
            "cut_by_its_last_byte_0xa5",
            None,
            _ending_in_sync_byte((1 + base) % SEQ_MODULUS)[:-1] + sv(2) + sv(3),
            run([1, 2, 3]),
        ),
        _mixed(rng, base),
    ]


def write_vectors(path: Path = VECTORS) -> None:
    lines = [
        "# from hardware/vectors.py (python -m hardware.vectors); formats:",
        "# packet KIND SEQ PAYLOAD_HEX PACKET_HEX",
        "# stream NAME CHIPS(-: any) STREAM_HEX DECODED(type:seq:fresh,... or -)",
    ]
    lines += [
        f"packet {kind} {seq} {payload.hex()} {packet.hex()}" for kind, seq, payload, packet in packets()
    ]
    for case in streams():
        decoded = ",".join(f"{t}:{s}:{int(f)}" for t, s, f in case.decoded) or "-"
        chips = "-" if case.chips is None else str(case.chips)
        lines.append(f"stream {case.name} {chips} {case.stream.hex()} {decoded}")
    tmp = path.with_suffix(".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)


if __name__ == "__main__":
    write_vectors()
    print(f"wrote {VECTORS}")
