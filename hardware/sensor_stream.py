"""Sensor frames from a link in either protocol, as `SensorFrame`s in the pipeline's channel
order (chip_order applied), with every drop counted."""

from __future__ import annotations

import numpy as np

from hardware.anyskin import AnySkinReader, plausible
from hardware.config import SensorStreamConfig
from hardware.framed import FramedReader, PacketType, SensorFrame, parse_sensor
from hardware.link import SerialLink


class SensorStream:
    def __init__(self, link: SerialLink, cfg: SensorStreamConfig) -> None:
        self.link, self.cfg = link, cfg
        self.order = np.array(cfg.chip_order) if cfg.chip_order is not None else None
        self.bad_payloads = 0
        self.frames = 0
        self.last_seq = 0
        if cfg.protocol == "anyskin":
            self.reader: AnySkinReader | FramedReader = AnySkinReader(
                cfg.chips, cfg.max_field_uT, cfg.temperature_range_degC
            )
        else:
            self.reader = FramedReader()

    def poll(self) -> list[SensorFrame]:
        data = self.link.read_available()
        if not data:
            return []
        if isinstance(self.reader, AnySkinReader):
            frames = [SensorFrame(0, v, float("nan")) for v in self.reader.feed(data)]
        else:
            frames = []
            for packet in self.reader.feed(data):
                frame = (
                    parse_sensor(packet.payload, self.cfg.chips) if packet.type == PacketType.SENSOR else None
                )
                if frame is None or not plausible(
                    frame.values, self.cfg.max_field_uT, self.cfg.temperature_range_degC
                ):
                    self.bad_payloads += 1
                    continue
                self.last_seq = packet.seq
                frames.append(frame)
        self.frames += len(frames)
        if self.order is not None:
            frames = [SensorFrame(f.time_ms, f.values[self.order], f.ankle_deg) for f in frames]
        return frames

    def drops(self) -> dict[str, int]:
        c = self.reader.counters
        out = {"skipped_bytes": c.skipped_bytes, "bad_payloads": self.bad_payloads}
        if isinstance(self.reader, AnySkinReader):
            out.update(rejected_values=c.rejected_values, resyncs=c.resyncs)
        else:
            out.update(crc_errors=c.crc_errors, lost=c.lost, bad_lengths=c.bad_lengths)
        return out


def channels_of(frame: SensorFrame) -> np.ndarray:
    """The pipeline's 30 channels (m1_x .. m5_z of each module) from a frame's x, y, z."""
    return frame.values[:, 1:4].reshape(-1)
