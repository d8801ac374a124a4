"""Parameters of the Zenoh ground link (`live.ground`): where it listens, how it is locked down,
what it publishes, and the geofence every ground command is checked against.

The Zenoh session itself is described by a native Zenoh JSON5 file (`zenoh_config`, real Zenoh
keys: listen endpoints, usrpwd or mutual TLS, the ACL); the parameters here pick the file and
say what the companion insists on before it opens it (explicit listen endpoints, scouting off,
authentication and an ACL present). Pure: loading these does not import zenoh.
"""

from __future__ import annotations

import re

from companion.config.schema import config, param

Vec3 = tuple[float, float, float]
# one key-expression chunk: no separators, wildcards or Zenoh's reserved characters
_CHUNK = re.compile(r"^[A-Za-z0-9_.-]+$")


@config
class GroundLinkConfig:
    enabled: bool = param(False, "", desc="run the Zenoh ground link (telemetry out, commands in)")
    zenoh_config: str = param("configs/zenoh/robot-peer.json5", "",
                              desc="Zenoh JSON5 config of the robot's session (listen endpoints, "
                                   "auth, ACL); relative paths inside it are relative to it")
    listen: tuple[str, ...] = param((), "",
                                    desc="listen endpoints (e.g. tls/192.168.1.10:7447); "
                                         "non-empty: replaces the file's listen/endpoints")
    prefix: str = param("chatpm", "", desc="first key chunk: PREFIX/ROBOT/telemetry/..., "
                        "PREFIX/ROBOT/cmd/...")
    robot: str = param("chatpm-1", "", desc="this robot's key chunk")
    telemetry_hz: float = param(20.0, "Hz", 0.1, 1000.0,
                                "telemetry publication rate, counted in control ticks "
                                "(at most tick_hz)")
    scouting: bool = param(False, "", desc="allow multicast and gossip scouting (off: peers "
                           "are found only through the configured endpoints)")
    require_auth: bool = param(True, "", desc="refuse a listening session without usrpwd "
                               "(dictionary_file) or mutual TLS on every endpoint")
    require_acl: bool = param(True, "", desc="refuse a session without access_control enabled")
    geofence_min_w: Vec3 = param((-2.0, -2.0, 0.0), "m", -100.0, 100.0,
                                 "geofence box, lower corner (world): every commanded position "
                                 "must lie inside")
    geofence_max_w: Vec3 = param((2.0, 2.0, 2.5), "m", -100.0, 100.0,
                                 "geofence box, upper corner (world)")
    max_tasks: int = param(64, "", 1, 10_000, "most tasks in one mission command")
    max_command_bytes: int = param(65536, "B", 64, 16 * 1024 * 1024,
                                   "a larger command payload is rejected unread")

    def check(self) -> list[str]:
        out = []
        for name in ("prefix", "robot"):
            if not _CHUNK.match(getattr(self, name)):
                out.append(f"{name}: {getattr(self, name)!r} must be one key chunk "
                           "(letters, digits, '_', '-', '.'; no '/', '*', '$', '?', '#')")
        for i, (lo, hi) in enumerate(zip(self.geofence_min_w, self.geofence_max_w,
                                         strict=True)):
            if not lo < hi:
                out.append(f"geofence_min_w[{i}] {lo} must be below geofence_max_w[{i}] {hi}")
        for i, ep in enumerate(self.listen):
            if "/" not in ep:
                out.append(f"listen[{i}]: {ep!r} is not a Zenoh endpoint (PROTOCOL/ADDRESS)")
        return out
