"""Mode manager on surfaces, the contact monitor's witnesses and hysteresis, and the mission's
event-driven tasks and whole-body drawing plan."""

from __future__ import annotations

import math

import pytest

from companion.config.params import CompanionConfig
from companion.config.schema import ConfigError, load
from companion.modes import manager as modes
from companion.modes.contact import ContactConfig, ContactMonitor, rim_gap_m
from companion.reference.mission import Mission

S = 1_000_000_000
WALL = {"name": "wall", "point_w": [1.0, 0.0, 1.0], "inclination_deg": 90, "azimuth_deg": 180}


def _manager_in(mode: str) -> modes.ModeManager:
    m = modes.ModeManager()
    m.update(0, True)
    m.update(1, True)
    assert m.mode == modes.AERIAL
    if mode != modes.AERIAL:
        assert m.request(2, "attach").mode == modes.APPROACH
        if mode in (modes.CONTACT, modes.TERRESTRIAL):
            assert m.update(3, True, in_contact=True).mode == modes.CONTACT
        if mode == modes.TERRESTRIAL:
            assert m.update(3 + S, True, in_contact=True, settle_s=0.5).mode == mode
    return m


def test_attach_contact_settle_roll_detach():
    m = _manager_in(modes.TERRESTRIAL)
    assert m.request(10 * S, "detach").mode == modes.DETACH
    assert m.update(10 * S + 1, True) is None  # no contact expected any more: no failsafe
    assert m.request(11 * S, "detached").mode == modes.AERIAL


def test_contact_settles_only_after_settle_time():
    m = _manager_in(modes.CONTACT)
    assert m.update(3 + S // 4, True, in_contact=True, settle_s=0.5) is None
    assert m.mode == modes.CONTACT


@pytest.mark.parametrize("facts, mode, words", [
    ({"in_contact": False}, modes.FAILSAFE_HOLD, "contact lost"),
    ({"in_contact": True, "thrust_exhausted": True}, modes.FAILSAFE_HOLD, "thrust margin"),
])
def test_surface_failsafes(facts, mode, words):
    m = _manager_in(modes.TERRESTRIAL)
    ev = m.update(20 * S, True, **facts)
    assert ev.mode == mode and words in ev.reason
    assert m.update(21 * S, True, in_contact=True) is None  # final until a land request
    assert m.request(22 * S, "land").mode == modes.LANDING


def test_estimator_lost_on_surface_presses_then_leaves_when_back():
    m = _manager_in(modes.TERRESTRIAL)
    assert m.update(20 * S, False, in_contact=True).mode == modes.FAILSAFE_ATTACHED
    assert m.update(21 * S, True, in_contact=True) is None  # healthy, not yet for 1 s
    ev = m.update(22 * S + 1, True, in_contact=True)
    assert ev.mode == modes.FAILSAFE_HOLD


def test_approach_without_contact_gives_up():
    m = _manager_in(modes.APPROACH)
    assert m.request(5 * S, "attach_failed").mode == modes.FAILSAFE_HOLD


def test_rim_gap_closed_form():
    n, point = (-1.0, 0.0, 0.0), (1.0, 0.0, 1.0)
    level = (1.0, 0.0, 0.0, 0.0)
    assert rim_gap_m((0.8, 0.0, 1.0), level, n, point, 0.17, 0.24) == pytest.approx(0.03)
    # yawed 30 deg: the axle leaves the wall's plane, the nearer wheel's rim leads
    c, s = math.cos(math.radians(15)), math.sin(math.radians(15))
    yawed = (c, 0.0, 0.0, s)
    a_x = math.sin(math.radians(30))  # the axle's component along -x... of length 1
    expect = 0.2 - 0.17 * math.cos(math.radians(30)) - 0.24 * a_x
    assert rim_gap_m((0.8, 0.0, 1.0), yawed, n, point, 0.17, 0.24) == pytest.approx(expect)


def _monitor_run(gap_m: float, push_n: float, seconds: float, mon: ContactMonitor,
                 **kw) -> bool:
    """Feed the monitor a vehicle at `gap_m` from a floor, the surface pushing `push_n`."""
    m, thrust = 2.2, 2.2 * 9.8 - push_n
    t = getattr(mon, "_t", 0)
    for _ in range(int(seconds * 250)):
        t += S // 250
        # level on a floor (n = z): the IMU reads (thrust + push) / m
        mon.update(t, 0.004, (0.0, 0.0, 0.17 + gap_m), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1.0),
                   (0.0, 0.0, 0.0), (0.0, 0.0, (thrust + push_n) / m), m, thrust,
                   (0.0, 0.0, 0.0), **kw)
    mon._t = t
    return mon.in_contact


def test_contact_needs_both_witnesses_and_has_hysteresis():
    cfg = load(ContactConfig, {})
    mon = ContactMonitor(cfg, 0.17, 0.24)
    assert not _monitor_run(0.0, 0.0, 0.5, mon)  # touching, but nothing pushes
    assert not _monitor_run(0.05, 3.0, 0.5, mon)  # a push far from the surface: a model error
    assert _monitor_run(0.001, 3.0, 0.5, mon)
    assert _monitor_run(0.008, 3.0, 0.5, mon)  # inside the wider band: still in contact
    assert not _monitor_run(0.03, 3.0, 0.5, mon)


def test_a_prior_plane_bounds_the_gap_loosely_and_a_coasting_pose_not_at_all():
    """Before the MHE has estimated a surface it was not told, its prior plane may be
    centimetres off: the gap counts with prior_gap_slack_m. A push read far from the plane
    (a thrust model error in free air, 0.8 m off the wall) is no contact."""
    cfg = load(ContactConfig, {})
    slack = {"gap_slack_m": cfg.prior_gap_slack_m}
    mon = ContactMonitor(cfg, 0.17, 0.24)
    assert not _monitor_run(0.5, 0.9, 0.5, mon, **slack)
    assert _monitor_run(0.06, 3.0, 0.5, mon, **slack)  # the prior's tilt: still the surface
    mon = ContactMonitor(cfg, 0.17, 0.24)  # coasting: the force balance alone
    assert _monitor_run(0.5, 0.9, 0.5, mon, geometry_ok=False)


def _cfg(mission):
    return load(CompanionConfig, {"surfaces": [WALL], "mission": mission})


def test_mission_refuses_unknown_surfaces_and_bad_sequences():
    with pytest.raises(ConfigError, match="not in `surfaces`"):
        Mission(_cfg([{"kind": "attach", "surface": "roof"}]))
    with pytest.raises(ConfigError, match="detach while not attached"):
        Mission(_cfg([{"kind": "detach", "surface": "wall"}]))


def test_attach_plans_standoff_then_slow_approach_into_the_surface():
    cfg = _cfg([{"kind": "attach", "surface": "wall", "target_w": [1.0, 0.0, 1.15]}])
    m = Mission(cfg)
    m.start_next(0.0, (0.0, 0.0, 1.0))
    cc, r = cfg.contact, cfg.terrestrial.wheel_radius_m
    end = m.sample(m.t_end + 1.0)
    assert end.task_over
    assert end.ref.p_w[0] == pytest.approx(1.0 - r + cc.approach_press_m)
    assert end.ref.yaw == pytest.approx(0.0)  # x_b into the wall
    # the last metres along the normal at the approach speed
    late = m.sample(m.t_end - 0.5)
    assert abs(late.ref.v_w[0]) == pytest.approx(cc.approach_speed_mps, rel=1e-6)


def test_drawing_on_the_wall_keeps_the_heading_and_leaves_the_rest_to_the_arm():
    cfg = _cfg([{"kind": "attach", "surface": "wall", "target_w": [1.0, 0.0, 1.15]},
                {"kind": "circle", "tip": True, "surface": "wall", "center_w": [1.0, 0.0, 1.0],
                 "radius_m": 0.15, "speed_mps": 0.1}])
    m = Mission(cfg)
    m.start_next(0.0, (0.0, 0.0, 1.0))
    m.start_next(0.0, (0.83, 0.0, 1.15))
    lim = math.tan(math.radians(cfg.tip.max_heading_deg))
    worst, rate, prev = 0.0, 0.0, None
    t = 0.0
    while t < m.t_end:
        s = m.sample(t)
        t += 0.02
        if s.tip is None or not s.drawing:  # rolling to the lens' start, the pen-down
            continue
        v, tip = s.ref.v_w, s.tip[0]
        if math.hypot(v[1], v[2]) > 1e-3:
            assert abs(v[1]) <= lim * abs(v[2]) * 1.02 + 1e-4  # the lens' slope
            heading = math.atan(v[1] / v[2]) if v[2] else math.copysign(math.pi / 2, v[1])
            if prev is not None:  # the heading's line turns at the planned rate at most
                rate = max(rate, abs(heading - prev) / 0.02)
            prev = heading
        else:
            prev = None
        assert s.ref.p_w[0] == pytest.approx(1.0 - cfg.terrestrial.wheel_radius_m)
        assert math.hypot(tip[1], tip[2] - 1.0) == pytest.approx(0.15, abs=1e-9)
        worst = max(worst, abs(tip[1] - s.ref.p_w[1]))
    # the arm's share: inside its reach across the body (~0.11 m at the wheels' distance: it
    # draws this plan's 0.109 m on circle-terrestrial-90, max tip error 0.31-0.43 cm on the
    # seeds that keep their heading)
    assert 0.05 < worst < 0.115
    planned = cfg.tip.lens_rate_frac * cfg.terrestrial.max_heading_rate_wall_radps
    assert 0.6 * planned < rate <= 1.02 * planned


def _wall_circle(k: float, head: float):
    """(config, the arm's largest share across, pen-down tip samples, the lens' start) of the
    0.15 m wall circle planned with lens_stretch k and max_heading_deg head; checks the
    lens' invariants on the way."""
    cfg = load(CompanionConfig, {
        "surfaces": [WALL], "tip": {"lens_stretch": k, "max_heading_deg": head},
        "mission": [{"kind": "attach", "surface": "wall", "target_w": [1.0, 0.0, 1.15]},
                    {"kind": "circle", "tip": True, "surface": "wall",
                     "center_w": [1.0, 0.0, 1.0], "radius_m": 0.15, "speed_mps": 0.1}]})
    m = Mission(cfg)
    m.start_next(0.0, (0.0, 0.0, 1.0))
    m.start_next(0.0, (0.83, 0.0, 1.15))
    lim = math.tan(math.radians(head))
    start, down, worst, t = None, [], 0.0, 0.0
    while t < m.t_end:
        s = m.sample(t)
        t += 0.02
        if s.tip is None:  # rolling to the lens' start first
            continue
        p, v, tip = s.ref.p_w, s.ref.v_w, s.tip[0]
        start = start or p
        if not s.drawing:
            down.append(tip)
        else:
            assert math.hypot(tip[1], tip[2] - 1.0) == pytest.approx(0.15, abs=1e-9)
            assert p[2] - 1.0 == pytest.approx(k * (tip[2] - 1.0), abs=1e-9)
            worst = max(worst, abs(tip[1] - p[1]))
        if math.hypot(v[1], v[2]) > 1e-3:
            assert abs(v[1]) <= lim * abs(v[2]) * 1.02 + 1e-4  # the heading limit
    return cfg, worst, down, start


def test_a_stretched_lens_rolls_further_at_a_smaller_heading_and_the_pen_is_carried_down():
    """lens_stretch k: the vehicle's uphill coordinate is k times the tip's (about the
    centre), its slope against it still within the heading limit, and the arm's share across
    smaller at the same heading; the pen-down carries the tip from under the vehicle to the
    stroke's start off the surface, not drawing."""
    cfg, worst, down, start = _wall_circle(1.7, 22.0)
    assert worst < _wall_circle(1.0, 22.0)[1] - 0.01
    assert start[0] == pytest.approx(1.0 - cfg.terrestrial.wheel_radius_m)
    assert down[0] == pytest.approx((1.0, start[1], start[2]), abs=1e-4)
    assert min(x for x, _, _ in down) == pytest.approx(1.0 - cfg.tip.pen_lift_m, abs=1e-3)
    assert down[-1][0] == pytest.approx(1.0, abs=1e-3)
    assert math.hypot(down[-1][1], down[-1][2] - 1.0) == pytest.approx(0.15, abs=2e-3)


def test_a_hold_request_from_the_ground_leaves_the_surface_and_holds():
    m = _manager_in(modes.TERRESTRIAL)
    ev = m.request(30 * S, "hold", "")
    assert ev.mode == modes.FAILSAFE_HOLD and "hold requested" in ev.reason
    assert m.request(31 * S, "hold") is None
