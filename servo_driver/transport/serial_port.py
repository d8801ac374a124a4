"""pyserial port with blocking, deadline-bounded reads (select, never a spin loop).

pyserial opens and configures the tty (raw mode, baud, exclusive lock); reads and writes go
straight to the file descriptor so one select() wakes us when bytes arrive or the deadline
passes. Calls a pty cannot honour (low-latency mode) are tried and tolerated.
"""

import contextlib
import errno
import logging
import os
import select
import time

import serial

log = logging.getLogger(__name__)


class PortGone(ConnectionError):
    """The serial device vanished or failed (unplugged adapter, brown-out, closed pty)."""


class SerialPort:
    def __init__(self, path: str, baud: int, *, exclusive: bool = True) -> None:
        self.path, self.baud, self.exclusive = path, baud, exclusive
        self._ser: serial.Serial | None = None
        self._fd = -1

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    def open(self) -> None:
        self.close()
        try:
            ser = serial.Serial(self.path, self.baud, timeout=0, exclusive=self.exclusive)
        except (serial.SerialException, OSError) as exc:
            raise PortGone(f"cannot open {self.path}: {exc}") from exc
        try:
            ser.set_low_latency_mode(True)  # ASYNC_LOW_LATENCY; ENOTTY on a pty
        except (OSError, ValueError, NotImplementedError, serial.SerialException) as exc:
            log.debug("low-latency mode unavailable on %s: %s", self.path, exc)
        self._ser, self._fd = ser, ser.fileno()

    def close(self) -> None:
        if self._ser is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                self._ser.close()
        self._ser, self._fd = None, -1

    def _require(self) -> int:
        if self._fd < 0:
            raise PortGone(f"{self.path} is not open")
        return self._fd

    def write(self, data: bytes) -> None:
        fd = self._require()
        view = memoryview(data)
        try:
            while view:
                n = os.write(fd, view)
                view = view[n:]
        except OSError as exc:
            self.close()
            raise PortGone(f"write to {self.path} failed: {exc}") from exc

    def take_waiting(self) -> bytes:
        """Everything already received, without blocking (clears the input before a send)."""
        fd = self._require()
        out = bytearray()
        while True:
            r = self._select(fd, 0.0)
            if not r:
                return bytes(out)
            out += self._read_some(fd)

    def read(self, n: int, timeout_s: float) -> bytes:
        """Block until at least ``n`` bytes arrived or ``timeout_s`` passed; may return more."""
        fd = self._require()
        end = time.monotonic() + timeout_s
        out = bytearray()
        while len(out) < n:
            if not self._select(fd, end - time.monotonic()):
                break
            out += self._read_some(fd)
        return bytes(out)

    def _select(self, fd: int, timeout_s: float) -> bool:
        try:
            r, _, _ = select.select([fd], [], [], max(0.0, timeout_s))
        except (OSError, ValueError) as exc:
            self.close()
            raise PortGone(f"select on {self.path} failed: {exc}") from exc
        return bool(r)

    def _read_some(self, fd: int) -> bytes:
        try:
            chunk = os.read(fd, 4096)
        except BlockingIOError:
            return b""
        except OSError as exc:
            self.close()
            if exc.errno == errno.EIO:
                raise PortGone(f"{self.path} hung up (EIO)") from exc
            raise PortGone(f"read from {self.path} failed: {exc}") from exc
        if not chunk:  # readable but empty: the other end is gone (pyserial says the same)
            self.close()
            raise PortGone(f"{self.path} reports readiness to read but returned no data")
        return chunk
