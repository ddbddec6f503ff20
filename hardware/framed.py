"""The project's framed serial protocol (see hardware/PROTOCOL.md): every packet is

    0xA5 0x5A | type u8 | seq u16 LE | length u16 LE | payload | CRC-16/CCITT-FALSE u16 LE

with the CRC over type..payload (`binascii.crc_hqx`, init 0xFFFF). Types: SENSOR (u32 board
time ms, chips x float32 {t, x, y, z}, float32 ankle angle deg, NaN if the board has no
encoder), SERVO (float32 servo angle deg, u16 seq of the sensor frame it answers), ACK (u16
seq of the command, float32 angle applied).

`FramedReader.feed(bytes)` returns the packets whose CRC checks, never raises, and counts
skipped bytes, CRC failures, oversize lengths and sequence gaps (lost packets).
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

SYNC = b"\xa5\x5a"
HEADER = struct.Struct("<2sBHH")  # sync, type, seq, length
CRC = struct.Struct("<H")
MAX_PAYLOAD = 1024


class PacketType(IntEnum):
    SENSOR = 1
    SERVO = 2
    ACK = 3


@dataclass(frozen=True)
class Packet:
    type: PacketType
    seq: int
    payload: bytes


@dataclass
class FramedCounters:
    packets: int = 0
    crc_errors: int = 0
    bad_lengths: int = 0
    unknown_types: int = 0
    skipped_bytes: int = 0
    lost: int = 0  # sequence numbers skipped over, per type
    repeated: int = 0  # a sequence number at or before the last one (resend or restart)
    last_seq: dict[int, int] = field(default_factory=dict)


def crc16(data: bytes) -> int:
    return binascii.crc_hqx(data, 0xFFFF)


def encode(kind: PacketType, seq: int, payload: bytes) -> bytes:
    body = HEADER.pack(SYNC, int(kind), seq & 0xFFFF, len(payload))[2:] + payload
    return SYNC + body + CRC.pack(crc16(body))


class FramedReader:
    """Stream parser of the framed protocol (see module docstring)."""

    def __init__(self) -> None:
        self.buffer = bytearray()
        self.counters = FramedCounters()

    def feed(self, data: bytes) -> list[Packet]:
        self.buffer += data
        packets = []
        while True:
            start = self.buffer.find(SYNC)
            if start < 0:
                keep = 1 if self.buffer.endswith(SYNC[:1]) else 0
                self._skip(len(self.buffer) - keep)
                return packets
            self._skip(start)
            if len(self.buffer) < HEADER.size:
                return packets
            _, kind, seq, length = HEADER.unpack_from(self.buffer)
            if length > MAX_PAYLOAD:
                self.counters.bad_lengths += 1
                self._skip(1)
                continue
            total = HEADER.size + length + CRC.size
            if len(self.buffer) < total:
                return packets
            body = bytes(self.buffer[2 : HEADER.size + length])
            (crc,) = CRC.unpack_from(self.buffer, HEADER.size + length)
            if crc != crc16(body):
                self.counters.crc_errors += 1
                self._skip(1)
                continue
            if kind not in PacketType._value2member_map_:
                self.counters.unknown_types += 1
                self._skip(total)
                continue
            del self.buffer[:total]
            self._count(kind, seq)
            packets.append(Packet(PacketType(kind), seq, body[HEADER.size - 2 :]))

    def _skip(self, n: int) -> None:
        if n > 0:
            self.counters.skipped_bytes += n
            del self.buffer[:n]

    def _count(self, kind: int, seq: int) -> None:
        c = self.counters
        c.packets += 1
        if kind in c.last_seq:
            gap = (seq - c.last_seq[kind] - 1) & 0xFFFF
            if gap < 0x8000:
                c.lost += gap
            else:
                c.repeated += 1
        c.last_seq[kind] = seq


# ---- payloads ------------------------------------------------------------------------------


@dataclass(frozen=True)
class SensorFrame:
    time_ms: int
    values: np.ndarray  # (chips, 4): t degC, x, y, z uT
    ankle_deg: float  # NaN: no encoder on this board


def sensor_payload(values: np.ndarray, ankle_deg: float = float("nan"), time_ms: int = 0) -> bytes:
    return (
        struct.pack("<I", time_ms & 0xFFFFFFFF)
        + np.asarray(values, dtype="<f4").tobytes()
        + struct.pack("<f", ankle_deg)
    )


def parse_sensor(payload: bytes, chips: int) -> SensorFrame | None:
    """The frame, or None if the payload length is not this board's."""
    if len(payload) != 4 + 16 * chips + 4:
        return None
    (time_ms,) = struct.unpack_from("<I", payload)
    values = np.frombuffer(payload, dtype="<f4", count=4 * chips, offset=4).astype(float)
    (ankle,) = struct.unpack_from("<f", payload, 4 + 16 * chips)
    return SensorFrame(time_ms, values.reshape(chips, 4), float(ankle))


def servo_payload(angle_deg: float, sensor_seq: int = 0) -> bytes:
    return struct.pack("<fH", angle_deg, sensor_seq & 0xFFFF)


def parse_servo(payload: bytes) -> tuple[float, int] | None:
    """(servo angle deg, seq of the sensor frame it answers)."""
    return struct.unpack("<fH", payload) if len(payload) == 6 else None


def ack_payload(command_seq: int, applied_deg: float) -> bytes:
    return struct.pack("<Hf", command_seq & 0xFFFF, applied_deg)
