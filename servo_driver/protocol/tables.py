"""Control tables as data: address, size, access, storage, encoding and SI scale per register.

Sources: Feetech STS memory table (as used by LeRobot and the SCServo SDK) and the ROBOTIS
e-Manual X-series pages (XL330-M288, XM430-W350). Multi-byte values are little-endian on
both families. Feetech signs position/speed by bit 15 (sign-magnitude); Dynamixel uses
two's complement.
"""

import math
from dataclasses import dataclass, field
from types import MappingProxyType

TICK_RAD = 2 * math.pi / 4096  # both families: 4096 ticks per turn
RPM = 2 * math.pi / 60


@dataclass(frozen=True, slots=True)
class Register:
    name: str
    addr: int
    size: int
    access: str = "rw"  # "r" or "rw"
    eeprom: bool = False  # EEPROM cells: Dynamixel needs torque off, Feetech needs Lock = 0
    encoding: str = "u"  # "u" unsigned, "s" two's complement, "sm15"/"sm10" sign-magnitude
    scale: float = 1.0  # SI value of one raw unit
    unit: str = ""
    default: int = 0  # power-on value, used by the emulator

    def encode(self, value: int) -> bytes:
        bits = 8 * self.size
        if self.encoding.startswith("sm"):
            sign_bit = int(self.encoding[2:])
            mag = abs(value)
            if mag >= 1 << sign_bit:
                raise ValueError(f"{self.name}: |{value}| needs more than {sign_bit} bits")
            raw = mag | ((1 << sign_bit) if value < 0 else 0)
        elif self.encoding == "s":
            if not -(1 << (bits - 1)) <= value < 1 << (bits - 1):
                raise ValueError(f"{self.name}: {value} out of signed {bits}-bit range")
            raw = value & ((1 << bits) - 1)
        else:
            if not 0 <= value < 1 << bits:
                raise ValueError(f"{self.name}: {value} out of unsigned {bits}-bit range")
            raw = value
        return raw.to_bytes(self.size, "little")

    def decode(self, data: bytes) -> int:
        raw = int.from_bytes(data[: self.size], "little")
        if self.encoding.startswith("sm"):
            sign_bit = int(self.encoding[2:])
            mag = raw & ((1 << sign_bit) - 1)
            return -mag if raw & (1 << sign_bit) else mag
        if self.encoding == "s" and raw & (1 << (8 * self.size - 1)):
            return raw - (1 << (8 * self.size))
        return raw


@dataclass(frozen=True)
class ControlTable:
    model: str
    protocol: str  # "sts" or "dxl"
    model_number: int
    registers: MappingProxyType
    baud_codes: MappingProxyType  # register value -> bit/s
    return_delay_unit_s: float = 2e-6
    ticks_per_rev: int = 4096
    memory_size: int = 256
    extra: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> Register:
        return self.registers[name]

    def __contains__(self, name: str) -> bool:
        return name in self.registers

    def block(self, first: str, last: str) -> tuple[int, int]:
        """(address, length) of the contiguous span from register ``first`` to ``last``."""
        a, b = self.registers[first], self.registers[last]
        return a.addr, b.addr + b.size - a.addr

    def baud_code(self, baud: int) -> int:
        for code, rate in self.baud_codes.items():
            if rate == baud:
                return code
        raise ValueError(f"{self.model} has no baud code for {baud} bit/s")


def _table(model, protocol, number, regs, bauds, **kw) -> ControlTable:
    by_name = {r.name: r for r in regs}
    assert len(by_name) == len(regs), f"duplicate register names in {model}"
    return ControlTable(model, protocol, number, MappingProxyType(by_name),
                        MappingProxyType(bauds), **kw)


R = Register
_STS_SPEED = TICK_RAD  # 1 unit = 1 step/s (0.0146 rpm); Phase bit 2 can change it, we keep it clear

STS3215 = _table("STS3215", "sts", 777, [
    R("firmware_major", 0, 1, "r", True), R("firmware_minor", 1, 1, "r", True),
    R("model_number", 3, 2, "r", True, default=777),
    R("id", 5, 1, eeprom=True, default=1),
    R("baud_rate", 6, 1, eeprom=True, default=0),
    R("return_delay_time", 7, 1, eeprom=True, scale=2e-6, unit="s", default=0),
    R("status_return_level", 8, 1, eeprom=True, default=1),
    R("min_position_limit", 9, 2, eeprom=True, scale=TICK_RAD, unit="rad", default=0),
    R("max_position_limit", 11, 2, eeprom=True, scale=TICK_RAD, unit="rad", default=4095),
    R("max_temperature_limit", 13, 1, eeprom=True, unit="degC", default=70),
    R("max_voltage_limit", 14, 1, eeprom=True, scale=0.1, unit="V", default=140),
    R("min_voltage_limit", 15, 1, eeprom=True, scale=0.1, unit="V", default=40),
    R("max_torque_limit", 16, 2, eeprom=True, scale=0.001, default=1000),
    R("phase", 18, 1, eeprom=True, default=0),
    R("p_gain", 21, 1, eeprom=True, default=32), R("d_gain", 22, 1, eeprom=True, default=32),
    R("i_gain", 23, 1, eeprom=True, default=0),
    R("homing_offset", 31, 2, eeprom=True, encoding="sm11", scale=TICK_RAD, unit="rad"),
    R("operating_mode", 33, 1, eeprom=True, default=0),
    R("torque_enable", 40, 1, default=0),
    R("acceleration", 41, 1, default=0),
    R("goal_position", 42, 2, encoding="sm15", scale=TICK_RAD, unit="rad", default=2048),
    R("goal_time", 44, 2, scale=1e-3, unit="s"),
    R("goal_velocity", 46, 2, encoding="sm15", scale=_STS_SPEED, unit="rad/s"),
    R("torque_limit", 48, 2, scale=0.001, default=1000),
    R("lock", 55, 1, default=1),
    R("present_position", 56, 2, "r", encoding="sm15", scale=TICK_RAD, unit="rad",
      default=2048),
    R("present_velocity", 58, 2, "r", encoding="sm15", scale=_STS_SPEED, unit="rad/s"),
    R("present_load", 60, 2, "r", encoding="sm10", scale=0.001),
    R("present_voltage", 62, 1, "r", scale=0.1, unit="V", default=120),
    R("present_temperature", 63, 1, "r", unit="degC", default=30),
    R("status", 65, 1, "r"),
    R("moving", 66, 1, "r"),
    R("present_current", 69, 2, "r", encoding="sm15", scale=6.5e-3, unit="A"),
], {0: 1_000_000, 1: 500_000, 2: 250_000, 3: 128_000, 4: 115_200, 5: 76_800, 6: 57_600,
    7: 38_400}, extra={"feedback": ("present_position", "present_velocity")})


def _x_series(model: str, number: int, current_a: float, bauds: dict) -> ControlTable:
    vel = 0.229 * RPM
    return _table(model, "dxl", number, [
        R("model_number", 0, 2, "r", True, default=number),
        R("model_information", 2, 4, "r", True),
        R("firmware_version", 6, 1, "r", True, default=52),
        R("id", 7, 1, eeprom=True, default=1),
        R("baud_rate", 8, 1, eeprom=True, default=1),
        R("return_delay_time", 9, 1, eeprom=True, scale=2e-6, unit="s", default=250),
        R("drive_mode", 10, 1, eeprom=True),
        R("operating_mode", 11, 1, eeprom=True, default=3),
        R("secondary_id", 12, 1, eeprom=True, default=255),
        R("protocol_type", 13, 1, eeprom=True, default=2),
        R("homing_offset", 20, 4, eeprom=True, encoding="s", scale=TICK_RAD, unit="rad"),
        R("moving_threshold", 24, 4, eeprom=True, scale=vel, unit="rad/s", default=10),
        R("temperature_limit", 31, 1, eeprom=True, unit="degC", default=80),
        R("max_voltage_limit", 32, 2, eeprom=True, scale=0.1, unit="V", default=140),
        R("min_voltage_limit", 34, 2, eeprom=True, scale=0.1, unit="V", default=35),
        R("pwm_limit", 36, 2, eeprom=True, default=885),
        R("current_limit", 38, 2, eeprom=True, scale=current_a, unit="A", default=1750),
        R("velocity_limit", 44, 4, eeprom=True, scale=vel, unit="rad/s", default=445),
        R("max_position_limit", 48, 4, eeprom=True, scale=TICK_RAD, unit="rad", default=4095),
        R("min_position_limit", 52, 4, eeprom=True, scale=TICK_RAD, unit="rad", default=0),
        R("shutdown", 63, 1, eeprom=True, default=52),
        R("torque_enable", 64, 1),
        R("led", 65, 1),
        R("status_return_level", 68, 1, default=2),
        R("registered_instruction", 69, 1, "r"),
        R("hardware_error_status", 70, 1, "r"),
        R("velocity_i_gain", 76, 2, default=1000), R("velocity_p_gain", 78, 2, default=100),
        R("position_d_gain", 80, 2), R("position_i_gain", 82, 2),
        R("position_p_gain", 84, 2, default=800),
        R("bus_watchdog", 98, 1, encoding="s", scale=0.02, unit="s"),
        R("goal_pwm", 100, 2, encoding="s", default=885),
        R("goal_current", 102, 2, encoding="s", scale=current_a, unit="A"),
        R("goal_velocity", 104, 4, encoding="s", scale=vel, unit="rad/s"),
        R("profile_acceleration", 108, 4),
        R("profile_velocity", 112, 4),
        R("goal_position", 116, 4, encoding="s", scale=TICK_RAD, unit="rad", default=2048),
        R("realtime_tick", 120, 2, "r", scale=1e-3, unit="s"),
        R("moving", 122, 1, "r"), R("moving_status", 123, 1, "r"),
        R("present_pwm", 124, 2, "r", encoding="s"),
        R("present_current", 126, 2, "r", encoding="s", scale=current_a, unit="A"),
        R("present_velocity", 128, 4, "r", encoding="s", scale=vel, unit="rad/s"),
        R("present_position", 132, 4, "r", encoding="s", scale=TICK_RAD, unit="rad",
          default=2048),
        R("velocity_trajectory", 136, 4, "r", encoding="s", scale=vel, unit="rad/s"),
        R("position_trajectory", 140, 4, "r", encoding="s", scale=TICK_RAD, unit="rad"),
        R("present_input_voltage", 144, 2, "r", scale=0.1, unit="V", default=50),
        R("present_temperature", 146, 1, "r", unit="degC", default=30),
    ], bauds, memory_size=256, extra={"feedback": ("present_velocity", "present_position")})


_X_BAUDS = {0: 9_600, 1: 57_600, 2: 115_200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000,
            6: 4_000_000}
XL330_M288 = _x_series("XL330-M288", 1200, 1e-3, _X_BAUDS)
XM430_W350 = _x_series("XM430-W350", 1020, 2.69e-3, {**_X_BAUDS, 7: 4_500_000})

MODELS = MappingProxyType({t.model: t for t in (STS3215, XL330_M288, XM430_W350)})
BY_NUMBER = MappingProxyType({(t.protocol, t.model_number): t for t in MODELS.values()})
