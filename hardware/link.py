"""A serial link by pyserial URL (a device path, `loop://`, `socket://host:port`, a pseudo-
terminal) with timeouts everywhere and reconnection after the device goes away.

Reads never block longer than the read timeout; when the port fails (unplugged), the link
closes it, counts the disconnect and tries to reopen it every `reconnect_interval_s`.
"""

from __future__ import annotations

import contextlib
import time

import serial

from hardware.config import LinkConfig


class SerialLink:
    def __init__(self, url: str, baud: int, cfg: LinkConfig) -> None:
        self.url, self.baud, self.cfg = url, baud, cfg
        self.port: serial.SerialBase | None = None
        self.disconnects = 0
        self.write_failures = 0
        self._next_attempt = 0.0
        self.open()

    def open(self) -> bool:
        """Try to open the port; False (and a later retry) if it is not there."""
        try:
            self.port = serial.serial_for_url(
                self.url,
                baudrate=self.baud,
                timeout=0.0 if self.url.startswith("socket://") else self.cfg.read_timeout_s,
                write_timeout=self.cfg.write_timeout_s,
            )
            return True
        except (serial.SerialException, OSError, ValueError):
            self.port = None
            self._next_attempt = time.monotonic() + self.cfg.reconnect_interval_s
            return False

    @property
    def connected(self) -> bool:
        return self.port is not None

    def _lost(self) -> None:
        self.disconnects += 1
        self.close()
        self._next_attempt = time.monotonic() + self.cfg.reconnect_interval_s

    def _ensure(self) -> bool:
        if self.port is None and time.monotonic() >= self._next_attempt:
            self.open()
        return self.port is not None

    def read_available(self, limit: int = 65536) -> bytes:
        """Whatever has arrived (possibly nothing); never raises."""
        if not self._ensure():
            return b""
        try:
            waiting = self.port.in_waiting
            if not waiting:
                return b""
            # socket:// reports only that something is there (1): take all that has come (its
            # read timeout is 0, so this never waits); other ports report the exact count
            return self.port.read(limit if self.url.startswith("socket://") else min(waiting, limit))
        except (serial.SerialException, OSError, TypeError):
            self._lost()
            return b""

    def write(self, data: bytes) -> bool:
        """Send; False if the port is gone or the write timed out (counted)."""
        if not self._ensure():
            self.write_failures += 1
            return False
        try:
            self.port.write(data)
            return True
        except serial.SerialTimeoutException:
            self.write_failures += 1
            return False
        except (serial.SerialException, OSError):
            self.write_failures += 1
            self._lost()
            return False

    def close(self) -> None:
        if self.port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                self.port.close()
            self.port = None
