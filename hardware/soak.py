"""`make soak` (python -m hardware.soak): a seeded soak of the serial decoders.

Framed protocol: a stream of intact SENSOR and SERVO packets with damage mixed in (cut at any
byte, bit-flipped, false headers, garbage with sync bytes, duplicated and replayed packets) goes
through `FramedReader` in random chunks and through the firmware's decoder (protocol.h, via
the g++ host test); every intact packet must come out, duplicates and replays marked not
fresh, nothing else accepted, and both decoders must agree packet for packet.
AnySkin: frames of a walk (the simulated foot's field) with bytes dropped, inserted, one bit
flipped, cut and garbage between them go through `AnySkinReader` with its temporal check; no
accepted frame may be one that was never sent (a mis-split), and the flipped frames it still
accepts (the accepted corruption: no checksum can refuse them) are counted with their error.
"""

from __future__ import annotations

import argparse
import math
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hardware.anyskin import AnySkinReader, encode_anyskin, max_step, plausible
from hardware.framed import SEQ_MODULUS, FramedReader, PacketType, encode, sensor_payload, servo_payload

HOST_TEST = Path(__file__).resolve().parent / "firmware" / "host_test.cpp"
SENSOR_CHIPS = 10
FRAMED_KINDS = ("servo", "sensor", "duplicate", "replay", "cut", "flip", "false_header", "garbage")
FRAMED_P = (0.35, 0.25, 0.05, 0.03, 0.10, 0.10, 0.05, 0.07)
ANYSKIN_KINDS = ("intact", "drop", "insert", "flip", "cut", "garbage")
ANYSKIN_P = (0.75, 0.08, 0.05, 0.04, 0.04, 0.04)


@dataclass
class FramedStream:
    """The bytes, and the packets (bytes, fresh) a lossless decoder returns, in order."""

    data: bytes
    expected: list[tuple[bytes, bool]]
    kinds: dict[str, int] = field(default_factory=dict)
    completed: int = 0  # cut packets whose missing bytes what follows supplies (returned whole)


def _values(rng: np.random.Generator, chips: int) -> np.ndarray:
    temperature = 25.0 if rng.random() < 0.5 else rng.uniform(15, 40)  # the emulator sends 25.0
    return np.column_stack(
        [np.full(chips, temperature), np.clip(rng.normal(0, 1500, (chips, 3)), -40_000, 40_000)]
    ).astype(np.float32)


def framed_stream(segments: int, rng: np.random.Generator) -> FramedStream:
    seqs = {PacketType.SERVO: 0, PacketType.SENSOR: 0}
    sent: list[bytes] = []  # intact packets so far, for duplicates and replays
    parts: list[bytes] = []
    expected: list[tuple[int, bytes, bool]] = []  # (part index, packet, fresh)
    cuts: list[tuple[int, bytes]] = []  # (part index, the whole packet)
    kinds = dict.fromkeys(FRAMED_KINDS, 0)
    for kind in rng.choice(len(FRAMED_KINDS), size=segments, p=FRAMED_P):
        name = FRAMED_KINDS[kind]
        kinds[name] += 1
        if name in ("duplicate", "replay") and len(sent) >= 3:
            copy = sent[-1] if name == "duplicate" else sent[-int(rng.integers(2, min(len(sent), 50)))]
            expected.append((len(parts), copy, False))
            parts.append(copy)
            continue
        if name == "false_header":
            length = 6 if rng.random() < 0.5 else 8 + 16 * SENSOR_CHIPS
            kind_byte = 2 if length == 6 else 1
            parts.append(b"\xa5\x5a" + bytes([kind_byte]) + rng.bytes(2) + length.to_bytes(2, "little"))
            continue
        if name == "garbage":
            junk = bytearray(rng.bytes(int(rng.integers(1, 64))))
            for at in rng.integers(0, len(junk), size=int(rng.integers(0, 3))):
                junk[at : at + 2] = b"\xa5\x5a"
            parts.append(bytes(junk))
            continue
        ptype = (
            PacketType.SENSOR
            if name == "sensor" or (name in ("cut", "flip") and rng.random() < 0.4)
            else PacketType.SERVO
        )
        seqs[ptype] = (seqs[ptype] + 1) % SEQ_MODULUS
        if ptype == PacketType.SENSOR:
            payload = sensor_payload(
                _values(rng, SENSOR_CHIPS), float(rng.uniform(-20, 20)), int(rng.integers(2**32))
            )
        else:
            payload = servo_payload(float(rng.uniform(-60, 60)), int(rng.integers(SEQ_MODULUS)))
        packet = encode(ptype, seqs[ptype], payload)
        if name == "cut":
            cuts.append((len(parts), packet))
            parts.append(packet[: int(rng.integers(1, len(packet)))])
        elif name == "flip":
            p = bytearray(packet)
            for bit in rng.choice(8 * len(p), size=int(rng.integers(1, 4)), replace=False):
                p[bit // 8] ^= 1 << (bit % 8)
            parts.append(bytes(p))
        else:
            sent.append(packet)
            expected.append((len(parts), packet, True))
            parts.append(packet)
    completed = _completed_cuts(parts, cuts, {index for index, _, _ in expected})
    expected += [(index, whole, True) for index, whole in completed]
    expected.sort(key=lambda e: e[0])
    return FramedStream(b"".join(parts), [(p, f) for _, p, f in expected], kinds, len(completed))


def _completed_cuts(
    parts: list[bytes], cuts: list[tuple[int, bytes]], genuine: set[int]
) -> list[tuple[int, bytes]]:
    """The cuts (part index, whole packet) that a lossless decoder returns whole: those whose
    missing bytes the following bytes happen to supply, unless a genuine packet (a part sent
    whole, with a good CRC) starts with both its sync bytes among them (that one wins; only
    its first sync byte there is shared by both)."""
    completed = []
    for index, whole in cuts:
        missing = len(whole) - len(parts[index])
        following, starts, at = b"", [], index + 1
        while len(following) < missing and at < len(parts):
            if at in genuine:
                starts.append(len(following))
            following += parts[at]
            at += 1
        if (parts[index] + following).startswith(whole) and not any(o + 2 <= missing for o in starts):
            completed.append((index, whole))
    return completed


def chunks(data: bytes, rng: np.random.Generator, largest: int = 4096) -> list[bytes]:
    """The stream as a serial port may deliver it: in pieces of random size."""
    cuts = np.cumsum(rng.integers(1, largest, size=len(data) // (largest // 2) + 2))
    cuts = cuts[cuts < len(data)]
    return [data[a:b] for a, b in zip([0, *cuts], [*cuts, len(data)])]


def match(decoded: list[tuple[bytes, bool]], expected: list[tuple[bytes, bool]]) -> dict[str, int]:
    """Lost (expected, not decoded), extra (decoded, never sent whole) and fresh-flag errors."""
    out = {"lost": 0, "extra": 0, "fresh_wrong": 0}
    i = 0
    for packet, fresh in decoded:
        j = i
        while j < len(expected) and expected[j][0] != packet:
            j += 1
        if j == len(expected):
            out["extra"] += 1
            continue
        out["lost"] += j - i
        out["fresh_wrong"] += int(expected[j][1] != fresh)
        i = j + 1
    out["lost"] += len(expected) - i
    return out


def firmware_decode(data: bytes, work: Path) -> list[tuple[int, int, bool]] | None:
    """protocol.h's decoder on the stream (None if g++ is missing)."""
    if shutil.which("g++") is None:
        return None
    binary = work / "host_test"
    subprocess.run(["g++", "-std=c++17", "-O2", "-o", str(binary), str(HOST_TEST)], check=True)
    out = subprocess.run([str(binary), "--soak"], input=data, capture_output=True, check=True).stdout
    return [(int(t), int(s), f == b"1") for t, s, f in (line.split(b":") for line in out.splitlines())]


def soak_framed(segments: int, seed: int) -> dict[str, int | str]:
    rng = np.random.default_rng(seed)
    stream = framed_stream(segments, rng)
    reader = FramedReader()
    packets = [p for part in chunks(stream.data, rng) for p in reader.feed(part)]
    decoded = [(encode(p.type, p.seq, p.payload), p.fresh) for p in packets]
    result: dict[str, int | str] = {
        "segments": segments,
        "bytes": len(stream.data),
        "intact": sum(f for _, f in stream.expected),
        "repeats": sum(not f for _, f in stream.expected),
        "cuts": stream.kinds["cut"],
        "completed_cuts": stream.completed,
        **match(decoded, stream.expected),
    }
    with tempfile.TemporaryDirectory() as work:
        firmware = firmware_decode(stream.data, Path(work))
    python = [(int(p.type), p.seq, p.fresh) for p in packets]
    result["firmware_agrees"] = "not run (no g++)" if firmware is None else str(firmware == python)
    return result


def walking_field(rng: np.random.Generator, strides: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """A walk's noise-free field (frames, 30 uT) at 100 Hz: the gait data's strides (heel
    strikes up to ~27 kN/s) through the simulated foot, and each channel's largest change
    between frames that the temporal check allows (`max_field_step_uT`)."""
    from agents.project_config import DEFAULT_PROJECT_YAML, load_config
    from envs.simulator import AnkleBatch
    from sensing.magnetometer import FootSensor, max_field_step_uT

    cfg = load_config(DEFAULT_PROJECT_YAML)
    batch = AnkleBatch(cfg, 1)
    forces = []
    for seed in rng.integers(2**31, size=strides):
        batch.reset(seeds=[int(seed)])
        n = int(batch.steps_in_stride[0])
        forces.append(np.column_stack([batch.force_rear_N[0, :n], batch.force_fore_N[0, :n]]))
    field = FootSensor(cfg.sensing.foot).true_field_uT(np.vstack(forces), hysteresis=False)
    rate_hz = cfg.integrator.control_rate_hz
    return field, max_field_step_uT(cfg.sensing.foot, 30_000.0, rate_hz)


NOISE_UT = 25.0  # a flip's error below this is within the read-out's own noise (z: 6 uT SD)


@dataclass
class AnySkinStream:
    """The bytes; the intact frames' payloads in order; every payload that is no mis-split
    (each frame's payload as the board made it, since damage near a terminator can leave it
    whole, and each frame-length window at a frame's place); and each flipped frame's payload
    with the one it was made from."""

    data: bytes
    intact: list[bytes]
    whole: set[bytes]
    flips: dict[bytes, bytes]


def anyskin_stream(segments: int, rng: np.random.Generator, chips: int) -> AnySkinStream:
    """Frames of a walk (the simulated foot's field with the read-out's noise, 25 degC slowly
    varying), with bytes dropped, inserted, one bit flipped, cut, and garbage between them."""
    path, _ = walking_field(rng)
    parts, intact, whole, flips, k = [], [], set(), {}, 0
    for kind in rng.choice(len(ANYSKIN_KINDS), size=segments, p=ANYSKIN_P):
        name = ANYSKIN_KINDS[kind]
        if name == "garbage":
            parts.append(rng.bytes(int(rng.integers(1, 40))))
            continue
        field = path[k % len(path), : 3 * chips] + rng.normal(0.0, 4.0, 3 * chips)
        temperature = 25.0 + 1.5 * np.sin(2 * np.pi * k / 30_000)
        k += 1
        xyz = (np.round(field / 2.4) * 2.4).reshape(chips, 3)  # whole LSBs
        values = np.column_stack([np.full(chips, temperature), xyz])
        frame = bytearray(encode_anyskin(values.reshape(chips, 4)))
        whole.add(bytes(frame[:-2]))
        if name == "intact":
            intact.append(bytes(frame[:-2]))
        elif name == "drop":
            for _ in range(int(rng.integers(1, 4))):
                del frame[int(rng.integers(len(frame)))]
        elif name == "insert":
            for _ in range(int(rng.integers(1, 4))):
                at = int(rng.integers(len(frame)))
                frame[at:at] = rng.bytes(1)
        elif name == "flip":
            original = bytes(frame[:-2])
            frame[int(rng.integers(len(frame) - 2))] ^= 1 << int(rng.integers(8))
            flips[bytes(frame[:-2])] = original
        else:
            frame = frame[: int(rng.integers(1, len(frame)))]
        if len(frame) == 16 * chips + 2 and frame.endswith(b"\r\n"):
            whole.add(bytes(frame[:-2]))
        parts.append(bytes(frame))
    whole.update(intact)
    return AnySkinStream(b"".join(parts), intact, whole, flips)


def soak_anyskin(segments: int, seed: int, chips: int = 10) -> dict[str, int | float]:
    rng = np.random.default_rng(seed + 1)
    stream = anyskin_stream(segments, rng, chips)
    _, field_step_uT = walking_field(np.random.default_rng(0), strides=1)
    reader = AnySkinReader(chips, max_step=max_step(field_step_uT[: 3 * chips], 100.0))
    got = [f.astype("<f4").tobytes() for part in chunks(stream.data, rng) for f in reader.feed(part)]
    mis_split = sum(g not in stream.whole for g in got)
    sent_intact = set(stream.intact)  # (a flipped frame accepted in place is neither lost nor a mis-split)
    lost = match([(g, True) for g in got if g in sent_intact], [(p, True) for p in stream.intact])["lost"]

    def error_uT(flipped: bytes) -> float:
        a, b = (np.frombuffer(x, "<f4").astype(float) for x in (flipped, stream.flips[flipped]))
        with np.errstate(invalid="ignore"):
            return float(np.nanmax(np.abs(a - b))) if np.isfinite(a).all() else math.inf

    changed = [f for f, o in stream.flips.items() if f != o]
    limits = (reader.max_field_uT, reader.temperature_range_degC)
    passing_values = [
        f for f in changed if plausible(np.frombuffer(f, "<f4").astype(float).reshape(chips, 4), *limits)
    ]
    accepted = [g for g in got if g in stream.flips and stream.flips[g] != g]
    c = reader.counters
    return {
        "segments": segments,
        "intact": len(stream.intact),
        "accepted": len(got),
        "mis_split_accepted": mis_split,
        "intact_lost": lost,
        "rejected_values": c.rejected_values,
        "rejected_steps": c.rejected_steps,
        "reanchored": c.reanchored,
        "misaligned": c.misaligned,
        "skipped_bytes": c.skipped_bytes,
        "bit_flips": len(changed),
        "flips_passing_value_checks": len(passing_values),
        "flips_max_error_passing_value_checks_uT": round(max(map(error_uT, passing_values), default=0.0), 1),
        "flips_accepted": len(accepted),
        "flips_accepted_over_25uT": sum(error_uT(f) > NOISE_UT for f in accepted),
        "accepted_corruption_rate": round(len(accepted) / max(len(got), 1), 6),
        "flips_max_error_accepted_uT": round(max(map(error_uT, accepted), default=0.0), 1),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hardware.soak", description=__doc__.splitlines()[0])
    parser.add_argument("--segments", type=int, default=1_000_000, help="segments per protocol")
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--only", choices=("framed", "anyskin"), default=None, help="one protocol")
    args = parser.parse_args(argv)
    if args.segments < 1:
        print(f"--segments={args.segments}: must be at least 1", file=sys.stderr)
        return 2
    ok = True
    if args.only in (None, "framed"):
        framed = soak_framed(args.segments, args.seed)
        print("framed:  " + ", ".join(f"{k} {v}" for k, v in framed.items()), flush=True)
        ok = (
            framed["lost"] == framed["extra"] == framed["fresh_wrong"] == 0
            and framed["firmware_agrees"] != "False"
        )
    if args.only in (None, "anyskin"):
        anyskin = soak_anyskin(args.segments, args.seed)
        print("anyskin: " + ", ".join(f"{k} {v}" for k, v in anyskin.items()), flush=True)
        ok = ok and anyskin["mis_split_accepted"] == 0
    print("soak passed" if ok else "soak FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
