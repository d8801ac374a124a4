"""Restart after a crash (kill -9, power, the watchdog): the service that starts again on the same
log directory finds the previous run's log cut short (no MCAP footer), rewrites it into a valid
one beside it (`NAME.recovered.mcap`, at most the last second lost: see `LogConfig`), and says
so in its own log and on stderr before it flies. The torn original is left as it was.
"""

from __future__ import annotations

import logging
from pathlib import Path

from companion.core.clock import Clock
from companion.logging.reader import is_complete, recover
from companion.msgs import Header, ServiceEvent

log = logging.getLogger("companion.service")
SUFFIX = ".recovered.mcap"


def torn_logs(directory: Path, current: Path) -> list[Path]:
    """Logs in `directory` without their footer and not yet recovered (oldest first)."""
    if not directory.is_dir():
        return []
    out = []
    for p in sorted(directory.glob("*.mcap"), key=lambda p: p.stat().st_mtime):
        if p.name.endswith(SUFFIX) or p.resolve() == current.resolve():
            continue
        if p.with_name(p.name[:-len(".mcap")] + SUFFIX).exists() or is_complete(p):
            continue
        out.append(p)
    return out


def recover_logs(paths: list[Path], into, clock: Clock) -> list[Path]:
    """Recover each torn log; a `ServiceEvent` ("log_recovered" or "log_unrecoverable") per
    file goes to the new log `into`. Never raises: a bad old file must not stop a flight."""
    done = []
    for i, src in enumerate(paths, 1):
        dst = src.with_name(src.name[:-len(".mcap")] + SUFFIX)
        t = clock.now_ns()
        hdr = Header(stamp_ns=t, recv_ns=t, seq=i, source="service")
        try:
            res = recover(src, dst)
        except Exception as e:  # noqa: BLE001 -- reported, and the flight goes on
            log.error("previous log %s could not be recovered: %s", src, e)
            into.write(ServiceEvent(header=hdr, kind="log_unrecoverable",
                                    detail=f"{src}: {type(e).__name__}: {e}", count=i), t)
            continue
        span = ("" if res.last_log_time_ns is None
                else f", log time {res.first_log_time_ns} .. {res.last_log_time_ns} ns")
        detail = f"{src} was cut short (a crash): {res.messages} messages{span} -> {dst}"
        log.warning("previous run's log recovered: %s", detail)
        into.write(ServiceEvent(header=hdr, kind="log_recovered", detail=detail, count=i), t)
        done.append(dst)
    return done
