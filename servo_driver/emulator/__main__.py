"""Run the emulator as its own process: prints ``READY <path>``, stops on SIGTERM/SIGINT and
then prints what it injected as one JSON line. Used by the benchmark and for manual tests."""

import argparse
import contextlib
import dataclasses
import json
import signal
import sys
import threading

from .core import Emulator
from .faults import Faults


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m servo_driver.emulator")
    ap.add_argument("--model", default="STS3215", help="STS3215, XL330-M288 or XM430-W350")
    ap.add_argument("--ids", default="1,2,3,4")
    ap.add_argument("--baud", type=int, default=1_000_000)
    ap.add_argument("--link", help="stable path for the pty (default: a temporary one)")
    ap.add_argument("--return-delay-us", type=float, help="override every servo's RDT")
    ap.add_argument("--turnaround-us", type=float, default=50.0)
    ap.add_argument("--adapter-latency-ms", type=float, default=0.0)
    ap.add_argument("--no-wire", action="store_true", help="answer at once (no wire model)")
    ap.add_argument("--seed", type=int, default=0)
    for name in ("drop-reply", "drop-byte", "flip", "late"):
        ap.add_argument(f"--p-{name}", type=float, default=0.0)
    ap.add_argument("--late-ms", type=float, default=20.0)
    ap.add_argument("--echo", action="store_true")
    ap.add_argument("--dead", default="", help="comma-separated ids that never answer")
    a = ap.parse_args(argv)
    faults = Faults(a.p_drop_reply, a.p_drop_byte, a.p_flip, a.p_late, a.late_ms / 1e3, a.echo,
                    {int(i) for i in a.dead.split(",") if i})
    emu = Emulator(
        ids=[int(i) for i in a.ids.split(",")], model=a.model, baud=a.baud,
        model_wire=not a.no_wire, turnaround_s=a.turnaround_us * 1e-6,
        adapter_latency_s=a.adapter_latency_ms / 1e3,
        return_delay_s=None if a.return_delay_us is None else a.return_delay_us * 1e-6,
        faults=faults, seed=a.seed, link_path=a.link,
    )
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    with emu:
        print(f"READY {emu.path}", flush=True)
        done.wait()
    with contextlib.suppress(BrokenPipeError):  # the parent may have stopped listening
        print(json.dumps(dataclasses.asdict(emu.stats)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
