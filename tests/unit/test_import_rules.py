"""The architecture's import rules (architecture.md §5), checked on what actually gets loaded."""

import subprocess
import sys

import pytest

PROBE = """
import sys
import {module}
print("\\n".join(sorted(sys.modules)))
"""


def _loaded(module: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", PROBE.format(module=module)],
                         capture_output=True, text=True, check=True)
    return set(out.stdout.split())


@pytest.mark.parametrize("module", ["companion.core.pipeline", "companion.estimation.ekf",
                                    "companion.control.aerial", "companion.modes.manager",
                                    "companion.dynamics.arm", "companion.reference.trajectory"])
def test_core_loads_no_io(module):
    loaded = _loaded(module)
    io = {m for m in loaded if m.split(".")[0] in
          ("asyncio", "serial", "pymavlink", "mavsdk", "zenoh", "mcap")}
    edges = {m for m in loaded if m.startswith(("companion.adapters", "companion.service",
                                                "companion.logging", "sim"))}
    assert not io and not edges, sorted(io | edges)


def test_servo_driver_stands_alone():
    loaded = _loaded("servo_driver.bus")
    assert not {m for m in loaded if m.startswith(("companion", "sim"))}


def test_lockstep_simulator_uses_only_the_shared_physics():
    loaded = {m for m in _loaded("sim.engine") if m.startswith("companion")}
    # it drives the core (the pipeline and what the pipeline loads), but none of the edges
    assert not {m for m in loaded if m.startswith(("companion.adapters", "companion.service",
                                                   "companion.logging"))}
