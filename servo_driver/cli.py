"""``servo-driver``: set up a bus (scan, ping, read, write, set-id, set-baud, check)."""

import argparse
import sys

from .bus import Bus
from .checks import startup_findings
from .protocol.tables import BY_NUMBER, MODELS
from .transport import LinkTiming, PortGone, SerialPort


def _bus(a, ids) -> Bus:
    table = MODELS[a.model]
    port = SerialPort(a.port, a.baud, exclusive=True)
    timing = LinkTiming(a.baud, return_delay_s=500e-6 if table.protocol == "dxl" else 0.0)
    return Bus(port, table, ids, timing=timing, setup_slack_s=a.slack_ms / 1e3)


def _ids(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def _register(table, name: str) -> tuple[int, int, object]:
    if name in table:
        reg = table[name]
        return reg.addr, reg.size, reg
    addr, _, size = name.partition(":")  # raw address "56:2"
    return int(addr), int(size or 1), None


def cmd_scan(a, out) -> int:
    bus = _bus(a, [])
    found = 0
    for dev_id in _ids(a.ids):
        st = bus.ping(dev_id)
        if st is None:
            continue
        found += 1
        model = ""
        if len(st.params) >= 2:  # Dynamixel ping carries the model number
            number = st.params[0] | st.params[1] << 8
            model = getattr(BY_NUMBER.get(("dxl", number)), "model", f"model {number}")
        out.write(f"id {dev_id:3d}  {model}\n".rstrip() + "\n")
    out.write(f"{found} servo(s) answered\n")
    return 0 if found else 1


def cmd_ping(a, out) -> int:
    st = _bus(a, []).ping(a.id)
    out.write(f"id {a.id}: {'no answer' if st is None else f'ok, error byte {st.error}'}\n")
    return 0 if st is not None else 1


def cmd_read(a, out) -> int:
    bus = _bus(a, [])
    addr, size, reg = _register(bus.table, a.register)
    st = bus.read(a.id, addr, size)
    if st is None:
        out.write(f"id {a.id}: no answer\n")
        return 1
    raw = reg.decode(st.params) if reg else int.from_bytes(st.params, "little")
    si = f" = {raw * reg.scale:g} {reg.unit}" if reg and reg.unit else ""
    out.write(f"id {a.id} {a.register} @{addr}: {raw}{si}\n")
    return 0


def _write(bus: Bus, dev_id: int, name: str, value: int, out) -> int:
    addr, size, reg = _register(bus.table, name)
    data = reg.encode(value) if reg else value.to_bytes(size, "little")
    st = bus.write(dev_id, addr, data)
    if st is None:
        out.write(f"id {dev_id}: write not acknowledged\n")
        return 1
    if st.error:
        faults = ", ".join(sorted(bus.codec.faults(st.error))) or st.error
        out.write(f"id {dev_id}: servo refused ({faults}); torque off? EEPROM unlocked?\n")
        return 1
    out.write(f"id {dev_id}: {name} <- {value}\n")
    return 0


def _write_eeprom(bus: Bus, dev_id: int, name: str, value: int, out) -> int:
    """Feetech keeps EEPROM writes only while Lock (55) is 0: unlock, write, relock."""
    if bus.table.protocol != "sts":
        return _write(bus, dev_id, name, value, out)
    lock = bus.table["lock"]
    if bus.write(dev_id, lock.addr, b"\x00") is None:
        out.write(f"id {dev_id}: could not unlock EEPROM\n")
        return 1
    rc = _write(bus, dev_id, name, value, out)
    if name == "id" and rc and bus.ping(value) is not None:  # some firmware answers as the new id
        out.write(f"id {value} answers: the change took\n")
        rc = 0
    new_id = value if name == "id" and rc == 0 else dev_id
    if name != "baud_rate" or rc != 0:  # after a baud change the servo no longer hears us
        bus.write(new_id, lock.addr, b"\x01")
    return rc


def cmd_write(a, out) -> int:
    bus = _bus(a, [])
    reg = bus.table.registers.get(a.register)
    if reg is not None and reg.eeprom:
        return _write_eeprom(bus, a.id, a.register, a.value, out)
    return _write(bus, a.id, a.register, a.value, out)


def cmd_set_id(a, out) -> int:
    bus = _bus(a, [])
    if bus.ping(a.new) is not None:
        out.write(f"id {a.new} is already taken\n")
        return 1
    return _write_eeprom(bus, a.id, "id", a.new, out)


def cmd_set_baud(a, out) -> int:
    bus = _bus(a, [])
    try:
        code = bus.table.baud_code(a.rate)
    except ValueError as exc:
        out.write(f"{exc}\n")
        return 1
    rc = _write_eeprom(bus, a.id, "baud_rate", code, out)
    if rc == 0:
        out.write(f"reopen the bus at --baud {a.rate} to talk to id {a.id} again\n")
    return rc


def cmd_check(a, out) -> int:
    findings = startup_findings(_bus(a, _ids(a.ids)))
    for f in findings:
        out.write(f"WARNING {f}\n")
    if not findings:
        out.write("ok: latency timer and return delay are fine\n")
    return 1 if findings else 0


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="servo-driver", description=__doc__)
    ap.add_argument("--port", required=True, help="e.g. /dev/chat-pm-servo (udev name)")
    ap.add_argument("--baud", type=int, default=1_000_000)
    ap.add_argument("--model", default="STS3215", choices=sorted(MODELS))
    ap.add_argument("--slack-ms", type=float, default=5.0, help="extra reply wait per request")
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("scan", help="ping a range of ids")
    s.add_argument("--ids", default="0-252")
    s.set_defaults(fn=cmd_scan)
    s = sub.add_parser("ping")
    s.add_argument("id", type=int)
    s.set_defaults(fn=cmd_ping)
    s = sub.add_parser("read", help="read a register by name or ADDR:SIZE")
    s.add_argument("id", type=int)
    s.add_argument("register")
    s.set_defaults(fn=cmd_read)
    s = sub.add_parser("write", help="write a raw value to a register by name or ADDR:SIZE")
    s.add_argument("id", type=int)
    s.add_argument("register")
    s.add_argument("value", type=int)
    s.set_defaults(fn=cmd_write)
    s = sub.add_parser("set-id")
    s.add_argument("id", type=int)
    s.add_argument("new", type=int)
    s.set_defaults(fn=cmd_set_id)
    s = sub.add_parser("set-baud")
    s.add_argument("id", type=int)
    s.add_argument("rate", type=int)
    s.set_defaults(fn=cmd_set_baud)
    s = sub.add_parser("check", help="start-up checks: latency timer, return delay")
    s.add_argument("--ids", default="1-4")
    s.set_defaults(fn=cmd_check)
    return ap


def main(argv: list[str] | None = None, out=None) -> int:
    out = out or sys.stdout
    a = parser().parse_args(argv)
    try:
        return a.fn(a, out)
    except PortGone as exc:
        out.write(f"error: {exc}\n")
        return 2


if __name__ == "__main__":
    sys.exit(main())
