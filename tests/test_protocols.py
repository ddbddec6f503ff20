"""Property tests of the two serial parsers over random, truncated, bit-flipped and interleaved
byte streams: they never raise, never accept a corrupted framed packet, and resynchronise
within one frame after garbage."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from hardware.anyskin import TERMINATOR, AnySkinReader, encode_anyskin
from hardware.framed import FramedReader, PacketType, encode, parse_sensor, sensor_payload

CHIPS = 5
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

field_uT = st.floats(-40_000, 40_000, width=32)
chip = st.tuples(st.floats(10, 40, width=32), field_uT, field_uT, field_uT)
frame_values = st.lists(chip, min_size=CHIPS, max_size=CHIPS).map(np.array)
garbage = st.binary(min_size=1, max_size=300)


def chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    """The stream as a serial port may deliver it: in arbitrary pieces."""
    points = sorted({c % (len(data) + 1) for c in cuts})
    return [data[a:b] for a, b in zip([0, *points], [*points, len(data)])]


def feed_all(reader, parts: list[bytes]) -> list:  # noqa: ANN001
    out = []
    for part in parts:
        out += reader.feed(part)
    return out


@SETTINGS
@given(st.binary(max_size=2000), st.lists(st.integers(0, 4000), max_size=20))
def test_parsers_never_raise_on_any_bytes(data, cuts):
    for reader in (AnySkinReader(CHIPS), FramedReader()):
        feed_all(reader, chunks(data, cuts))


@SETTINGS
@given(st.lists(frame_values, min_size=3, max_size=6), garbage, st.lists(st.integers(0, 3000), max_size=10))
def test_anyskin_resynchronises_within_one_frame_after_garbage(frames, junk, cuts):
    assume(TERMINATOR not in junk)
    encoded = [encode_anyskin(f) for f in frames]
    assume(all(TERMINATOR not in e[:-2] for e in encoded))  # a value's bytes can spell \r\n
    reader = AnySkinReader(CHIPS)
    got = feed_all(reader, chunks(junk + b"".join(encoded), cuts))
    expected = [f.astype(np.float32).astype(float) for f in frames]
    assert len(got) >= len(frames) - 1  # at most the frame the garbage ran into is lost
    for a, b in zip(got[::-1], expected[::-1]):
        np.testing.assert_array_equal(a, b)


def test_anyskin_rejects_out_of_range_and_non_finite_frames_and_counts_them():
    good = np.tile([25.0, 100.0, -50.0, 300.0], (CHIPS, 1))
    bad_nan, bad_big = good.copy(), good.copy()
    bad_nan[2, 1] = np.nan
    bad_big[0, 3] = 60_000.0
    reader = AnySkinReader(CHIPS)
    got = reader.feed(b"".join(encode_anyskin(v) for v in (good, bad_nan, bad_big, good)))
    assert len(got) == 2 and reader.counters.rejected_values == 2


def packet(seq: int, values: np.ndarray) -> bytes:
    return encode(PacketType.SENSOR, seq, sensor_payload(values, 5.0, time_ms=7))


@SETTINGS
@given(st.lists(frame_values, min_size=2, max_size=5), st.data())
def test_framed_never_accepts_a_corrupted_packet(frames, data):
    packets = [packet(k, f) for k, f in enumerate(frames)]
    stream = bytearray()
    corrupted = set()
    for k, p in enumerate(packets):
        original, p = p, bytearray(p)
        if data.draw(st.booleans(), label=f"corrupt {k}"):
            bits = data.draw(st.sets(st.integers(0, 8 * len(p) - 1), min_size=1, max_size=3))
            for bit in bits:  # distinct bits: flipping one twice would undo it
                p[bit // 8] ^= 1 << (bit % 8)
        if data.draw(st.booleans(), label=f"truncate {k}"):
            p = p[: data.draw(st.integers(0, len(p) - 1))]
        if bytes(p) != original:
            corrupted.add(k)
        stream += p
        stream += data.draw(st.binary(max_size=40), label="interleaved garbage")
    reader = FramedReader()
    got = reader.feed(bytes(stream))
    sent = {bytes(packets[k]) for k in range(len(packets)) if k not in corrupted}
    for pkt in got:
        assert encode(pkt.type, pkt.seq, pkt.payload) in sent
    assert reader.counters.packets == len(got)


@SETTINGS
@given(st.lists(frame_values, min_size=3, max_size=6), garbage, st.lists(st.integers(0, 3000), max_size=10))
def test_framed_resynchronises_after_garbage_and_counts_lost_packets(frames, junk, cuts):
    packets = [packet(k, f) for k, f in enumerate(frames)]
    del packets[1]  # lost on the way
    reader = FramedReader()
    got = feed_all(reader, chunks(junk + b"".join(packets), cuts))
    assert [p.seq for p in got] == [0, *range(2, len(frames))]  # nothing lost to the garbage
    assert reader.counters.lost == 1
    frame = parse_sensor(got[-1].payload, CHIPS)
    np.testing.assert_array_equal(frame.values, frames[-1].astype(np.float32).astype(float))
    assert frame.ankle_deg == 5.0 and frame.time_ms == 7
