"""Protocol logic of the emulated bus: one instruction in, the ordered replies out.

Replies are (servo id, frame) in wire order; ``sample`` is called for each servo just before
its registers are read, with the modelled time of that reading.
"""

from collections.abc import Callable

from ..protocol import BROADCAST_ID, Instruction, Status, dxl, sts
from .servo import EmulatedServo

Sample = Callable[[EmulatedServo], None]
Reply = tuple[int, bytes]
DATA_RANGE = 4  # Dynamixel error number for an address outside the table


def respond_sts(inst: Instruction, servos: dict[int, EmulatedServo], sample: Sample) -> list[Reply]:
    p = inst.params

    def status(s: EmulatedServo, data: bytes = b"") -> Reply:
        return s.id, sts.encode_status(Status(s.id, s.get("status"), data))

    if inst.inst == sts.PING:
        targets = servos.values() if inst.id == BROADCAST_ID else [servos.get(inst.id)]
        return [status(s) for s in targets if s is not None]
    if inst.inst == sts.READ and len(p) == 2 and inst.id in servos:
        s = servos[inst.id]
        sample(s)
        data = s.read(p[0], p[1])
        return [status(s, data)] if data is not None else []
    if inst.inst == sts.WRITE and len(p) >= 2:
        targets = servos.values() if inst.id == BROADCAST_ID else [servos.get(inst.id)]
        out = []
        for s in [t for t in targets if t is not None]:
            s.write(p[0], p[1:])
            if inst.id != BROADCAST_ID and s.get("status_return_level") >= 1:
                out.append((inst.id, sts.encode_status(Status(inst.id, s.get("status")))))
        return out
    if inst.inst == sts.SYNC_WRITE and len(p) >= 2 and p[1] > 0:
        addr, n = p[0], p[1]
        for k in range(2, len(p) - n, n + 1):
            s = servos.get(p[k])
            if s is not None:
                s.write(addr, p[k + 1 : k + 1 + n])
        return []
    if inst.inst == sts.SYNC_READ and len(p) >= 2:
        out = []
        for dev_id in p[2:]:
            s = servos.get(dev_id)
            if s is not None:
                sample(s)
                data = s.read(p[0], p[1])
                if data is not None:
                    out.append(status(s, data))
        return out
    return []


def _u16(b: bytes, k: int) -> int:
    return b[k] | b[k + 1] << 8


def respond_dxl(inst: Instruction, servos: dict[int, EmulatedServo], sample: Sample) -> list[Reply]:
    p = inst.params

    def status(s: EmulatedServo, err: int = 0, data: bytes = b"") -> Reply:
        alert = dxl.ALERT if s.get("hardware_error_status") else 0
        return s.id, dxl.encode_status(Status(s.id, err | alert, data))

    def read_reply(s: EmulatedServo, addr: int, n: int) -> Reply | None:
        if s.get("status_return_level") < 1:
            return None
        sample(s)
        data = s.read(addr, n)
        return status(s, DATA_RANGE) if data is None else status(s, 0, data)

    if inst.inst == dxl.PING:
        targets = servos.values() if inst.id == BROADCAST_ID else [servos.get(inst.id)]
        return [status(s, 0, s.read(0, 2) + s.read(6, 1)) for s in targets if s is not None]
    if inst.inst == dxl.READ and len(p) == 4 and inst.id in servos:
        r = read_reply(servos[inst.id], _u16(p, 0), _u16(p, 2))
        return [r] if r else []
    if inst.inst == dxl.WRITE and len(p) >= 2:
        targets = servos.values() if inst.id == BROADCAST_ID else [servos.get(inst.id)]
        out = []
        for s in [t for t in targets if t is not None]:
            err = s.write(_u16(p, 0), p[2:])
            if inst.id != BROADCAST_ID and s.get("status_return_level") >= 2:
                out.append((inst.id, dxl.encode_status(Status(inst.id, err))))  # the old id
        return out
    if inst.inst == dxl.REBOOT and inst.id in servos:
        s = servos[inst.id]
        s.set("torque_enable", 0)
        s.mem[s.table["hardware_error_status"].addr] = 0
        return [status(s)] if s.get("status_return_level") >= 2 else []
    if inst.inst == dxl.SYNC_WRITE and len(p) >= 4:
        addr, n = _u16(p, 0), _u16(p, 2)
        for k in range(4, len(p) - n, n + 1) if n else ():
            s = servos.get(p[k])
            if s is not None:
                s.write(addr, p[k + 1 : k + 1 + n])
        return []
    if inst.inst == dxl.SYNC_READ and len(p) >= 4:
        out = [read_reply(servos[i], _u16(p, 0), _u16(p, 2)) for i in p[4:] if i in servos]
        return [r for r in out if r]
    if inst.inst == dxl.BULK_READ and len(p) % 5 == 0:
        out = []
        for k in range(0, len(p), 5):
            s = servos.get(p[k])
            r = read_reply(s, _u16(p, k + 1), _u16(p, k + 3)) if s else None
            if r:
                out.append(r)
        return out
    if inst.inst == dxl.FAST_SYNC_READ and len(p) >= 5:
        addr, n = _u16(p, 0), _u16(p, 2)
        entries = []
        for dev_id in p[4:]:
            s = servos.get(dev_id)
            if s is None:
                break  # the chain stops at a missing servo: the frame stays incomplete
            sample(s)
            entries.append((dev_id, 0, s.read(addr, n) or bytes(n)))
        if not entries:
            return []
        frame = dxl.fast_sync_status(entries)
        if len(entries) < len(p) - 4:  # announce the full length, deliver what exists
            full = dxl.fast_status_size(len(p) - 4, n) - 7
            frame = frame[:5] + bytes((full & 0xFF, full >> 8)) + frame[7:]
        return [(BROADCAST_ID, frame)]
    return []
