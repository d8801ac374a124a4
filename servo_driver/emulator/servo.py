"""One emulated servo: a register file laid out from its control table, plus a motion model.

The simulator (or a test) may drive the physics instead: set ``present`` values and read
``goal_position`` per servo id, or install ``Emulator.on_sample`` to update state just before
each reply is sampled.
"""

from ..protocol.tables import ControlTable

DXL_ACCESS_ERROR, DXL_RANGE_ERROR = 7, 4


class EmulatedServo:
    def __init__(self, dev_id: int, table: ControlTable, *, track_speed: float = 4096.0) -> None:
        self.table = table
        self.mem = bytearray(table.memory_size)
        for reg in table.registers.values():
            self.mem[reg.addr : reg.addr + reg.size] = reg.encode(reg.default)
        self.set("id", dev_id)
        self.track_speed = track_speed  # ticks/s of the built-in "move to goal" model
        self.follow_goal = True  # False once an external model drives present_* values
        self._t_ns: int | None = None

    @property
    def id(self) -> int:
        return self.mem[self.table["id"].addr]

    def get(self, name: str) -> int:
        reg = self.table[name]
        return reg.decode(bytes(self.mem[reg.addr : reg.addr + reg.size]))

    def set(self, name: str, value: int) -> None:
        reg = self.table[name]
        self.mem[reg.addr : reg.addr + reg.size] = reg.encode(value)

    @property
    def goal_position(self) -> int:
        return self.get("goal_position")

    @property
    def torque_enabled(self) -> bool:
        return self.get("torque_enable") != 0

    def set_present(self, position: int, velocity: int = 0) -> None:
        """Hook for an external physics model: stop the built-in tracking and set the state."""
        self.follow_goal = False
        self.set("present_position", position)
        self.set("present_velocity", velocity)

    def advance(self, t_ns: int) -> None:
        """Built-in model: with torque on, slew present position to goal at ``track_speed``."""
        last, self._t_ns = self._t_ns, t_ns
        if not self.follow_goal or last is None:
            return
        dt = max(0, t_ns - last) * 1e-9
        pos = self.get("present_position")
        if not self.torque_enabled:
            self.set("present_velocity", 0)
            return
        err = self.goal_position - pos
        step = max(-self.track_speed * dt, min(self.track_speed * dt, err))
        new = pos + round(step)
        self.set("present_position", new)
        self.set("present_velocity", round((new - pos) / dt) if dt > 0 else 0)

    def read(self, addr: int, length: int) -> bytes | None:
        if addr < 0 or length < 0 or addr + length > len(self.mem):
            return None
        return bytes(self.mem[addr : addr + length])

    def write(self, addr: int, data: bytes) -> int:
        """Apply a WRITE; returns a Dynamixel-style error number (0 = accepted)."""
        if addr < 0 or addr + len(data) > len(self.mem):
            return DXL_RANGE_ERROR
        for reg in self.table.registers.values():
            if reg.addr < addr + len(data) and addr < reg.addr + reg.size:
                if reg.access == "r":
                    return DXL_ACCESS_ERROR
                if reg.eeprom and self.table.protocol == "dxl" and self.torque_enabled:
                    return DXL_ACCESS_ERROR  # X-series: EEPROM is locked while torque is on
        self.mem[addr : addr + len(data)] = data
        return 0
