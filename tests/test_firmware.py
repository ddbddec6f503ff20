"""The firmware's encoder and the Python one agree on the shared vectors (both sides)."""

from __future__ import annotations

import shutil
import subprocess

import pytest

from hardware.framed import FramedReader, PacketType
from hardware.vectors import VECTORS, vectors

FIRMWARE = VECTORS.parent


def test_python_encoder_reproduces_the_committed_vectors():
    committed = [line.split() for line in VECTORS.read_text().splitlines() if not line.startswith("#")]
    generated = [
        [kind, str(seq), payload.hex() or "-", packet.hex()] for kind, seq, payload, packet in vectors()
    ]
    assert committed == generated
    reader = FramedReader()
    packets = reader.feed(b"".join(bytes.fromhex(v[3]) for v in committed))
    assert [(p.type.name.lower(), p.seq) for p in packets] == [(v[0], int(v[1])) for v in committed]
    assert packets[0].type == PacketType.SENSOR and reader.counters.crc_errors == 0


@pytest.mark.skipif(shutil.which("g++") is None, reason="g++ is not installed")
def test_cpp_encoder_and_decoder_agree_with_the_vectors(tmp_path):
    binary = tmp_path / "host_test"
    subprocess.run(
        [
            "g++",
            "-std=c++17",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-o",
            str(binary),
            str(FIRMWARE / "host_test.cpp"),
        ],
        check=True,
    )
    result = subprocess.run([str(binary), str(VECTORS)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f"{len(vectors())} vectors checked, 0 failed"
