"""A Zenoh session config from a native Zenoh JSON5 file, locked down before it is opened.

Zenoh's own defaults suit a lab, not a robot: a peer listens on every interface (`tcp/[::]:0`)
and multicast and gossip scouting are on. `build_config` loads the file (Zenoh validates its
keys), applies the companion's overrides, resolves relative file paths against the file's
directory (so a config works from any working directory), turns scouting off unless allowed,
restricts `transport/link/protocols` to the protocols of the configured endpoints, and refuses
(a `ConfigError` naming the key and the reason) what would leave the link open: listen endpoints
not given explicitly, no authentication on a listening session, no access control.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import zenoh

from companion.config.schema import ConfigError

log = logging.getLogger("companion.ground")
# keys whose value is a file the session reads
_FILE_KEYS = ("transport/auth/usrpwd/dictionary_file",
              "transport/link/tls/root_ca_certificate",
              "transport/link/tls/listen_certificate", "transport/link/tls/listen_private_key",
              "transport/link/tls/connect_certificate", "transport/link/tls/connect_private_key",
              "transport/auth/pubkey/public_key_file", "transport/auth/pubkey/private_key_file",
              "transport/auth/pubkey/known_keys_file")
_TLS = ("tls", "quic")


def _get(conf: zenoh.Config, key: str) -> Any:
    raw = conf.get_json(key)
    return json.loads(raw) if isinstance(raw, str) else raw


def _set(conf: zenoh.Config, key: str, value: Any) -> None:
    conf.insert_json5(key, json.dumps(value))


def _endpoints(value: Any) -> list[str] | None:
    """A plain list of endpoints, or None when Zenoh's per-mode default (a dict) is in force."""
    return list(value) if isinstance(value, list) else None


def build_config(path: str | Path | None, *, mode: str | None = None,
                 listen: Sequence[str] = (), connect: Sequence[str] = (),
                 scouting: bool = False, require_auth: bool = False,
                 require_acl: bool = False, user: str | None = None,
                 password: str | None = None) -> zenoh.Config:
    where = str(path) if path else "zenoh config"
    problems: list[str] = []
    if path:
        p = Path(path)
        if not p.is_file():
            raise ConfigError([f"no such file ({p.resolve()})"], where)
        try:
            conf = zenoh.Config.from_file(str(p))
        except Exception as e:  # Zenoh's parse or schema error, as its text says
            raise ConfigError([f"not a valid Zenoh config: {e}"], where) from None
        base = p.resolve().parent
    else:
        conf, base = zenoh.Config(), Path.cwd()
    if mode:
        _set(conf, "mode", mode)
    if listen:
        _set(conf, "listen/endpoints", list(listen))
    if connect:
        _set(conf, "connect/endpoints", list(connect))
    if user is not None or password is not None:
        # one insert: Zenoh refuses a user without a password (and the reverse) on each insert
        usrpwd = _get(conf, "transport/auth/usrpwd") or {}
        usrpwd.update({k: v for k, v in (("user", user), ("password", password)) if v is not None})
        _set(conf, "transport/auth/usrpwd", usrpwd)

    for key in _FILE_KEYS:
        value = _get(conf, key)
        if value is None:
            continue
        f = Path(value) if Path(value).is_absolute() else base / value
        if not f.is_file():
            problems.append(f"{key}: no such file {str(f)!r}")
        else:
            _set(conf, key, str(f))

    eff_mode = _get(conf, "mode") or "peer"
    lst = _endpoints(_get(conf, "listen/endpoints"))
    con = _endpoints(_get(conf, "connect/endpoints")) or []
    if eff_mode == "client":
        if lst:
            problems.append("listen/endpoints: a client does not listen; use mode peer or "
                            "router")
        lst = []
    elif lst is None:
        problems.append("listen/endpoints: not set, so Zenoh would listen on every interface; "
                        "list the endpoints (or [] for none)")
        lst = []

    for ep in lst:  # explicit, so allowed; but it is every interface, the internet's too
        if "/0.0.0.0:" in ep or "/[::]:" in ep:
            log.warning("ground link listens on every interface (%s); name the ground "
                        "network's address instead", ep)

    # scouting finds and connects to whatever answers on the network: off unless allowed
    for key in ("scouting/multicast/enabled", "scouting/gossip/enabled"):
        if _get(conf, key) and not scouting:
            problems.append(f"{key}: true, but live.ground.scouting is false")
        elif not scouting:
            _set(conf, key, False)

    protocols = sorted({ep.split("/", 1)[0] for ep in (*lst, *con)})
    if _get(conf, "transport/link/protocols") is None and protocols:
        _set(conf, "transport/link/protocols", protocols)

    if require_auth and lst:
        usrpwd = _get(conf, "transport/auth/usrpwd/dictionary_file") is not None
        mtls = bool(_get(conf, "transport/link/tls/enable_mtls"))
        for ep in lst:
            proto = ep.split("/", 1)[0]
            if not usrpwd and not (mtls and proto in _TLS):
                problems.append(f"listen/endpoints: {ep} would take unauthenticated sessions; "
                                "set transport/auth/usrpwd/dictionary_file, or use tls/ with "
                                "transport/link/tls/enable_mtls")
    if require_acl and not _get(conf, "access_control/enabled"):
        problems.append("access_control/enabled: false; the ground link needs an ACL "
                        "(which user may send which command)")
    if problems:
        raise ConfigError(problems, where)
    return conf


def open_session(conf: zenoh.Config, where: str = "zenoh") -> zenoh.Session:
    """Open, with Zenoh's failure (bad credentials, unreachable router, refused TLS) as a
    ConnectionError: a wrong password or a missing certificate means no session at all."""
    try:
        return zenoh.open(conf)
    except zenoh.ZError as e:
        raise ConnectionError(f"{where}: no Zenoh session: {e}") from None
