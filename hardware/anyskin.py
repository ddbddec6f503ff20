"""Reader of the AnySkin / ReSkin binary stream.

Per chip a 16-byte struct of four little-endian float32 {temperature degC, x, y, z uT}, then
"\\r\\n" after all chips; no header, counter or checksum. Alignment is all the reader has, so
it checks it three ways: the terminator exactly one frame length after the previous one, the
frame's length, and the plausibility of every value of every chip (finite, within the chip's
full scale and operating temperature, and not a denormal or tiny magnitude: a window shifted
by a byte or two puts mantissa bytes in an exponent, and `\\r\\n` bytes read as a float are
about 1e-32). When the expected place fails, it searches the following terminators for the
first window that is a plausible frame AND starts right after a terminator (anchored at both
ends), so a `\\r\\n` inside a float cannot split the stream wrongly while the real frame is
dropped, and a frame with a byte lost or added near its start (whose window still reads as
plausible, one mantissa byte off) is refused. The price: the first frame after garbage, or
after a cut frame, only anchors the next one.

Without a checksum a flipped bit inside a frame still reads as a plausible value (errors of
tens of mT passed). So each channel is also checked in time: given `max_step` (per chip and
value, the largest change one frame to the next a working foot can make: the field's, from the
dipole and lattice model at the fastest loading rate, `sensing.magnetometer.max_field_step_uT`;
the temperature's, TEMPERATURE_RATE_DEGC_PER_S), a frame whose change from the last accepted
one exceeds it, times the frames elapsed (counted from the bytes between them), is refused
(`rejected_steps`), staying aligned. A refused frame never becomes the reference, but two
consecutive refused frames that agree with each other are the stream having moved (the
reference was the bad one): the second is accepted (`reanchored`), so one bad reference costs
at most one frame. Everything refused is counted. It never raises on any input.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TERMINATOR = b"\r\n"
CHIP_BYTES = 16
SEARCH_BYTES = 1 << 16  # of the buffer screened per step of an alignment search
MIN_MAGNITUDE = 1e-6  # below this a non-zero value is no reading (MLX90393: >= 0.15 uT/LSB)
# The chips' die temperature cannot change faster (a foot, not a soldering iron); with two of
# the MLX90393's 1/45.2 degC steps it bounds the temperature's change between frames.
TEMPERATURE_RATE_DEGC_PER_S = 10.0
TEMPERATURE_LSB_DEGC = 1.0 / 45.2


def max_step(field_step_uT: np.ndarray, frame_rate_hz: float) -> np.ndarray:
    """The temporal check's bound per chip (chips, 4: t, x, y, z) from the field's per channel
    (chips * 3, `sensing.magnetometer.max_field_step_uT`) at the board's frame rate."""
    field = np.asarray(field_step_uT, dtype=float).reshape(-1, 3)
    t = TEMPERATURE_RATE_DEGC_PER_S / frame_rate_hz + 2.0 * TEMPERATURE_LSB_DEGC
    return np.column_stack([np.full(field.shape[0], t), field])


def plausible_mask(
    values: np.ndarray, max_field_uT: float, temperature_range_degC: tuple[float, float]
) -> np.ndarray:
    """For frames (..., chips, 4: t, x, y, z): True where a working MLX90393 can report the
    frame: finite, every field within full scale, every temperature within the chip's operating
    range, and no value a denormal or a tiny non-zero magnitude (what misaligned bytes decode
    to)."""
    lo, hi = temperature_range_degC
    magnitude = np.abs(values)
    t = values[..., 0]
    return (
        np.isfinite(values).all(axis=(-2, -1))
        & (magnitude[..., 1:] <= max_field_uT).all(axis=(-2, -1))
        & ((t >= lo) & (t <= hi)).all(axis=-1)
        & ((magnitude >= MIN_MAGNITUDE) | (values == 0.0)).all(axis=(-2, -1))
    )


def plausible(values: np.ndarray, max_field_uT: float, temperature_range_degC: tuple[float, float]) -> bool:
    """One frame (chips, 4): see `plausible_mask`."""
    return bool(plausible_mask(np.asarray(values), max_field_uT, temperature_range_degC))


@dataclass
class StreamCounters:
    """Everything a reader dropped, by cause."""

    frames: int = 0
    rejected_values: int = 0  # a frame in place (terminator where expected) but implausible
    misaligned: int = 0  # windows ending in a terminator refused while searching alignment
    skipped_bytes: int = 0
    resyncs: int = 0  # alignment searches begun
    rejected_steps: int = 0  # frames in place and plausible, but changed more than max_step allows
    reanchored: int = 0  # frames accepted as agreeing with the refused frame just before


class AnySkinReader:
    """`feed(bytes)` returns the complete, plausible frames as arrays (chips, 4): t, x, y, z."""

    def __init__(
        self,
        chips: int,
        max_field_uT: float = 50_000.0,
        temperature_range_degC: tuple[float, float] = (-40.0, 125.0),
        max_step: np.ndarray | None = None,
    ) -> None:
        self.chips = chips
        self.max_step = None if max_step is None else np.asarray(max_step, dtype=float).reshape(chips, 4)
        self.last: np.ndarray | None = None  # the last accepted frame
        self.refused: np.ndarray | None = None  # the frame just before, if the step check refused it
        self._since_bytes = 0  # bytes consumed since the last accepted frame ended
        self.payload_bytes = CHIP_BYTES * chips
        self.frame_bytes = self.payload_bytes + len(TERMINATOR)
        self.max_field_uT = max_field_uT
        self.temperature_range_degC = temperature_range_degC
        self.buffer = bytearray()
        self.synced = False
        # the two bytes before the buffer, which anchor a window; the stream's start counts as a
        # frame boundary (a window there must also end in a terminator one frame later)
        self._before = bytearray(TERMINATOR)
        self.counters = StreamCounters()
        self._format = "<" + "f" * (4 * chips)

    def feed(self, data: bytes) -> list[np.ndarray]:
        self.buffer += data
        frames: list[np.ndarray] = []
        p, n = self.payload_bytes, self.frame_bytes
        while len(self.buffer) >= n:
            if self.synced:
                if self.buffer[p:n] == TERMINATOR:
                    values = self._values(0)
                    if values is not None:
                        del self.buffer[:n]
                        self._before = TERMINATOR
                        self._take(values, frames)
                        continue
                    self.counters.rejected_values += 1
                self.synced = False
                self.counters.resyncs += 1
            if not self._search(frames):
                break
        return frames

    def _search(self, frames: list[np.ndarray]) -> bool:
        """Align on the first terminator whose window before it is a plausible frame (appended
        to frames); False: need more data. Windows are screened on their first chip at once
        (numpy), 64 KiB of the buffer at a time."""
        p, n = self.payload_bytes, self.frame_bytes
        while len(self.buffer) >= n:
            region = np.frombuffer(bytes(self.buffer[: max(SEARCH_BYTES, n)]), dtype=np.uint8)
            ends = np.flatnonzero((region[p:-1] == 13) & (region[p + 1 :] == 10)) + p
            first_chip = region[(ends - p)[:, None] + np.arange(CHIP_BYTES)].view("<f4")
            limits = (self.max_field_uT, self.temperature_range_degC)
            screened = plausible_mask(first_chip[:, None, :], *limits)
            for end in ends[screened]:
                values = self._values(int(end) - p) if self._anchored(int(end) - p) else None
                if values is not None:
                    self.counters.misaligned += int(np.count_nonzero(ends < end))
                    self._skip(int(end) - p)
                    del self.buffer[:n]
                    self._before = TERMINATOR
                    self._take(values, frames)
                    self.synced = True
                    return True
            self.counters.misaligned += len(ends)
            # a plausible window may still end in a terminator not yet seen: keep its start
            self._skip(len(region) - (n - 1))
            if len(region) < max(SEARCH_BYTES, n):
                return False
        return False

    def _anchored(self, start: int) -> bool:
        """Whether a terminator ends right before `start` (the previous frame's end)."""
        before = self.buffer[start - 2 : start] if start >= 2 else self._before + self.buffer[:start]
        return before[-2:] == TERMINATOR

    def _take(self, values: np.ndarray, frames: list[np.ndarray]) -> None:
        """An aligned, plausible frame: appended unless the temporal check refuses it."""
        self._since_bytes += self.frame_bytes
        if self.max_step is not None and self.last is not None:
            elapsed = max(1, round(self._since_bytes / self.frame_bytes))  # frames since the last
            if np.any(np.abs(values - self.last) > self.max_step * elapsed):
                agrees = self.refused is not None and np.all(np.abs(values - self.refused) <= self.max_step)
                if not agrees:
                    self.counters.rejected_steps += 1
                    self.refused = values
                    return
                self.counters.reanchored += 1
        self.counters.frames += 1
        self.last, self.refused, self._since_bytes = values, None, 0
        frames.append(values)

    def _skip(self, n: int) -> None:
        if n > 0:
            self._since_bytes += n
            self.counters.skipped_bytes += n
            self._before = (self._before + self.buffer[max(0, n - 2) : n])[-2:]
            del self.buffer[:n]

    def _values(self, start: int) -> np.ndarray | None:
        """The frame whose payload starts at `start` if it is plausible, else None."""
        raw = np.frombuffer(bytes(self.buffer[start : start + self.payload_bytes]), dtype="<f4")
        with np.errstate(invalid="ignore"):  # signalling NaNs in the bytes: refused below, silently
            values = raw.astype(float).reshape(self.chips, 4)
        if not plausible(values, self.max_field_uT, self.temperature_range_degC):
            return None
        return values


def encode_anyskin(values: np.ndarray) -> bytes:
    """One frame from (chips, 4) values t, x, y, z (what the board sends)."""
    flat = np.asarray(values, dtype="<f4").reshape(-1)
    return flat.tobytes() + TERMINATOR
