"""Supervision of the servo board's link: the reset handshake, the commands' numbering, the
acknowledgements, and an honest count of what was written.

The board applies a command only when its seq continues the count of its session, and a
session starts only with a handshake (hardware/PROTOCOL.md): the host sends HELLO with a fresh
random nonce, the board answers WELCOME with that nonce and the seq base it chose, and the
host numbers its next commands base + 1, base + 2, ... The board keeps its count through its
command timeout, so a command replayed after a pause is stale there, and a restarted host is
heard only through a new handshake. `handshake()` runs one before the loop (bounded by
`link.handshake_timeout_s`); during the run, when written commands go unacknowledged for
`link.ack_timeout_s` (the board restarted and has no session, or lost more than a sequence
window of commands), `poll()` sends HELLO again and the next WELCOME renumbers the commands.
A WELCOME echoing no outstanding nonce (replayed) changes nothing.
"""

from __future__ import annotations

import math
import secrets
import time
from collections.abc import Callable

from hardware.framed import FramedReader, PacketType, encode, hello_payload, parse_welcome, servo_payload
from hardware.hardware_config import LinkConfig
from hardware.link import LinkError, SerialLink

HELLO_RETRY_S = 0.1  # between HELLOs of the start-up handshake


class ServoChannel:
    """Commands out, ACKs and WELCOMEs in, on one servo link (see module docstring)."""

    def __init__(self, link: SerialLink, cfg: LinkConfig, dry_run: bool = False) -> None:
        self.link, self.cfg, self.dry_run = link, cfg, dry_run
        self.reader = FramedReader()
        self.seq = 0  # the last command's seq
        self.written = 0  # commands the link took
        self.write_failures = 0  # commands the link refused (port away, write timed out)
        self.acks = 0
        self.handshakes = 0  # WELCOMEs that started a count
        self.hellos = 0
        self.foreign_welcomes = 0
        self.nonce: int | None = None  # the outstanding HELLO's
        self._hello_s = -math.inf
        self._unacked_since_s: float | None = None  # the first command written since the last ACK

    def _hello(self, now_s: float) -> None:
        self.nonce, self._hello_s = secrets.randbits(32), now_s
        self.hellos += 1
        self.link.write(encode(PacketType.HELLO, 0, hello_payload(self.nonce)))

    def handshake(self, timeout_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        """Start a session before the loop: HELLO every HELLO_RETRY_S until the WELCOME (an Uno
        resets when its port opens, and its bootloader takes a second or two); a LinkError
        naming the port if none comes within `timeout_s`."""
        give_up = clock() + timeout_s
        while True:
            self._hello(clock())
            retry = clock() + HELLO_RETRY_S
            while clock() < retry:
                self.poll(clock())
                if self.nonce is None:
                    self._hello_s = -math.inf  # the loop's clock is not `clock`
                    return
                time.sleep(0.002)
            if clock() > give_up:
                raise LinkError(
                    f"{self.link.role} {self.link.url}: the servo board did not answer the handshake "
                    f"(HELLO, WELCOME) within {timeout_s:g} s; is its firmware this project's servo receiver?"
                )

    def send(self, angle_deg: float, sensor_seq: int, now_s: float) -> bool:
        """Write one command; whether the link took it (a dry run writes nothing)."""
        if self.dry_run:
            return False
        self.seq += 1
        if not self.link.write(encode(PacketType.SERVO, self.seq, servo_payload(angle_deg, sensor_seq))):
            self.write_failures += 1
            return False
        self.written += 1
        if self._unacked_since_s is None:
            self._unacked_since_s = now_s
        return True

    def poll(self, now_s: float) -> None:
        """Read the ACKs and WELCOMEs that came; ask for a new session when written commands
        have gone unacknowledged for `ack_timeout_s` (never waits)."""
        for packet in self.reader.feed(self.link.read_available()):
            if packet.type == PacketType.ACK:
                self.acks += 1
                self._unacked_since_s = None
            elif packet.type == PacketType.WELCOME:
                parsed = parse_welcome(packet.payload)
                if parsed is None or self.nonce is None or parsed[0] != self.nonce:
                    self.foreign_welcomes += 1
                    continue
                self.seq, self.nonce = parsed[1], None
                self.handshakes += 1
                self._unacked_since_s = None
        timeout_s = self.cfg.ack_timeout_s
        silent = self._unacked_since_s is not None and now_s - self._unacked_since_s > timeout_s
        if silent and now_s - self._hello_s > timeout_s:
            self._hello(now_s)

    def summary(self) -> str:
        """One line for the deploy's closing summary."""
        return (
            f"servo commands written {self.written}, write failures {self.write_failures}, acks "
            f"{self.acks}, handshakes {self.handshakes} (HELLOs {self.hellos}, foreign WELCOMEs "
            f"{self.foreign_welcomes})"
        )
