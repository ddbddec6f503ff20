"""Property tests of the two serial parsers over random, truncated, bit-flipped and interleaved
byte streams: they never raise, never accept a corrupted framed packet, lose no intact one,
mark repeated sequence numbers, and the AnySkin reader never accepts a mis-split frame."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from hardware.anyskin import TERMINATOR, AnySkinReader, encode_anyskin, plausible
from hardware.framed import FramedReader, PacketType, encode, parse_sensor, sensor_payload

CHIPS = 5
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# what an MLX90393 reports: zero or at least a fraction of its 0.15 uT step, never a denormal
field_uT = st.floats(-40_000, 40_000, width=32).filter(lambda v: v == 0.0 or abs(v) >= 1e-3)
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


@pytest.mark.slow
@SETTINGS
@given(st.lists(frame_values, min_size=3, max_size=6), garbage, st.lists(st.integers(0, 3000), max_size=10))
def test_anyskin_resynchronises_within_one_frame_after_garbage(frames, junk, cuts):
    assume(TERMINATOR not in junk)
    encoded = [encode_anyskin(f) for f in frames]  # a value's bytes may spell \r\n: no matter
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
    c = reader.counters
    assert len(got) == 2 and c.skipped_bytes == 2 * reader.frame_bytes  # both bad frames, counted
    assert c.rejected_values == 1 and c.misaligned == 2  # the second one met while realigning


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


@pytest.mark.slow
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


def test_anyskin_a_terminator_inside_a_float_after_a_dropped_byte_is_no_frame():
    """The issue's case: a byte lost, and the next frame holds \r\n inside a float; the old
    reader split there and returned a frame never sent while dropping the real one."""
    rng = np.random.default_rng(5)
    frames = []
    for _ in range(6):
        v = np.column_stack([rng.uniform(20, 30, CHIPS), rng.uniform(-3000, 3000, (CHIPS, 3))])
        frames.append(v.astype(np.float32))
    # a float whose low bytes are \r\n, in the last chip of frame 2
    frames[2][4, 3] = np.frombuffer(b"\r\n\x80\x44", "<f4")[0]
    encoded = [encode_anyskin(f) for f in frames]
    assert TERMINATOR in encoded[2][:-2]
    for drop in range(len(encoded[1]) - 2):
        damaged = encoded[1][:drop] + encoded[1][drop + 1 :]
        reader = AnySkinReader(CHIPS)
        got = reader.feed(encoded[0] + damaged + b"".join(encoded[2:]))
        sent = {f.astype(float).tobytes() for f in frames}
        assert all(g.tobytes() in sent for g in got), drop  # nothing that was never sent
        assert len(got) == 5, drop  # only the damaged frame is lost
        assert reader.counters.skipped_bytes == len(damaged)


def test_anyskin_rejects_denormals_and_counts_them():
    good = np.tile([25.0, 100.0, -50.0, 300.0], (CHIPS, 1))
    denormal = good.copy()
    denormal[3, 2] = 1e-40
    reader = AnySkinReader(CHIPS)
    got = reader.feed(b"".join(encode_anyskin(v) for v in (good, denormal, good)))
    assert len(got) == 2 and reader.counters.rejected_values == 1


def test_anyskin_terminators_alone_are_no_frames():
    reader = AnySkinReader(10)
    assert reader.feed(b"\r\n" * 200_000) == [] and reader.counters.frames == 0
    assert reader.counters.misaligned > 0 and len(reader.buffer) < reader.frame_bytes


@pytest.mark.slow
def test_anyskin_two_million_terminators_are_no_frames():
    assert AnySkinReader(10).feed(b"\r\n" * 2_000_000) == []


@SETTINGS
@given(st.lists(st.integers(0, 40), min_size=1, max_size=60))
def test_framed_only_new_sequence_numbers_are_fresh(seqs):
    """Duplicated, reordered and replayed packets come back marked not fresh."""
    reader = FramedReader()
    got = reader.feed(b"".join(encode(PacketType.SERVO, s, bytes(6)) for s in seqs))
    assert [p.seq for p in got] == seqs  # none lost
    highest, fresh = -1, []
    for s in seqs:
        fresh.append(s > highest)
        highest = max(highest, s)
    assert [p.fresh for p in got] == fresh
    c = reader.counters
    assert c.fresh == sum(fresh) and c.duplicates + c.stale == len(seqs) - sum(fresh)


@SETTINGS
@given(st.data())
def test_framed_loses_no_intact_packet(data):
    """Whatever damage lies between and inside packets, every intact one comes out. A last
    intact packet closes the stream: a packet whose own last bytes could begin another header
    is held until the bytes after it tell (`_inner_packet`), as the next frame does live."""
    stream, intact, truncated = bytearray(), [], []
    n_packets = data.draw(st.integers(1, 12), label="packets")
    for seq in range(n_packets):
        p = bytearray(encode(PacketType.SERVO, seq, data.draw(st.binary(min_size=6, max_size=6))))
        damage = data.draw(st.sampled_from(["none", "truncate", "flip", "garbage"]))
        if damage == "truncate":
            truncated.append((len(stream), bytes(p)))
            p = p[: data.draw(st.integers(1, len(p) - 1))]
        elif damage == "flip":
            p[data.draw(st.integers(0, len(p) - 1))] ^= 1 << data.draw(st.integers(0, 7))
        else:
            intact.append(seq)
        if damage == "garbage":
            p = bytearray(data.draw(st.sampled_from([b"\xa5", b"\xa5\x5a", b"\xa5\x5a\x02\x00"]))) + p
        stream += p
    stream += encode(PacketType.SERVO, n_packets, bytes(6))
    intact.append(n_packets)
    # not damage at all: the next bytes complete the cut packet (it is intact, the next is not)
    assume(all(stream[at : at + len(whole)] != whole for at, whole in truncated))
    got = FramedReader().feed(bytes(stream))
    assert [p.seq for p in got] == intact


def test_anyskin_a_flipped_bit_that_reads_plausibly_is_refused_by_the_temporal_check():
    """The issue's case: no checksum, so a flipped exponent bit that still reads as a
    plausible field (here +16 mT on one channel) was accepted. Each channel's change between
    frames is now bounded by the foot's physics at the frame rate; the flipped frame is refused
    and counted, the stream stays aligned, and every intact frame is kept. A bad reference
    (a frame off by just under the bound) costs at most one frame."""
    from hardware.anyskin import max_step
    from sensing.magnetometer import max_field_step_uT
    from sensing.sensing_config import FootSensingConfig

    bound = max_step(max_field_step_uT(FootSensingConfig(), 30_000.0, 100.0)[: 3 * CHIPS], 100.0)
    field = [np.tile(200.0 + 300.0 * np.sin(2 * k * 0.01), (CHIPS, 3)) for k in range(40)]
    frames = [np.column_stack([np.full(CHIPS, 25.0), f]).astype(np.float32).astype(float) for f in field]
    encoded = [bytearray(encode_anyskin(f)) for f in frames]
    chip, axis = 4, 0  # a channel whose bound is a few tens of uT (rear m5 x)
    flipped = bytearray(encoded[20])
    at = 16 * chip + 4 * (axis + 1) + 3  # the float's top byte: sign and exponent
    flipped[at] ^= 0x02  # the exponent: 16 times smaller
    value = np.frombuffer(bytes(flipped[at - 3 : at + 1]), "<f4")[0]
    flipped_values = np.frombuffer(bytes(flipped[:-2]), "<f4").astype(float).reshape(CHIPS, 4)
    assert plausible(flipped_values, 50_000.0, (-40.0, 125.0))
    assert abs(value - frames[20][chip, axis + 1]) > 5 * bound[chip, axis + 1]
    stream = b"".join(bytes(e) for e in [*encoded[:20], flipped, *encoded[21:]])
    unchecked = AnySkinReader(CHIPS).feed(stream)
    assert len(unchecked) == 40  # the value checks alone take it
    reader = AnySkinReader(CHIPS, max_step=bound)
    got = reader.feed(stream)
    assert len(got) == 39 and reader.counters.rejected_steps == 1 and reader.counters.resyncs == 0
    assert all(any(np.array_equal(g, f) for f in frames) for g in got)
    bad = frames[10].copy()
    bad[chip, axis + 1] += 0.9 * bound[chip, axis + 1]  # accepted: within one frame's bound
    stream = b"".join(encode_anyskin(f) for f in [*frames[:10], bad, *frames[11:]])
    reader = AnySkinReader(CHIPS, max_step=bound)
    got = reader.feed(stream)
    assert len(got) >= 38 and reader.counters.rejected_steps <= 1  # at most the frame after it
