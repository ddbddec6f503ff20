"""Sensor frames from a link in either protocol, as `SensorFrame`s in the pipeline's channel
order (chip_order applied), with every drop counted.

Only fresh frames come out: a framed packet whose sequence number is not new (a duplicate, a
replay, a reordering), or whose board time does not advance or lies outside the window of the
host's clock (`board_clock.BoardClock`), is counted and ignored, so it can neither steer the
controller nor feed the watchdog. Neither a stall nor a reconnection forgets the count: only a
handshake does. When frames keep coming that are not fresh while the stream is stalled (the
board restarted, counting from 0 on a new clock, or a gap longer than the sequence window), and
on every new connection, the host sends HELLO with a fresh random nonce; the board's WELCOME
echoing it gives the new count (`FramedReader.resync`) and the clock anchors on the next frame.
A WELCOME with any other nonce (replayed) is counted and ignored. AnySkin frames carry no
sequence number or time, so every valid one counts as fresh.

Whatever waits in a port when it is (re)opened is start-up backlog: frames queued while no
one read them, now stale. It is parsed (so the stream is aligned), counted as backlog and not
acted on; the drop counters of the run start after it.
"""

from __future__ import annotations

import dataclasses
import math
import secrets
import struct

import numpy as np

from hardware.anyskin import AnySkinReader, max_step, plausible
from hardware.board_clock import BoardClock
from hardware.framed import (
    FramedReader,
    PacketType,
    SensorFrame,
    encode,
    hello_payload,
    parse_sensor,
    parse_welcome,
)
from hardware.hardware_config import SensorStreamConfig
from hardware.link import SerialLink

# Reader counters that are not drops.
_NOT_DROPS = ("packets", "fresh", "frames", "new_counts", "reanchored")
# Frames refused in a row while stalled before the host asks for a new count (HELLO), and the
# least time between two HELLOs.
REFUSED_BEFORE_HELLO = 3
HELLO_INTERVAL_S = 0.1


class SensorStream:
    """Reads and decodes one sensing board's stream; `poll()` returns the fresh frames."""

    def __init__(
        self,
        link: SerialLink,
        cfg: SensorStreamConfig,
        window_s: float = 0.05,
        field_step_uT: np.ndarray | None = None,
    ) -> None:
        """`field_step_uT`: each channel's largest change between frames in the pipeline's
        order (`sensing.magnetometer.max_field_step_uT`), for the AnySkin temporal check."""
        self.link, self.cfg = link, cfg
        self.clock = BoardClock(window_s)
        self.now_s = 0.0  # the host time of the poll being decoded (the clock's reference)
        self.refused_in_row = 0  # CRC-good sensor frames not fresh since the last fresh one
        self.nonce: int | None = None  # the outstanding HELLO's
        self.hello_s = -math.inf
        self.hellos = 0
        self.foreign_welcomes = 0  # WELCOMEs echoing no outstanding nonce (replayed or stray)
        self.order = np.array(cfg.chip_order) if cfg.chip_order is not None else None
        self.bad_payloads = 0
        self.frames = 0  # fresh frames delivered
        self.backlog_frames = 0
        self.backlog_bytes = 0
        self.last_seq = 0
        self._seen_opens = 0
        self._baseline: dict[str, int] | None = None  # drop counters after the first backlog
        if cfg.protocol == "anyskin":
            bound = None
            if field_step_uT is not None:
                bound = max_step(field_step_uT, cfg.frame_rate_hz)
                if self.order is not None:  # stream chip order[j] is the pipeline's chip j
                    bound[self.order] = bound.copy()
            self.reader: AnySkinReader | FramedReader = AnySkinReader(
                cfg.chips, cfg.max_field_uT, cfg.temperature_range_degC, bound
            )
        else:
            self.reader = FramedReader(cfg.chips, self._vouch)

    def _vouch(self, kind: int, payload: bytes) -> bool:
        """The board-time check of a sensor frame new by its seq (other types: as they are)."""
        if kind != PacketType.SENSOR or len(payload) < 4:
            return True
        return self.clock.fresh(struct.unpack_from("<I", payload)[0], self.now_s)

    def _welcome(self, payload: bytes) -> None:
        parsed = parse_welcome(payload)
        if parsed is None or self.nonce is None or parsed[0] != self.nonce:
            self.foreign_welcomes += 1
            return
        self.reader.resync(PacketType.SENSOR, parsed[1])
        self.clock.reset()
        self.nonce, self.refused_in_row = None, 0

    def hello(self, now_s: float) -> None:
        """Ask the board for a new count (at most every HELLO_INTERVAL_S)."""
        if isinstance(self.reader, AnySkinReader) or now_s - self.hello_s < HELLO_INTERVAL_S:
            return
        self.nonce, self.hello_s = secrets.randbits(32), now_s
        self.hellos += 1
        self.link.write(encode(PacketType.HELLO, 0, hello_payload(self.nonce)))

    def _decode(self, data: bytes) -> list[SensorFrame]:
        if isinstance(self.reader, AnySkinReader):
            return [SensorFrame(0, v, float("nan")) for v in self.reader.feed(data)]
        frames = []
        for packet in self.reader.feed(data):
            if packet.type == PacketType.WELCOME:
                self._welcome(packet.payload)
            if packet.type != PacketType.SENSOR:
                continue
            if not packet.fresh:  # counted by the reader (duplicates, stale, unvouched)
                self.refused_in_row += 1
                continue
            self.refused_in_row = 0
            frame = parse_sensor(packet.payload, self.cfg.chips)
            if frame is None or not plausible(
                frame.values, self.cfg.max_field_uT, self.cfg.temperature_range_degC
            ):
                self.bad_payloads += 1
                continue
            self.last_seq = packet.seq
            frames.append(frame)
        return frames

    def poll(self, now_s: float, stalled: bool = False) -> list[SensorFrame]:
        """The fresh frames that arrived since the last poll (oldest first), read at host time
        `now_s`; `stalled`: no fresh frame for the watchdog's time (refused frames then ask
        for a handshake). Never waits."""
        self.now_s = now_s
        data = self.link.read_available()
        if self.link.opens != self._seen_opens:  # a fresh connection: what waits is backlog
            self._seen_opens = self.link.opens
            self.hello(now_s)  # the board may have been reset by the connection (an Uno is)
            self.backlog_bytes += len(data)
            self.backlog_frames += len(self._decode(data))
            self.clock.reset()  # the backlog's board times say nothing of the host's clock now
            self.refused_in_row = 0
            if self._baseline is None:
                self._baseline = self._drop_counts()
            return []
        if not data:
            return []
        frames = self._decode(data)
        if stalled and self.refused_in_row >= REFUSED_BEFORE_HELLO:
            self.hello(now_s)
        self.frames += len(frames)
        if self.order is not None:
            frames = [SensorFrame(f.time_ms, f.values[self.order], f.ankle_deg) for f in frames]
        return frames

    def _drop_counts(self) -> dict[str, int]:
        counts = {
            k: v
            for k, v in dataclasses.asdict(self.reader.counters).items()
            if isinstance(v, int) and k not in _NOT_DROPS
        }
        counts["bad_payloads"] = self.bad_payloads
        if isinstance(self.reader, FramedReader):
            counts["time_behind"], counts["time_outside_window"] = self.clock.behind, self.clock.outside
            counts["foreign_welcomes"] = self.foreign_welcomes
        return counts

    def drops(self) -> dict[str, int]:
        """What was dropped during the run, by cause (the start-up backlog excluded)."""
        base = self._baseline or {}
        return {k: v - base.get(k, 0) for k, v in self._drop_counts().items()}

    def startup_drops(self) -> dict[str, int]:
        """What the start-up backlog cost (parsing it from mid-stream), by cause."""
        return {k: v for k, v in (self._baseline or {}).items() if v}


def channels_of(frame: SensorFrame) -> np.ndarray:
    """The pipeline's 30 channels (m1_x .. m5_z of each module) from a frame's x, y, z."""
    return frame.values[:, 1:4].reshape(-1)
