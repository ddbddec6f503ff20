"""Sensor frames from a link in either protocol, as `SensorFrame`s in the pipeline's channel
order (chip_order applied), with every drop counted.

Only fresh frames come out: a framed packet whose sequence number is not new (a duplicate, a
replay, a reordering) is counted and ignored, so it can neither steer the controller nor feed
the watchdog. AnySkin frames carry no sequence number, so every valid one counts as fresh.

Whatever waits in a port when it is (re)opened is start-up backlog: frames queued while no
one read them, now stale. It is parsed (so the stream is aligned), counted as backlog and not
acted on; the drop counters of the run start after it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from hardware.anyskin import AnySkinReader, plausible
from hardware.framed import FramedReader, PacketType, SensorFrame, parse_sensor
from hardware.hardware_config import SensorStreamConfig
from hardware.link import SerialLink

# Reader counters that are not drops.
_NOT_DROPS = ("packets", "fresh", "frames", "restarts")


class SensorStream:
    """Reads and decodes one sensing board's stream; `poll()` returns the fresh frames."""

    def __init__(self, link: SerialLink, cfg: SensorStreamConfig) -> None:
        self.link, self.cfg = link, cfg
        self.order = np.array(cfg.chip_order) if cfg.chip_order is not None else None
        self.bad_payloads = 0
        self.frames = 0  # fresh frames delivered
        self.backlog_frames = 0
        self.backlog_bytes = 0
        self.last_seq = 0
        self._seen_opens = 0
        self._baseline: dict[str, int] | None = None  # drop counters after the first backlog
        if cfg.protocol == "anyskin":
            self.reader: AnySkinReader | FramedReader = AnySkinReader(
                cfg.chips, cfg.max_field_uT, cfg.temperature_range_degC
            )
        else:
            self.reader = FramedReader(cfg.chips)

    def _decode(self, data: bytes) -> list[SensorFrame]:
        if isinstance(self.reader, AnySkinReader):
            return [SensorFrame(0, v, float("nan")) for v in self.reader.feed(data)]
        frames = []
        for packet in self.reader.feed(data):
            if packet.type != PacketType.SENSOR or not packet.fresh:
                continue  # counted by the reader (duplicates, stale)
            frame = parse_sensor(packet.payload, self.cfg.chips)
            if frame is None or not plausible(
                frame.values, self.cfg.max_field_uT, self.cfg.temperature_range_degC
            ):
                self.bad_payloads += 1
                continue
            self.last_seq = packet.seq
            frames.append(frame)
        return frames

    def poll(self) -> list[SensorFrame]:
        """The fresh frames that arrived since the last poll (oldest first); never waits."""
        data = self.link.read_available()
        if self.link.opens != self._seen_opens:  # a fresh connection: what waits is backlog
            self._seen_opens = self.link.opens
            self.forget_sequence()
            self.backlog_bytes += len(data)
            self.backlog_frames += len(self._decode(data))
            if self._baseline is None:
                self._baseline = self._drop_counts()
            return []
        if not data:
            return []
        frames = self._decode(data)
        self.frames += len(frames)
        if self.order is not None:
            frames = [SensorFrame(f.time_ms, f.values[self.order], f.ankle_deg) for f in frames]
        return frames

    def forget_sequence(self) -> None:
        """Accept the next frame whatever its seq (the board may have restarted)."""
        if isinstance(self.reader, FramedReader):
            self.reader.forget_sequence()

    def _drop_counts(self) -> dict[str, int]:
        counts = {
            k: v
            for k, v in dataclasses.asdict(self.reader.counters).items()
            if isinstance(v, int) and k not in _NOT_DROPS
        }
        counts["bad_payloads"] = self.bad_payloads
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
