"""companion-ground: the ground station's end of the Zenoh link, to watch a robot and command it.

    companion-ground [--zenoh-config FILE] [--connect EP] [--user U --password-file F] CMD
      watch [TOPIC ...] [--count N]     telemetry (state, mode, health, errors) as JSON lines
      mission FILE [--append]           send tasks (YAML or JSON: a list of mission tasks, or a
                                        mapping with `mission:`); replaces the rest by default
      land | hold | resume [--reason R] a mode request (resume: the mission a hold paused,
                                        from where it stopped)
      estop [--reason R]                e-stop: the robot lands and ends the flight

A command prints the robot's answer, {"accepted", "reason", ...}, and exits 0 if accepted,
2 if rejected, 3 without an answer (the ACL dropped it, or no robot serves that key), 1 with
no session (wrong credentials, a missing certificate, nothing listening).
The password comes from --password-file or CHATPM_ZENOH_PASSWORD, never the command line.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import uuid
from pathlib import Path

import orjson
import yaml

from companion.adapters.zenoh.link import TELEMETRY, keys
from companion.adapters.zenoh.session import build_config, open_session
from companion.config.schema import ConfigError

EXIT_REJECTED, EXIT_NO_REPLY = 2, 3


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="companion-ground", description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--zenoh-config", help="Zenoh JSON5 file of this ground session "
                   "(e.g. configs/zenoh/ground.json5); default: a client, scouting off")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="robot endpoint, e.g. tcp/192.168.1.10:7447 (replaces the file's)")
    p.add_argument("--user", help="usrpwd user")
    p.add_argument("--password-file", help="file holding the password (one line)")
    p.add_argument("--prefix", default="chatpm", help="key prefix (live.ground.prefix)")
    p.add_argument("--robot", default="chatpm-1", help="robot name (live.ground.robot)")
    p.add_argument("--timeout", type=float, default=3.0, help="wait this long for an answer, s")
    sub = p.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("watch", help="print telemetry as JSON lines")
    w.add_argument("topics", nargs="*", metavar="TOPIC",
                   help=f"some of {', '.join(TELEMETRY)} (default: all)")
    w.add_argument("--count", type=int, default=0, help="stop after N samples (0: never)")
    m = sub.add_parser("mission", help="send mission tasks")
    m.add_argument("file", help="YAML or JSON: a list of tasks, or a mapping with mission:")
    m.add_argument("--append", action="store_true", help="append instead of replacing")
    for name in ("land", "hold", "resume", "estop"):
        sub.add_parser(name, help=f"send {name}").add_argument("--reason", default="")
    return p


def _password(args) -> str | None:
    if args.password_file:
        return Path(args.password_file).read_text().strip()
    return os.environ.get("CHATPM_ZENOH_PASSWORD")


def _session(args):
    password = _password(args) if args.user else None
    if args.user and password is None:
        raise ConfigError(["--user needs --password-file or CHATPM_ZENOH_PASSWORD"])
    conf = build_config(args.zenoh_config, mode=None if args.zenoh_config else "client",
                        connect=args.connect, user=args.user, password=password)
    return open_session(conf, "ground")


def _tasks(path: str) -> list:
    data = yaml.safe_load(Path(path).read_text())
    if isinstance(data, dict):
        data = data.get("mission", data.get("tasks"))
    if not isinstance(data, list):
        raise ConfigError([f"{path}: expected a list of tasks or a mapping with mission:"])
    return data


def send(session, key: str, body: dict, timeout: float) -> dict | None:
    """One command as a query: the robot's answer, or None if none came."""
    for reply in session.get(key, payload=orjson.dumps(body), timeout=timeout):
        if reply.ok is not None:
            return orjson.loads(reply.ok.payload.to_bytes())
        return {"accepted": False, "reason": f"error reply: {reply.err.payload.to_bytes()!r}"}
    return None


def _watch(session, k: dict[str, str], topics: list[str], count: int) -> int:
    done = threading.Event()
    seen = [0]
    lock = threading.Lock()
    names = {v: t for t, v in k.items() if t in TELEMETRY}

    def on_sample(sample) -> None:
        topic = names.get(str(sample.key_expr), str(sample.key_expr))
        with lock:
            if done.is_set():
                return
            sys.stdout.write(f'{{"topic":"{topic}","data":'
                             f'{sample.payload.to_bytes().decode()}}}\n')
            sys.stdout.flush()
            seen[0] += 1
            if count and seen[0] >= count:
                done.set()

    subs = [session.declare_subscriber(k[t], on_sample) for t in (topics or TELEMETRY)]
    try:
        done.wait()
    except KeyboardInterrupt:
        pass
    finally:
        for s in subs:
            s.undeclare()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.cmd == "watch" and set(args.topics) - set(TELEMETRY):
        parser.error(f"watch: topics are {', '.join(TELEMETRY)}")
    k = keys(args.prefix, args.robot)
    try:
        body: dict = {}
        if args.cmd == "mission":
            body = {"tasks": _tasks(args.file), "append": args.append}
        session = _session(args)
    except (ConfigError, OSError, yaml.YAMLError) as e:  # ConnectionError included
        print(f"companion-ground: {e}", file=sys.stderr)
        return 1
    try:
        if args.cmd == "watch":
            return _watch(session, k, args.topics, args.count)
        if args.cmd in ("land", "hold", "resume"):
            key, body = k["cmd/mode"], {"request": args.cmd, "reason": args.reason}
        elif args.cmd == "estop":
            key, body = k["cmd/estop"], {"reason": args.reason}
        else:
            key = k["cmd/mission"]
        body["id"] = uuid.uuid4().hex[:12]
        answer = send(session, key, body, args.timeout)
        if answer is None:
            print(f"companion-ground: no answer on {key} in {args.timeout} s (not authorised "
                  "for this key, or no robot serving it)", file=sys.stderr)
            return EXIT_NO_REPLY
        print(orjson.dumps(answer).decode())
        return 0 if answer.get("accepted") else EXIT_REJECTED
    finally:
        session.close()


if __name__ == "__main__":
    sys.exit(main())
