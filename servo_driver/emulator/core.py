"""The emulated bus on a pseudo-terminal, with modelled wire time and injectable faults.

A background thread owns the pty master. Each instruction is answered from the control tables
at the modelled time its last byte would leave the wire; each reply then occupies the wire for
len * 10 / baud after the servo's Return Delay Time and turnaround, and is handed to the host
after the adapter latency. Delivery is FIFO, as through a real USB adapter, so a late reply
(an adapter stall) delays everything queued behind it.

The host opens ``emulator.path``, a stable symlink (like /dev/serial/by-id/...) that survives
``vanish()`` / ``restore()``, which close and recreate the pty to model an unplugged adapter.
"""

import contextlib
import logging
import os
import random
import select
import tempfile
import threading
import time
import tty
from collections import deque
from collections.abc import Callable, Iterable

from ..protocol import ProtocolError, dxl, sts
from ..protocol.tables import MODELS, ControlTable
from .faults import Faults, FaultStats
from .responder import respond_dxl, respond_sts
from .servo import EmulatedServo

log = logging.getLogger(__name__)
BITS_PER_BYTE = 10


class Emulator:
    def __init__(
        self,
        servos: Iterable[EmulatedServo] | None = None,
        *,
        protocol: str | None = None,
        ids: Iterable[int] = (1, 2, 3, 4),
        model: str | ControlTable = "STS3215",
        baud: int = 1_000_000,
        model_wire: bool = True,
        turnaround_s: float = 50e-6,
        adapter_latency_s: float = 0.0,
        return_delay_s: float | None = None,
        faults: Faults | None = None,
        seed: int = 0,
        link_path: str | None = None,
    ) -> None:
        table = MODELS[model] if isinstance(model, str) else model
        self.servos = list(servos) if servos is not None else [
            EmulatedServo(i, table) for i in ids
        ]
        self.protocol = protocol or self.servos[0].table.protocol
        self.baud = baud
        self.model_wire = model_wire
        self.turnaround_s = turnaround_s
        self.adapter_latency_s = adapter_latency_s
        self.faults = faults or Faults()
        self.stats = FaultStats()
        self.rng = random.Random(seed)
        # hooks for an external physics model, called on the emulator thread
        self.on_sample: Callable[[EmulatedServo, int], None] | None = None
        self.on_write: Callable[[EmulatedServo], None] | None = None  # after registers changed
        for s in self.servos:
            with contextlib.suppress(ValueError):  # servos listen at the bus rate
                s.set("baud_rate", s.table.baud_code(baud))
            if return_delay_s is not None:
                s.set("return_delay_time", round(return_delay_s / s.table.return_delay_unit_s))
        self._decode = dxl.decode_instruction if self.protocol == "dxl" else sts.decode_instruction
        self._respond = respond_dxl if self.protocol == "dxl" else respond_sts
        self._own_dir = None if link_path else tempfile.mkdtemp(prefix="servo-emu-")
        self.path = link_path or os.path.join(self._own_dir, "ttyEMU0")
        self._master = self._slave = -1
        self._wake_r, self._wake_w = os.pipe()
        self._calls: deque = deque()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()  # guards register access between hooks and callers

    # ---- lifecycle -------------------------------------------------------------------
    def start(self) -> "Emulator":
        self._open_pty()
        self._thread = threading.Thread(target=self._run, name="servo-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        os.write(self._wake_w, b"x")
        if self._thread:
            self._thread.join(timeout=5)
        self._close_pty()
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)
        if self._own_dir:
            with contextlib.suppress(OSError):
                os.rmdir(self._own_dir)

    def __enter__(self) -> "Emulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def vanish(self) -> None:
        """Unplug: close the pty (the host sees EIO / hang-up) and remove the stable name."""
        self._in_loop(self._close_pty)

    def restore(self) -> None:
        """Plug back in: a new pty behind the same stable name."""
        self._in_loop(self._open_pty)

    @property
    def present(self) -> bool:
        return self._master >= 0

    def servo(self, dev_id: int) -> EmulatedServo:
        for s in self.servos:
            if s.id == dev_id:
                return s
        raise KeyError(dev_id)

    def set_baud(self, baud: int) -> None:
        """The host side changed rate (e.g. after set-baud): only servos at that rate answer."""
        self.baud = baud

    # ---- pty -------------------------------------------------------------------------
    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # a fresh slave is cooked (ECHO, ICANON, ICRNL) until someone opens it
        os.set_blocking(master, False)
        self._master, self._slave = master, slave  # keep the slave open: no EIO between clients
        tmp = self.path + ".new"
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        os.symlink(os.ttyname(slave), tmp)
        os.replace(tmp, self.path)

    def _close_pty(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        for fd in (self._master, self._slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = -1

    def _in_loop(self, fn: Callable[[], None]) -> None:
        done = threading.Event()
        self._calls.append((fn, done))
        os.write(self._wake_w, b"x")
        if not done.wait(timeout=5):
            raise TimeoutError("emulator thread did not answer")

    # ---- main loop -------------------------------------------------------------------
    def _run(self) -> None:
        buf = bytearray()
        out: deque[tuple[float, bytes]] = deque()
        self._wire_free = 0.0
        self._last_due = 0.0
        while not self._stop.is_set():
            timeout = max(0.0, out[0][0] - time.monotonic()) if out else 0.5
            fds = [self._wake_r] + ([self._master] if self._master >= 0 else [])
            try:
                ready, _, _ = select.select(fds, [], [], timeout)
            except OSError:
                ready = []
            if self._wake_r in ready:
                os.read(self._wake_r, 64)
                while self._calls:
                    fn, done = self._calls.popleft()
                    fn()
                    buf.clear()
                    out.clear()
                    done.set()
            if self._master >= 0 and self._master in ready:
                try:
                    data = os.read(self._master, 4096)
                except OSError:
                    data = b""  # no client has the slave open
                if data:
                    self._on_bytes(data, buf, out)
            now = time.monotonic()
            while out and out[0][0] <= now and self._master >= 0:
                _, frame = out.popleft()
                with contextlib.suppress(OSError):
                    os.write(self._master, frame)

    def _queue(self, out: deque, due: float, frame: bytes) -> None:
        due = max(due, self._last_due)  # FIFO through the adapter
        self._last_due = due
        out.append((due, frame))

    def _on_bytes(self, data: bytes, buf: bytearray, out: deque) -> None:
        now = time.monotonic()
        if self.faults.echo:
            self.stats.echoed += 1
            self._queue(out, now, data)
        buf += data
        byte_s = BITS_PER_BYTE / self.baud if self.model_wire else 0.0
        while True:
            try:
                inst, used = self._decode(buf)
            except ProtocolError as exc:
                self.stats.bad_instructions += 1
                del buf[: exc.consumed]
                continue
            if inst is None and used == 0:
                return
            frame_len = used
            del buf[:used]
            if inst is None:
                continue
            self.stats.instructions += 1
            t = max(now, self._wire_free) + frame_len * byte_s  # modelled end of the instruction
            self._wire_free = t
            for _dev, frame, t_end in self._answer(inst, t, byte_s):
                self._deliver(out, frame, t_end)

    def _answer(self, inst, t: float, byte_s: float):
        listening = {
            s.id: s for s in self.servos
            if s.id not in self.faults.dead_ids and s.table.baud_codes.get(s.get("baud_rate"))
            == self.baud
        }
        t_ns = int(t * 1e9)

        def sample(s: EmulatedServo) -> None:
            s.advance(t_ns)
            if self.on_sample:
                self.on_sample(s, t_ns)

        with self._lock:
            before = {s.id: bytes(s.mem) for s in listening.values()} if self.on_write else {}
            replies = self._respond(inst, listening, sample)
            for dev_id, mem in before.items():
                if listening[dev_id].mem != mem:
                    self.on_write(listening[dev_id])
        wire = t
        for dev_id, frame in replies:
            s = listening.get(dev_id)
            delay = self.turnaround_s if self.model_wire else 0.0
            if s is not None and self.model_wire:
                delay += s.get("return_delay_time") * s.table.return_delay_unit_s
            wire = wire + delay + len(frame) * byte_s
            self._wire_free = wire
            yield dev_id, frame, wire

    def _deliver(self, out: deque, frame: bytes, t_end: float) -> None:
        f, rng = self.faults, self.rng
        self.stats.replies += 1
        if f.p_drop_reply and rng.random() < f.p_drop_reply:
            self.stats.dropped_replies += 1
            return
        if f.p_drop_byte and rng.random() < f.p_drop_byte:
            k = rng.randrange(len(frame))
            frame = frame[:k] + frame[k + 1 :]
            self.stats.dropped_bytes += 1
        if f.p_flip and rng.random() < f.p_flip:
            k = rng.randrange(len(frame))
            frame = frame[:k] + bytes((frame[k] ^ (1 << rng.randrange(8)),)) + frame[k + 1 :]
            self.stats.flipped += 1
        due = t_end + self.adapter_latency_s
        if (f.p_late and rng.random() < f.p_late) or (
                f.late_every and self.stats.replies % f.late_every == 0):
            self.stats.late += 1
            due += f.late_s
        self._queue(out, due, frame)
