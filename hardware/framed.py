"""The project's framed serial protocol (see hardware/PROTOCOL.md): every packet is

    0xA5 0x5A | type u8 | seq u16 LE | length u16 LE | payload | CRC-16/CCITT-FALSE u16 LE

with the CRC over type..payload (`binascii.crc_hqx`, init 0xFFFF). Types: SENSOR (u32 board
time ms, chips x float32 {t, x, y, z}, float32 ankle angle deg, NaN if the board has no
encoder), SERVO (float32 servo angle deg, u16 seq of the sensor frame it answers), ACK (u16
seq of the command, float32 angle applied), HELLO (host -> board: u32 nonce, u16 zero: start a
new count) and WELCOME (board -> host: u32 the HELLO's nonce, u16 the seq the new count follows).

`FramedReader.feed(bytes)` returns the packets whose CRC checks, never raises, and counts
every byte and packet it refused. It loses nothing: a header with an unknown type or a length
the type cannot have, or a candidate whose CRC fails, costs one byte, and the search resumes at
the next byte, so an intact packet inside a refused candidate is still found. Each type has
its own payload length (SERVO and ACK 6 bytes, SENSOR 8 + 16 per chip), so a false header
holds back at most one real packet. A packet's last byte, when it is 0xA5, is kept for the
search as the possible first sync byte of the next packet: a packet cut by its last byte
(0xA5, 1 in 256) is completed by the next packet's first byte, and both are returned.
Each packet says whether its sequence number is new
(`fresh`); duplicates and older numbers (replayed, reordered) are counted and must not count
as a sign of life.
"""

from __future__ import annotations

import binascii
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

SYNC = b"\xa5\x5a"
HEADER = struct.Struct("<2sBHH")  # sync, type, seq, length
CRC = struct.Struct("<H")
COMMAND_PAYLOAD_BYTES = 6  # SERVO, ACK, HELLO and WELCOME
MAX_CHIPS = 32  # sensor.chips_per_module (<= 16) x modules (<= 2)
# A seq 1..SEQ_WINDOW-1 ahead of the last fresh one is new. Small on purpose: a packet that
# passes the CRC by chance (about 1 in 65536 false candidates) has a random seq, and with a
# half-circle window it would make the next ~16000 real packets look old; a real gap this long
# trips the watchdog first, and the host then resynchronises with a handshake (HELLO, WELCOME).
SEQ_WINDOW = 1024


class PacketType(IntEnum):
    """The framed protocol's frame types (hardware/PROTOCOL.md)."""

    SENSOR = 1
    SERVO = 2
    ACK = 3
    HELLO = 4
    WELCOME = 5


def sensor_payload_bytes(chips: int) -> int:
    """u32 time, chips x 4 float32, float32 ankle angle."""
    return 8 + 16 * chips


def length_allowed(kind: int, length: int, sensor_chips: int | None = None) -> bool:
    """Whether a packet of this type can have this payload length (the header check)."""
    if kind in (PacketType.SERVO, PacketType.ACK, PacketType.HELLO, PacketType.WELCOME):
        return length == COMMAND_PAYLOAD_BYTES
    if kind == PacketType.SENSOR:
        if sensor_chips is not None:
            return length == sensor_payload_bytes(sensor_chips)
        chips, rest = divmod(length - 8, 16)
        return rest == 0 and 1 <= chips <= MAX_CHIPS
    return False


@dataclass(frozen=True)
class Packet:
    """A packet whose CRC checked; `fresh`: its seq is new for its type."""

    type: PacketType
    seq: int
    payload: bytes
    fresh: bool = True


@dataclass
class FramedCounters:
    """Everything a reader accepted and refused, by cause."""

    packets: int = 0  # CRC-good packets, fresh or not
    fresh: int = 0
    duplicates: int = 0  # the same seq as the last fresh packet of its type
    stale: int = 0  # a seq not 1..SEQ_WINDOW-1 ahead: older (replayed, reordered) or a jump
    crc_errors: int = 0
    overlapped: int = 0  # a good CRC refused: a packet with a good CRC starts inside it
    bad_lengths: int = 0
    unknown_types: int = 0
    skipped_bytes: int = 0
    lost: int = 0  # sequence numbers skipped over between fresh packets, per type
    new_counts: int = 0  # new counts taken from a handshake (`resync`)
    unvouched: int = 0  # new by seq, refused by `vouch` (a sensor frame's board time)
    last_seq: dict[int, int] = field(default_factory=dict)  # the last fresh seq per type


SEQ_MODULUS = 1 << 16  # a packet's seq is sent modulo this


def unwrap_seq(seq: np.ndarray) -> np.ndarray:
    """Sequence numbers in the order they were sent or logged, each lap of SEQ_MODULUS added
    back (a drop of more than half the modulus is a wrap), so they can be matched to a
    record that counts on."""
    seq = np.asarray(seq, dtype=np.int64)
    laps = np.concatenate([[0], np.cumsum(np.diff(seq) < -SEQ_MODULUS // 2)]) if seq.size else seq
    return seq + SEQ_MODULUS * laps


def crc16(data: bytes) -> int:
    return binascii.crc_hqx(data, 0xFFFF)


def encode(kind: PacketType, seq: int, payload: bytes) -> bytes:
    body = HEADER.pack(SYNC, int(kind), seq % SEQ_MODULUS, len(payload))[2:] + payload
    return SYNC + body + CRC.pack(crc16(body))


Vouch = Callable[[int, bytes], bool]  # (type, payload): whether a packet new by its seq is fresh


class FramedReader:
    """Stream parser of the framed protocol (see module docstring); `sensor_chips` fixes the
    one SENSOR length accepted (None: any chip count up to MAX_CHIPS). `vouch`, if given, is
    asked about every packet whose seq is new (the sensor stream's board-time check): one it
    refuses is not fresh and does not advance the count (`unvouched`)."""

    def __init__(self, sensor_chips: int | None = None, vouch: Vouch | None = None) -> None:
        self.sensor_chips = sensor_chips
        self.vouch = vouch
        self.buffer = bytearray()
        self._shared = 0  # 1: the buffer starts with the last byte of the packet returned before
        self.counters = FramedCounters()

    def resync(self, kind: PacketType, seq: int) -> None:
        """A new count for this type: the next fresh packet is 1..SEQ_WINDOW-1 after `seq`.
        Only a handshake's answer may call it (a WELCOME echoing this host's nonce): a silent
        link or a timeout never forgets the count, so nothing replayed after it is fresh."""
        self.counters.last_seq[int(kind)] = seq % SEQ_MODULUS
        self.counters.new_counts += 1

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
            if len(self.buffer) < 3:
                return packets
            kind = self.buffer[2]
            if kind not in PacketType._value2member_map_:
                self.counters.unknown_types += 1
                self._skip(1)
                continue
            if len(self.buffer) < HEADER.size:
                return packets
            _, _, seq, length = HEADER.unpack_from(self.buffer)
            if not length_allowed(kind, length, self.sensor_chips):
                self.counters.bad_lengths += 1
                self._skip(1)
                continue
            total = HEADER.size + length + CRC.size
            if len(self.buffer) < total:
                return packets
            if not self._crc_ok(0, length):
                self.counters.crc_errors += 1
                self._skip(1)
                continue
            inner = self._inner_packet(total)
            if inner is None:  # need more bytes to know
                return packets
            if inner:
                self.counters.overlapped += 1
                self._skip(1)
                continue
            body = bytes(self.buffer[2 : HEADER.size + length])
            # a last byte 0xA5 may also be the next packet's first sync byte (this packet was
            # cut by one byte, which that byte happened to replace): it stays for the search
            shared = int(self.buffer[total - 1] == SYNC[0])
            del self.buffer[: total - shared]
            self._shared = shared
            payload = body[HEADER.size - 2 :]
            packets.append(Packet(PacketType(kind), seq, payload, self._count(kind, seq, payload)))

    def _crc_ok(self, start: int, length: int) -> bool:
        end = start + HEADER.size + length
        return CRC.unpack_from(self.buffer, end)[0] == crc16(bytes(self.buffer[start + 2 : end]))

    def _inner_packet(self, total: int) -> bool | None:
        """Whether a packet with a good CRC starts inside the candidate of `total` bytes at the
        buffer's start (both sync bytes inside it); None: not known until more bytes come. A
        false header that passes the CRC by chance (1 in 65536) then yields to the real packet
        it covers; a real packet seldom holds a whole valid header, so it is seldom delayed."""
        at = self.buffer.find(SYNC, 1, total)
        while at >= 0:
            if len(self.buffer) < at + HEADER.size:
                return None
            _, kind, _, length = HEADER.unpack_from(self.buffer, at)
            if length_allowed(kind, length, self.sensor_chips):
                if len(self.buffer) < at + HEADER.size + length + CRC.size:
                    return None
                if self._crc_ok(at, length):
                    return True
            at = self.buffer.find(SYNC, at + 1, total)
        return False

    def _skip(self, n: int) -> None:
        if n > 0:
            self.counters.skipped_bytes += n - self._shared  # a packet's shared last byte: no loss
            self._shared = 0
            del self.buffer[:n]

    def _count(self, kind: int, seq: int, payload: bytes) -> bool:
        """Count the packet; True if its seq is new for its type (and `vouch` agrees)."""
        c = self.counters
        c.packets += 1
        ahead = (seq - c.last_seq[kind]) % SEQ_MODULUS if kind in c.last_seq else 1
        if ahead == 0:
            c.duplicates += 1
            return False
        if ahead >= SEQ_WINDOW:
            c.stale += 1
            return False
        if self.vouch is not None and not self.vouch(kind, payload):
            c.unvouched += 1
            return False
        c.lost += ahead - 1
        c.last_seq[kind] = seq
        c.fresh += 1
        return True


# ---- payloads ------------------------------------------------------------------------------


@dataclass(frozen=True)
class SensorFrame:
    """One sensor frame as the deployer uses it, from either protocol."""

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
    return struct.pack("<fH", angle_deg, sensor_seq % SEQ_MODULUS)


def parse_servo(payload: bytes) -> tuple[float, int] | None:
    """(servo angle deg, seq of the sensor frame it answers)."""
    return struct.unpack("<fH", payload) if len(payload) == 6 else None


def ack_payload(command_seq: int, applied_deg: float) -> bytes:
    return struct.pack("<Hf", command_seq % SEQ_MODULUS, applied_deg)


def hello_payload(nonce: int) -> bytes:
    """HELLO: the host's nonce (a fresh random u32 per handshake), then two zero bytes."""
    return struct.pack("<IH", nonce & 0xFFFFFFFF, 0)


def welcome_payload(nonce: int, seq: int) -> bytes:
    """WELCOME: the HELLO's nonce, and the seq the new count follows (the next is seq + 1)."""
    return struct.pack("<IH", nonce & 0xFFFFFFFF, seq % SEQ_MODULUS)


def parse_welcome(payload: bytes) -> tuple[int, int] | None:
    """(nonce, seq) of a WELCOME (or of a HELLO: nonce, 0)."""
    return struct.unpack("<IH", payload) if len(payload) == 6 else None
