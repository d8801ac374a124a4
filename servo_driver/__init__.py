"""Standalone TTL servo-bus driver: Feetech STS and Dynamixel Protocol 2.0 over pyserial.

Layers: ``protocol`` (pure codecs, control tables) -> ``transport`` (serial port, deadlines)
-> ``bus`` (one control cycle per transaction, stale-reply accounting) -> ``servos`` (named
joints in SI units). ``emulator`` plays N servos on a pseudo-terminal for tests and HIL.
This package must not import ``companion``.
"""
