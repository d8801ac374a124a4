"""The Zenoh ground link: telemetry out, envelope-checked commands in, over an authenticated,
access-controlled session (`link.py`, `commands.py`, `session.py`)."""

from companion.adapters.zenoh.commands import Envelope, MissionCommand, Verdict
from companion.adapters.zenoh.link import GroundLink, keys
from companion.adapters.zenoh.session import build_config, open_session

__all__ = ["Envelope", "GroundLink", "MissionCommand", "Verdict", "build_config", "keys",
           "open_session"]
