"""The mode table, stepped in time."""

from companion.modes import manager as modes
from companion.msgs import FcuStatus, Header

S = 1_000_000_000


def _fcu(offboard=True, armed=True, link_ok=True):
    return FcuStatus(header=Header(stamp_ns=0, recv_ns=0, seq=0, source="px4"), armed=armed,
                     offboard=offboard, link_ok=link_ok)


def test_lockstep_sequence_and_failsafe_recovery():
    m = modes.ModeManager()
    assert m.update(0, False) is None and m.mode == modes.WAIT
    assert m.update(1, True).mode == modes.READY
    assert m.update(2, True).mode == modes.AERIAL  # no PX4 status needed in lockstep
    ev = m.update(3 * S, False)
    assert ev.mode == modes.FAILSAFE and "unhealthy" in ev.reason
    assert m.update(4 * S, True) is None  # healthy, but not long enough yet
    assert m.update(4 * S + S // 2, True) is None
    assert m.update(5 * S, True).mode == modes.AERIAL


def test_live_waits_for_offboard_and_falls_back_to_ready():
    m = modes.ModeManager(require_offboard=True)
    m.update(0, True)
    assert m.mode == modes.READY
    assert m.update(1, True, None) is None
    assert m.update(2, True, _fcu(offboard=False)) is None
    assert m.update(3, True, _fcu(armed=False)) is None
    assert m.update(4, True, _fcu()).mode == modes.AERIAL
    ev = m.update(5, True, _fcu(link_ok=False))
    assert ev.mode == modes.READY and "link" in ev.reason
    assert m.update(6, True, _fcu()).mode == modes.AERIAL
    assert m.update(7, False, _fcu()).mode == modes.FAILSAFE


def test_failsafe_recovery_without_offboard_holds_in_ready():
    """The estimator back after a PX4 link loss (its IMU returns with the link), PX4 in its
    own failsafe, not offboard: READY (hold, stream, wait for offboard again), not one tick of
    AERIAL that the next update takes back."""
    m = modes.ModeManager(require_offboard=True)
    m.update(0, True)
    m.update(1, True, _fcu())
    assert m.update(2, False, _fcu()).mode == modes.FAILSAFE
    assert m.update(3, True, _fcu(offboard=False)) is None
    ev = m.update(3 + S, True, _fcu(offboard=False))
    assert ev.mode == modes.READY and "not in offboard" in ev.reason
    assert m.update(3 + S + 1, True, _fcu(offboard=False)) is None
    assert m.update(3 + S + 2, True, _fcu()).mode == modes.AERIAL


def test_land_request_is_final():
    m = modes.ModeManager()
    m.update(0, True)
    m.update(1, True)
    assert m.mode == modes.AERIAL
    ev = m.request(2, "land", "mission done")
    assert ev.mode == modes.LANDING and ev.reason == "mission done"
    assert m.request(3, "land") is None
    assert m.update(4, False) is None and m.update(5, True) is None
    assert m.mode == modes.LANDING
