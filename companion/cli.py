"""`companion` command line.

    companion sim [--scenario NAME] [--seed N] [--set KEY=VALUE ...] [--log FILE] [--plot FILE]
                  [--json]
    companion run --config FILE [--scenario NAME] [--set KEY=VALUE ...] [--log FILE]
                                       the live service (the systemd unit runs this)
    companion replay LOG.mcap [--set KEY=VALUE ...] [--plot PNG] [--json]
                                       the logged inputs through the pipeline again: exact
                                       (bit for bit) or counterfactual; summary plots
    companion log recover SRC [DST]    a log cut short by a crash, made whole again
    companion preflight --config FILE  PX4's parameters that matter, and what to change
    companion check-config FILE        validate a companion config file (field, value, reason)
    companion params                   every parameter with its unit, bounds and meaning
    companion scenarios                the scenarios the simulator knows
    companion paper-table [--seeds N] [--json]
                                       the paper's experiments, our numbers beside the paper's
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import companion  # noqa: F401  (single-threaded BLAS before numpy loads)
from companion.config.schema import ConfigError

DEFAULT_SCENARIO = "waypoint-box"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="companion", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)

    s = sub.add_parser("sim", help="fly a scenario in the lockstep simulator")
    s.add_argument("--scenario", default=DEFAULT_SCENARIO)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a companion parameter by dotted name (sim.KEY: the profile)")
    s.add_argument("--log", type=Path, help="MCAP log file (default out/NAME-seedN.mcap)")
    s.add_argument("--no-log", action="store_true", help="do not write a log")
    s.add_argument("--plot", type=Path, help="PNG plot (default out/NAME-seedN.png)")
    s.add_argument("--json", action="store_true", help="print one JSON object of metrics")

    r = sub.add_parser("run", help="the live service: PX4, mocap and servo bus")
    r.add_argument("--config", type=Path, required=True)
    r.add_argument("--scenario", help="fly this scenario's mission (HIL dry run with sim serve)")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    r.add_argument("--log", type=Path, help="MCAP log (default: live.log_dir/flight-TIME.mcap)")

    rp = sub.add_parser("replay", help="feed a log's inputs through the pipeline again")
    rp.add_argument("log", type=Path, nargs="+",
                    help="the log (its rotated parts NAME.0001.mcap, ... are picked up), or "
                    "the files of one run in order")
    rp.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="counterfactual: change a parameter and see how the outputs move")
    rp.add_argument("--json", action="store_true")
    rp.add_argument("--plot", type=Path, metavar="PNG",
                    help="summary plots: tracking, estimates, modes, timings")
    rp.add_argument("--progress", choices=("auto", "always", "never"), default="auto",
                    help="progress bar on stderr (auto: on a terminal, for logs that take "
                    "more than a second)")

    lg = sub.add_parser("log", help="log tools")
    lsub = lg.add_subparsers(dest="log_cmd", required=True)
    rc = lsub.add_parser("recover", help="rewrite a log cut short (a kill -9) into a valid one")
    rc.add_argument("src", type=Path)
    rc.add_argument("dst", type=Path, nargs="?", help="default: SRC with .recovered.mcap")

    pf = sub.add_parser("preflight", help="read PX4's parameters that matter, say what to change")
    pf.add_argument("--config", type=Path, required=True)
    pf.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")

    c = sub.add_parser("check-config", help="validate a companion config file")
    c.add_argument("file", type=Path)
    pt = sub.add_parser("paper-table", help="the paper's experiments in the simulator, our "
                        "numbers beside the paper's")
    pt.add_argument("--seeds", type=int, default=10)
    pt.add_argument("--scenario", action="append", dest="scenarios", default=None,
                    help="only these (repeatable); default: every paper scenario there is")
    pt.add_argument("--json", action="store_true")
    sub.add_parser("params", help="list every parameter")
    sub.add_parser("scenarios", help="list the simulator scenarios")

    args = ap.parse_args(argv)
    try:
        return _COMMANDS[args.cmd](args)
    except ConfigError as e:
        print(f"companion: configuration refused: {e}", file=sys.stderr)
        return 2


def _sim(args) -> int:
    from companion.app import run_sim

    stem = f"out/{Path(args.scenario).stem}-seed{args.seed}"
    log = None if args.no_log else (args.log or Path(stem + ".mcap"))
    plot = args.plot or Path(stem + ".png")
    out = run_sim(args.scenario, args.seed, args.overrides, log, plot)
    m = out.metrics
    if out.log_stats is not None and out.log_stats.failed:
        print(f"companion: the log failed: {out.log_stats.error}", file=sys.stderr)
    if args.json:
        print(json.dumps(_finite(m), sort_keys=True))
    else:
        print(f"scenario {m['scenario']}  seed {m['seed']}  ({m['duration_s']:.0f} s simulated, "
              f"{m['sim_rtf']:.1f}x real time)")
        print(f"  track error    avg {m['track_error_avg_m'] * 100:6.2f} cm   "
              f"max {m['track_error_max_m'] * 100:6.2f} cm   rms "
              f"{m['track_error_rms_m'] * 1000:5.2f} mm")
        print(f"  EKF RMSE       pos {m['ekf_pos_rmse_m'] * 1000:6.3f} mm   "
              f"vel {m['ekf_vel_rmse_mps'] * 100:6.3f} cm/s   att {m['ekf_att_rmse_deg']:.3f} deg")
        print(f"  occlusion      {m['occlusions']} x, drift {m['occlusion_drift_m'] * 1000:.2f} mm")
        if "tip_error_avg_m" in m:
            print(f"  tip error      avg {m['tip_error_avg_m'] * 100:6.2f} cm   "
                  f"max {m['tip_error_max_m'] * 100:6.2f} cm   pen touching "
                  f"{m['pen_contact_frac'] * 100:.0f} %   mode switches {m['mode_switches']}")
        print(f"  tick compute   p50 {m['tick_p50_us']:.0f} us   p99 {m['tick_p99_us']:.0f} us")
        print(f"  log {m['log']}   plot {m.get('plot')}")
    return 0


def _paper_table(args) -> int:
    from sim.paper_table import format_table, paper_table

    table = paper_table(args.seeds, args.scenarios)
    print(json.dumps(_finite(table), sort_keys=True) if args.json else format_table(table))
    return 0


def _run(args) -> int:
    from companion.service.runtime import run_service

    return run_service(_load_config(args.config, args.overrides, args.scenario), args.log)


def _load_config(path: Path, overrides: list[str], scenario: str | None = None):
    from companion.config.params import CompanionConfig
    from companion.config.schema import apply_override, load, read_yaml

    data = read_yaml(path)
    if scenario:
        from sim.scenario import merge, scenario_path

        data = merge(data, read_yaml(scenario_path(scenario)).get("companion") or {})
    for ov in overrides:
        apply_override(data, ov)
    try:
        return load(CompanionConfig, data)
    except ConfigError as e:
        raise ConfigError(e.problems, str(path)) from None


def _replay(args) -> int:
    from companion.replay import Progress, replay, summary, summary_plots

    bar = None
    if args.progress == "always" or (args.progress == "auto" and sys.stderr.isatty()):
        bar = Progress(after_s=0.0 if args.progress == "always" else 1.0)
    logs = args.log[0] if len(args.log) == 1 else list(args.log)
    rep = replay(logs, args.overrides, progress=bar, trace=args.plot is not None)
    if bar is not None:
        bar.close()
    out = summary(rep)
    if args.plot is not None:
        out["plot"] = str(summary_plots(rep, args.plot, title=args.log[0].name))
    if args.json:
        print(json.dumps(_finite(out), default=str, sort_keys=True))
    else:
        print(f"{args.log[0]}: {rep.ticks} ticks ({rep.log_span_s:.1f} s), "
              f"{rep.outputs_compared} outputs compared, {rep.mismatches} differ, "
              f"{rep.missing_inputs} inputs missing ({rep.replay_rtf:.1f}x real time)")
        if rep.ticks:
            tm = rep.timing()
            print(f"  per tick: decode p50 {tm['decode_p50_us']:.0f} us, step p50 "
                  f"{tm['step_p50_us']:.0f} us, compare p50 {tm['compare_p50_us']:.0f} us")
        if rep.float_drift:
            print(f"  {rep.float_drift} outputs differ only by float rounding (at most "
                  f"{rep.float_drift_max_rel:.1e} relative): this machine's math kernels "
                  "round differently from the recording one's; not counted as differences")
        if rep.first:
            print("  " + rep.first.describe().replace("\n", "\n  "))
        if args.overrides:
            print(f"  moved: setpoint attitude up to {rep.setpoint_angle_max_deg:.3f} deg, "
                  f"thrust up to {rep.thrust_diff_max:.4f}, estimate up to "
                  f"{rep.estimate_pos_diff_max_m * 1000:.2f} mm")
        if args.plot is not None:
            print(f"  plot {out['plot']}")
    return 0 if rep.exact or args.overrides else 1


def _log(args) -> int:
    from companion.logging.reader import recover

    dst = args.dst or args.src.with_suffix(".recovered.mcap")
    res = recover(args.src, dst)
    print(f"{args.src} -> {dst}: {res}")
    return 0


def _preflight(args) -> int:
    import asyncio

    from companion.adapters.px4 import Px4Link, preflight

    cfg = _load_config(args.config, args.overrides)

    async def check() -> list:
        link = Px4Link(cfg.live.px4.url)
        task = asyncio.create_task(link.run(lambda m: None))
        try:
            await link.wait_connected(cfg.live.px4.connect_timeout_s)
            return await preflight(link, cfg.px4)
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)

    findings = asyncio.run(check())
    for f in findings:
        print(f"{f.level:8} {f.param:18} {f.value!s:>12}  {f.message}")
    return 1 if any(f.level == "warning" for f in findings) else 0


def _check_config(args) -> int:
    from companion.config.params import CompanionConfig
    from companion.config.schema import load_file

    load_file(CompanionConfig, args.file)
    print(f"{args.file}: OK")
    return 0


def _params(args) -> int:
    from companion.config.params import CompanionConfig
    from companion.config.schema import describe

    for p in describe(CompanionConfig):
        bounds = "" if p["lo"] is None and p["hi"] is None else f"[{p['lo']}, {p['hi']}]"
        print(f"{p['name']:36} {p['type']:18} {p['unit']:16} {bounds:18} {p['desc']}")
    return 0


def _scenarios(args) -> int:
    from sim.scenario import list_scenarios

    print("\n".join(list_scenarios()))
    return 0


def _finite(obj):
    """JSON has no NaN: write null instead."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


_COMMANDS = {"sim": _sim, "run": _run, "replay": _replay, "log": _log, "preflight": _preflight,
             "check-config": _check_config, "params": _params, "scenarios": _scenarios,
             "paper-table": _paper_table}

if __name__ == "__main__":
    sys.exit(main())
