"""Regenerate the golden replay log after an intended change of behaviour:

    python tests/replay/make_golden.py

It flies `golden/scenario.yaml` in the lockstep simulator (seed 1, the rates in OVERRIDES),
writes `golden/golden.mcap` with the companion's own logger, and checks what the golden test
will check: the file replays exactly and stays under MAX_BYTES. Commit the new file with the
change that made it necessary.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

HERE = Path(__file__).resolve().parent / "golden"
SCENARIO = HERE / "scenario.yaml"
GOLDEN = HERE / "golden.mcap"
SEED = 1
# a 100 Hz tick and slower sensors: a few seconds of flight in a file small enough to commit
OVERRIDES = ["tick_hz=100", "sim.imu.rate_hz=100", "sim.attitude.rate_hz=50",
             "sim.mocap.rate_hz=100", "sim.arm.bus_rate_hz=50"]
MAX_BYTES = 300_000


def make(path: Path = GOLDEN) -> Path:
    from companion.app import run_sim
    from companion.replay import replay

    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d) / "golden.mcap"
        out = run_sim(str(SCENARIO), SEED, OVERRIDES, log_path=tmp)
        st = out.log_stats
        if st is None or st.failed or st.dropped:
            raise SystemExit(f"make_golden: the log failed: {st}")
        rep = replay(tmp)
        if not rep.exact:
            detail = rep.first.describe() if rep.first else f"{rep.missing_inputs} missing"
            raise SystemExit("make_golden: a fresh log does not replay exactly (replay or "
                             f"determinism is broken, not the golden file):\n{detail}")
        size = tmp.stat().st_size
        if size > MAX_BYTES:
            raise SystemExit(f"make_golden: {size} B is over {MAX_BYTES} B; shorten "
                             f"{SCENARIO.name} or lower the rates in OVERRIDES")
        path.write_bytes(tmp.read_bytes())
    print(f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}: {size} B, "
          f"{rep.ticks} ticks, {rep.outputs_compared} outputs, replays exactly")
    return path


if __name__ == "__main__":
    make()
