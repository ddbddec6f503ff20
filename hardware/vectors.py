"""Shared test vectors of the framed protocol (hardware/firmware/test_vectors.txt): the
Python encoder writes them, and both the Python tests and the firmware's host test (g++)
check their encoders against the same file."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hardware.framed import PacketType, ack_payload, encode, sensor_payload, servo_payload

VECTORS = Path(__file__).resolve().parent / "firmware" / "test_vectors.txt"


def vectors() -> list[tuple[str, int, bytes, bytes]]:
    """Deterministic cases: 5- and 10-chip sensor frames, servo commands, acks, edge seqs."""
    rng = np.random.default_rng(2026)
    cases: list[tuple[PacketType, int, bytes]] = []
    for chips, seq in ((5, 0), (10, 1), (10, 65535)):
        values = np.column_stack([rng.uniform(20, 35, chips), rng.uniform(-2000, 2000, (chips, 3))])
        cases.append(
            (PacketType.SENSOR, seq, sensor_payload(values, float(rng.uniform(-5, 20)), 123456 + seq))
        )
    cases.append((PacketType.SENSOR, 7, sensor_payload(np.zeros((5, 4)), float("nan"), 0)))
    for seq, angle in ((1, -60.0), (2, 0.0), (300, 59.75), (65535, 12.5)):
        cases.append((PacketType.SERVO, seq, servo_payload(angle, seq // 2)))
    cases += [(PacketType.ACK, 9, ack_payload(9, -12.25)), (PacketType.SERVO, 3, b"")]
    return [(kind.name.lower(), seq, payload, encode(kind, seq, payload)) for kind, seq, payload in cases]


def write_vectors(path: Path = VECTORS) -> None:
    lines = ["# kind seq payload_hex packet_hex (payload '-' when empty); from hardware/vectors.py"]
    lines += [
        f"{kind} {seq} {payload.hex() or '-'} {packet.hex()}" for kind, seq, payload, packet in vectors()
    ]
    path.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    write_vectors()
    print(f"wrote {VECTORS}")
