"""Reader of the AnySkin / ReSkin binary stream (DESIGN.md 8).

Per chip a 16-byte struct of four little-endian float32 {temperature degC, x, y, z uT}, then
"\r\n" after all chips; no header, counter or checksum. The reader keeps frame alignment by
requiring the terminator exactly one frame length after the previous one; when it is not
there, it skips to the next terminator that has a whole frame before it (resynchronising),
and counts the bytes it skipped. A frame whose values are not finite or outside the sensor's
range is rejected and counted. It never raises on any input.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

TERMINATOR = b"\r\n"
CHIP_BYTES = 16


def plausible(values: np.ndarray, max_field_uT: float, temperature_range_degC: tuple[float, float]) -> bool:
    """A frame (chips, 4: t, x, y, z) a working MLX90393 can report: finite, every field
    within full scale, every temperature within the chip's operating range."""
    lo, hi = temperature_range_degC
    return bool(
        np.isfinite(values).all()
        and (np.abs(values[:, 1:]) <= max_field_uT).all()
        and (values[:, 0] >= lo).all()
        and (values[:, 0] <= hi).all()
    )


@dataclass
class StreamCounters:
    """Everything a reader dropped, by cause."""

    frames: int = 0
    rejected_values: int = 0
    skipped_bytes: int = 0
    resyncs: int = 0


class AnySkinReader:
    """`feed(bytes)` returns the complete, valid frames as arrays (chips, 4): t, x, y, z."""

    def __init__(
        self,
        chips: int,
        max_field_uT: float = 50_000.0,
        temperature_range_degC: tuple[float, float] = (-40.0, 125.0),
    ) -> None:
        self.chips = chips
        self.frame_bytes = CHIP_BYTES * chips + len(TERMINATOR)
        self.max_field_uT = max_field_uT
        self.temperature_range_degC = temperature_range_degC
        self.buffer = bytearray()
        self.synced = False
        self.counters = StreamCounters()
        self._format = "<" + "f" * (4 * chips)

    def feed(self, data: bytes) -> list[np.ndarray]:
        self.buffer += data
        frames = []
        n = self.frame_bytes
        while len(self.buffer) >= n:
            if self.synced and self.buffer[n - 2 : n] == TERMINATOR:
                frame = self._decode(bytes(self.buffer[: n - 2]))
                del self.buffer[:n]
                if frame is not None:
                    frames.append(frame)
                continue
            if not self._resync():
                break
        return frames

    def _resync(self) -> bool:
        """Align on the first terminator with a whole frame before it; False: need more data."""
        n = self.frame_bytes
        start = n - 2 if not self.synced else n - 1  # a synced miss must move on
        pos = self.buffer.find(TERMINATOR, start)
        if pos < 0:
            keep = n - 1  # a terminator may still arrive right after what we hold
            drop = max(0, len(self.buffer) - keep)
            self.counters.skipped_bytes += drop
            del self.buffer[:drop]
            self.synced = False
            return False
        drop = pos + 2 - n
        if self.synced or drop:
            self.counters.resyncs += 1
        self.counters.skipped_bytes += drop
        del self.buffer[:drop]
        self.synced = True
        return True

    def _decode(self, payload: bytes) -> np.ndarray | None:
        values = np.array(struct.unpack(self._format, payload)).reshape(self.chips, 4)
        if not plausible(values, self.max_field_uT, self.temperature_range_degC):
            self.counters.rejected_values += 1
            return None
        self.counters.frames += 1
        return values


def encode_anyskin(values: np.ndarray) -> bytes:
    """One frame from (chips, 4) values t, x, y, z (what the board sends)."""
    flat = np.asarray(values, dtype="<f4").reshape(-1)
    return flat.tobytes() + TERMINATOR
