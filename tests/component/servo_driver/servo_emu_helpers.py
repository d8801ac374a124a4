"""Emulated buses on real pseudo-terminals, and an oracle that tells stale readings from fresh.

The oracle: the emulator stamps each reading with the time it was sampled (encoded into the
present position/velocity registers), so a reading is fresh only if it was sampled after the
host sent that cycle's request. This is an ordering check, not a timing assertion.
"""

from servo_driver.bus import Bus
from servo_driver.emulator import Emulator, Faults
from servo_driver.protocol.tables import MODELS
from servo_driver.transport import LinkTiming, SerialPort

MODEL = {"sts": "STS3215", "dxl": "XL330-M288"}
IDS = (1, 2, 3, 4)
WRAP_US = 1 << 30  # STS carries 15 + 15 bits of the stamp; DXL a full int32


def stamp(servo, t_ns):
    t_us = (t_ns // 1000) % WRAP_US
    if servo.table.protocol == "sts":
        servo.set_present(t_us & 0x7FFF, t_us >> 15)
    else:
        servo.set_present(t_us, 0)


def sampled_us(reading, protocol):
    if protocol == "sts":
        return reading.position | (reading.velocity << 15)
    return reading.position % WRAP_US


def is_stale(reading, protocol) -> bool:
    ahead = (sampled_us(reading, protocol) - (reading.request_ns // 1000) % WRAP_US) % WRAP_US
    return ahead >= WRAP_US // 2  # sampled before the request was sent


def make_emulator(protocol, faults=None, **kw):
    kw.setdefault("return_delay_s", 0.0)
    emu = Emulator(ids=IDS, model=MODEL[protocol], baud=1_000_000, faults=faults or Faults(),
                   seed=kw.pop("seed", 1), **kw)
    return emu.start()


def make_bus(emu, protocol, **kw):
    timing = kw.pop("timing", LinkTiming(1_000_000, adapter_latency_s=emu.adapter_latency_s
                                         + 0.5e-3))
    return Bus(SerialPort(emu.path, 1_000_000), MODELS[MODEL[protocol]], IDS, timing=timing, **kw)
