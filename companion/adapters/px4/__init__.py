"""PX4 over MAVLink 2: the live FCU link, its frame conversions and the preflight check."""

from companion.adapters.px4.link import (
    CommandDenied,
    CommandTimeout,
    FrameParser,
    LinkLost,
    OffsetEstimator,
    Px4Error,
    Px4Link,
    SetpointsNotStreaming,
)
from companion.adapters.px4.preflight import Finding, preflight

__all__ = ["CommandDenied", "CommandTimeout", "Finding", "FrameParser", "LinkLost",
           "OffsetEstimator", "Px4Error", "Px4Link", "SetpointsNotStreaming", "preflight"]
