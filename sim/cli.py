"""`sim` command line: the simulator's peers for the HIL dry run.

    sim serve [--scenario NAME] [--seed N] [--px4-url URL] [--servo-link PATH] [--duration S]
              [--truth FILE.npz] [--fault KIND:START:DURATION[:ID]]

Runs the scenario's plant in real time behind a PX4-like MAVLink endpoint, a NatNet server and
the servo bus on a pseudo-terminal; `companion run --config configs/hil.yaml --scenario NAME`
flies it. The lockstep simulator is `companion sim`.
"""

from __future__ import annotations

import argparse
import sys

import companion  # noqa: F401  (single-threaded BLAS before numpy loads)
from companion.config.schema import ConfigError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="sim", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("serve", help="real-time simulator behind the robot's wire protocols")
    s.add_argument("--scenario", default="waypoint-box")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="companion (nominal) or sim.* profile parameter, as companion sim")
    s.add_argument("--px4-url", default="udpout:127.0.0.1:14540",
                   help="where the PX4 endpoint sends (the companion's udpin)")
    s.add_argument("--natnet-command-port", type=int, default=1510)
    s.add_argument("--natnet-data-port", type=int, default=1511)
    s.add_argument("--servo-link", default="/tmp/chat-pm-hil-servo",
                   help="symlink to the servo bus pseudo-terminal")
    s.add_argument("--duration", type=float, default=None, help="s; default: until a signal")
    s.add_argument("--truth", help="write the truth trace here (npz) at exit, for the metrics")
    s.add_argument("--fault", dest="faults", action="append", default=[],
                   metavar="KIND:START:DURATION[:ID]",
                   help="px4-silent, mocap-dark, imu-stall or servo-dead (servo bus id ID, "
                   "default joint 2's), START s after PX4 first enters offboard, for "
                   "DURATION s (repeatable)")
    a = ap.parse_args(argv)
    from sim.hil import serve
    from sim.scenario import load_scenario

    try:
        sc = load_scenario(a.scenario, a.overrides)
    except ConfigError as e:
        print(f"sim: configuration refused: {e}", file=sys.stderr)
        return 2
    try:
        faults = tuple(_fault(f) for f in a.faults)
    except ValueError as e:
        print(f"sim: {e}", file=sys.stderr)
        return 2
    sim = serve(sc, a.seed, px4_url=a.px4_url, servo_link=a.servo_link, duration_s=a.duration,
                truth_path=a.truth, natnet_command_port=a.natnet_command_port,
                natnet_data_port=a.natnet_data_port, faults=faults)
    print(f"sim serve: {sim.steps} steps, {sim.skipped_steps} skipped", flush=True)
    return 0


def _fault(spec: str) -> tuple:
    from sim.hil import FAULT_KINDS

    kind, *rest = spec.split(":")
    try:
        if len(rest) not in (2, 3) or (len(rest) == 3 and kind != "servo-dead"):
            raise ValueError
        out = (kind, float(rest[0]), float(rest[1]), *(int(r) for r in rest[2:]))
    except ValueError:
        raise ValueError(f"--fault {spec!r}: KIND:START:DURATION (servo-dead: [:ID]), e.g. "
                         "px4-silent:3:2") from None
    if kind not in FAULT_KINDS or out[1] < 0 or out[2] <= 0:
        raise ValueError(f"--fault {spec!r}: KIND one of {FAULT_KINDS}, START >= 0, "
                         "DURATION > 0")
    return out


if __name__ == "__main__":
    sys.exit(main())
