"""Wheel and tool-tip contact (sim/contact.py) on `sim.vehicle.Vehicle` with its rotors off: the
contact wrench and a test's "thrust" go in through `ext_force_w` / `ext_torque_b`, as the engine
does. Closed forms from the paper's terrestrial model (eq. 9-12)."""

import math
from dataclasses import replace

import numpy as np
import pytest

from companion.config.schema import load
from companion.dynamics.frames import qmul, qrotate
from sim.contact import Contact, ContactTruth, draw_contact_truth, plane_axes
from sim.noise import Normals
from sim.profile import Plane, SimProfile, load_profile
from sim.truth import Truth
from sim.vehicle import Vehicle

PROF = load_profile()
CP = PROF.contact
VEH = replace(PROF.vehicle, dist_sigma_n=0.0)
G = VEH.gravity_mps2
M = 2.22
R = CP.wheel_radius_m
L = CP.half_track_m
IW = CP.wheel_inertia_kgm2
MU_S = CP.static_friction
DT = 1e-3


def _body(com=(0.0, 0.0, 0.0)):
    return Truth(mass_kg=M, inertia_kgm2=(0.025, 0.025, 0.045), com_b=com,
                 rotor_max_thrust_n=11.0, motor_tau_s=0.03, rotor_drag_n_per_mps=0.0,
                 gyro_bias=(0.0, 0.0, 0.0), accel_bias=(0.0, 0.0, 0.0))


def _plane(incl=0.0, az=0.0, point=(0.0, 0.0, 0.0), half=(100.0, 100.0), name="p"):
    return Plane(name=name, point_w=point, inclination_deg=incl, azimuth_deg=az,
                 half_extent_m=half)


def _q_on(plane, heading_deg=0.0):
    """Attitude with z_b along the plane's normal and x_b at `heading_deg` from its u axis (the
    wheels' contact frame of eq. 4: R_w^r = R_z(az) R_y(gamma) R_z(alpha))."""
    az, g = math.radians(plane.azimuth_deg), math.radians(plane.inclination_deg)

    def rot(axis, a):
        s = math.sin(a / 2)
        return (math.cos(a / 2), axis[0] * s, axis[1] * s, axis[2] * s)

    return qmul(qmul(rot((0, 0, 1), az), rot((0, 1, 0), g)),
                rot((0, 0, 1), math.radians(heading_deg)))


class Rig:
    """The vehicle, rotors stopped, with the contact; `push_w` stands in for the thrust."""

    def __init__(self, planes, origin_w, q_wb, v_w=(0.0, 0.0, 0.0), w_b=(0.0, 0.0, 0.0),
                 com=(0.0, 0.0, 0.0), mu_r=CP.rolling_friction):
        body = _body(com)
        self.veh = v = Vehicle(body, VEH, Normals(np.random.default_rng(0)), origin_w)
        v.q = q_wb
        c = qrotate(q_wb, com)
        v.p = [origin_w[0] + c[0], origin_w[1] + c[1], origin_w[2] + c[2]]
        v.v, v.w = list(v_w), list(w_b)
        v.s = [0.0] * 4
        self.contact = Contact(CP, planes, body, DT, ContactTruth(mu_r, MU_S))
        self.info = None

    def step(self, n=1, push_w=(0.0, 0.0, 0.0)):
        v, c = self.veh, self.contact
        for _ in range(n):
            f, t, self.info = c.step_forces(v.p, v.v, v.q, v.w)
            v.ext_force_w = (f[0] + push_w[0], f[1] + push_w[1], f[2] + push_w[2])
            v.ext_torque_b = t
            v.step(DT, (0.0, 0.0, 0.0, 0.0))
        return self.info


def _on(plane, heading_deg=0.0, lift=0.0, **kw):
    """A rig with both wheels just touching `plane` (plus `lift` along its normal)."""
    n, _, _ = plane_axes(plane)
    o = tuple(plane.point_w[i] + (R + lift) * n[i] for i in range(3))
    return Rig([plane], o, _q_on(plane, heading_deg), **kw)


def _dot(a, b):
    return sum(x * y for x, y in zip(a, b, strict=True))


# ----------------------------------------------------------------------------- normal force
@pytest.mark.parametrize("incl, press_n", [(0.0, 0.0), (60.0, 0.0), (60.0, 12.0), (90.0, 25.0)])
def test_static_weight_sinks_the_wheels_less_than_a_millimetre(incl, press_n):
    """Floor; 60 deg slope and 90 deg wall held by thrust (up-slope m g sin(gamma), plus
    pressing into the surface); the CoM off-centre splits the load by the lever rule."""
    plane = _plane(incl)
    n, u, _ = plane_axes(plane)
    com = (0.0, 0.004, -0.003)
    rig = _on(plane, com=com)
    push = tuple(M * G * math.sin(math.radians(incl)) * (-u[i]) - press_n * n[i]
                 for i in range(3))
    depth = []
    for _ in range(1500):
        info = rig.step(push_w=push)
        depth.append(max(w.penetration_m for w in info))
    fn = [w.normal_force_n for w in info]
    load_n = M * G * math.cos(math.radians(incl)) + press_n
    assert all(w.in_contact and w.plane == "p" and not w.slipping for w in info)
    assert max(depth) < 1e-3
    assert sum(fn) == pytest.approx(load_n, rel=1e-3)
    # wheel 0 is at +l y_b, the CoM 4 mm toward it: it carries (l + 4 mm) / 2l of the load
    assert fn[0] / sum(fn) == pytest.approx((L + com[1]) / (2 * L), abs=2e-3)
    assert math.hypot(*rig.veh.v) < 1e-4


def test_drop_at_half_a_metre_per_second_does_not_bounce():
    rig = _on(_plane(0.0), lift=0.002, v_w=(0.0, 0.0, -0.5))
    touched, z, fn_min = False, [], math.inf
    for _ in range(1000):
        info = rig.step()
        if not touched:
            touched = all(w.in_contact for w in info)
            continue
        assert all(w.in_contact for w in info)  # once down, it stays down
        fn_min = min(fn_min, *(w.normal_force_n for w in info))
        assert max(w.penetration_m for w in info) < 1e-3
        z.append(rig.veh.p[2])
    assert touched and fn_min > 0.0  # it never pulled and never left
    # at least critically damped: from the deepest point it creeps back to rest, never above
    k = z.index(min(z))
    assert all(b >= a - 1e-9 for a, b in zip(z[k:], z[k + 1:], strict=False))
    assert max(z[k:]) <= z[-1] + 1e-9 and abs(rig.veh.v[2]) < 1e-5
    # rest: the weight over both springs (the implicit step learns gravity, no bias)
    assert R - z[-1] == pytest.approx(M * G / (2 * CP.normal_stiffness_n_per_m), rel=1e-3)


def test_tilted_drop_onto_one_wheel_settles_on_both():
    """The light roll mode (0.025 kg m^2 at 0.24 m) against the stiff wheels: stable."""
    plane = _plane(0.0)
    roll = math.radians(8.0)
    q = (math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0)
    rig = Rig([plane], (0.0, 0.0, R + L * math.sin(roll) + 0.001), q, v_w=(0.0, 0.0, -0.5))
    for _ in range(2000):
        info = rig.step()
        assert max(w.penetration_m for w in info) < 2e-3
    assert all(w.in_contact for w in info)
    assert math.hypot(*rig.veh.w) < 1e-3 and math.hypot(*rig.veh.v) < 1e-3


def test_no_contact_above_or_far_behind_the_plane():
    assert not any(w.in_contact for w in _on(_plane(), lift=0.001).step())
    plane = _plane()
    rig = Rig([plane], (0.0, 0.0, R - 1.5 * CP.max_depth_m), _q_on(plane))
    f, t, info = rig.contact.step_forces(rig.veh.p, rig.veh.v, rig.veh.q, rig.veh.w)
    assert f == (0.0, 0.0, 0.0) and not any(w.in_contact for w in info)


# ------------------------------------------------------------------------------------ rolling
@pytest.mark.parametrize("mu_r", [CP.rolling_friction * 0.7, CP.rolling_friction * 1.3])
def test_rolling_down_a_30_degree_slope_matches_eq_10_and_9(mu_r):
    """From rest, no thrust: (m + 2 I_wh / r^2) a = m g (sin(gamma) - mu_r cos(gamma))."""
    gamma = math.radians(30.0)
    rig = _on(_plane(30.0), mu_r=mu_r)
    x0 = qrotate(rig.veh.q, (1.0, 0.0, 0.0))
    rig.step(200)  # the wheels spin up and settle into rolling
    v1 = _dot(rig.veh.v, x0)
    info = rig.step(800)
    a = (_dot(rig.veh.v, x0) - v1) / 0.8
    expect = G * (math.sin(gamma) - mu_r * math.cos(gamma)) / (1.0 + 2 * IW / (M * R * R))
    assert a == pytest.approx(expect, rel=2e-3)  # the inertia term alone is 1.2 %
    assert all(w.in_contact and not w.slipping for w in info)
    assert all(w.rolling_force_n < 0.0 for w in info)  # the ground holds it back
    # pure rolling: rim speed r Omega is the hub speed (which the step has since advanced)
    assert info[0].spin_radps * R == pytest.approx(_dot(rig.veh.v, x0), abs=2 * a * DT)
    assert abs(rig.veh.v[1]) < 1e-6 and math.hypot(*rig.veh.w) < 1e-6


def test_rolling_across_a_slope_does_not_slip_sideways():
    """Heading 30 deg off the fall line: the lateral pull m g sin(gamma) sin(alpha) is under
    mu_s F_n, so the wheels go where they point (eq. 12b); the downhill wheel carries more and
    its larger rolling resistance turns the vehicle (eq. 9b), which the paper's model has."""
    rig = _on(_plane(30.0), 30.0)
    rig.step(20)  # it starts just touching: the first step falls freely
    for _ in range(1000):
        info = rig.step()
        y_b = qrotate(rig.veh.q, (0.0, 1.0, 0.0))
        assert abs(_dot(rig.veh.v, y_b)) < 1e-3
    assert all(w.in_contact and not w.slipping for w in info)
    assert info[0].normal_force_n > info[1].normal_force_n
    assert math.hypot(*rig.veh.v) > 2.0


def test_turning_in_place_is_resisted_by_eq_11_and_9b():
    """Spinning about the floor's normal: (I_zz + 2 I_wh l^2 / r^2) alpha'' = -2 l mu_r F_n."""
    mu_r = CP.rolling_friction
    rig = _on(_plane(0.0), w_b=(0.0, 0.0, 2.0), mu_r=mu_r)
    rig.step(50)
    w1 = rig.veh.w[2]
    rig.step(300)
    dw = (rig.veh.w[2] - w1) / 0.3
    expect = -2 * L * mu_r * (M * G / 2) / (0.045 + 2 * IW * L * L / (R * R))
    assert dw == pytest.approx(expect, rel=5e-3)  # the wheels' share is 3.5 %
    assert math.hypot(rig.veh.v[0], rig.veh.v[1]) < 1e-3


def test_rolling_resistance_holds_a_gentle_slope():
    """tan(gamma) < mu_r: the Coulomb rolling resistance holds it at rest (stiction)."""
    rig = _on(_plane(1.0), mu_r=0.03)  # tan 1 deg = 0.017
    rig.step(1000)
    assert math.hypot(*rig.veh.v) < 1e-4
    assert rig.info[0].spin_radps == 0.0


# ------------------------------------------------------------------------------ lateral slip
@pytest.mark.parametrize("ratio", [0.5, 0.95])
def test_lateral_push_below_the_static_limit_does_not_slide(ratio):
    """The push at the CoM, r above the contacts, loads the far wheel: at 0.95 the near one
    is at its own cap and the far one holds the rest."""
    rig = _on(_plane(0.0))
    rig.step(100)
    push = (0.0, ratio * MU_S * M * G, 0.0)
    rig.step(500, push_w=push)
    y1 = rig.veh.p[1]
    info = rig.step(500, push_w=push)
    assert rig.veh.p[1] == pytest.approx(y1, abs=1e-6)  # no creep
    assert not info[0].slipping
    assert abs(rig.veh.v[1]) < 1e-6
    assert abs(rig.veh.p[1]) < 1e-3  # the stick springs' offset and what slid getting there
    assert sum(w.lateral_force_n for w in info) == pytest.approx(-push[1], rel=1e-3)


def test_lateral_push_above_the_static_limit_slides():
    rig = _on(_plane(0.0))
    rig.step(100)
    push = (0.0, 1.3 * MU_S * M * G, 0.0)
    rig.step(100, push_w=push)
    v1 = rig.veh.v[1]
    info = rig.step(500, push_w=push)
    a = (rig.veh.v[1] - v1) / 0.5
    assert all(w.slipping for w in info)
    assert a == pytest.approx((push[1] - MU_S * M * G) / M, rel=1e-2)
    assert sum(w.lateral_force_n for w in info) == pytest.approx(
        -MU_S * sum(w.normal_force_n for w in info), rel=1e-6)


@pytest.mark.parametrize("press_n, holds", [(45.0, True), (30.0, False)])
def test_on_a_wall_sideways_friction_alone_carries_the_weight_if_pressed_enough(press_n, holds):
    """90 deg wall, axle along the fall line: the weight is all lateral, mu_s F_n = 27 N
    holds 21.8 N, 18 N does not."""
    wall = _plane(90.0, 180.0, point=(1.0, 0.0, 1.0))
    n, _, _ = plane_axes(wall)
    press = tuple(-press_n * x for x in n)
    rig = _on(wall, 90.0)
    rig.step(50, push_w=press)
    z1, vz1 = rig.veh.p[2], rig.veh.v[2]
    info = rig.step(500, push_w=press)
    assert sum(w.normal_force_n for w in info) == pytest.approx(press_n, rel=1e-3)
    if holds:
        assert not any(w.slipping for w in info)
        assert abs(rig.veh.p[2] - z1) < 1e-5
    else:
        assert all(w.slipping for w in info)
        a = G - MU_S * press_n / M  # it slides down with kinetic friction mu_s F_n
        assert (vz1 - rig.veh.v[2]) / 0.5 == pytest.approx(a, rel=1e-2)


# ------------------------------------------------------------------------------------ extent
def test_contact_ends_with_the_plane():
    """A floor 1 m long in u: rolling off its end the wheels lose contact and the vehicle
    falls; a wheel over the side edge carries nothing while the other does."""
    plane = _plane(0.0, half=(1.0, 1.0))
    rig = _on(plane, v_w=(1.0, 0.0, 0.0))
    seen = []
    rig.step(5)  # it starts just touching
    for _ in range(1500):
        info = rig.step()
        cp_x = rig.veh.p[0]  # the contact points are under the hubs, level with the CoM
        seen.append((cp_x, info[0].in_contact, info[1].in_contact))
    assert all(a and b for x, a, b in seen if x < 0.99)
    assert all(not a and not b for x, a, b in seen if x > 1.001)
    assert rig.veh.p[2] < R - 0.1  # it fell off the end

    side = Rig([plane], (0.0, 1.0, R - 0.001), _q_on(plane))  # wheel 0 at y = 1.24
    info = side.step()
    assert not info[0].in_contact and info[0].normal_force_n == 0.0
    assert info[1].in_contact and info[1].normal_force_n > 0.0


def test_planes_load_from_a_scenario_profile_and_draw_the_truth_frictions():
    prof = load(SimProfile, {"planes": [{"name": "wall", "point_w": [1, 0, 0.5],
                                         "inclination_deg": 90, "azimuth_deg": 180,
                                         "half_extent_m": [0.5, 1.0]}]})
    n, u, v = plane_axes(prof.planes[0])
    assert n == pytest.approx((-1.0, 0.0, 0.0), abs=1e-12)  # faces -x, toward the vehicle
    assert u == pytest.approx((0.0, 0.0, -1.0), abs=1e-12)  # downhill: down the wall
    assert v == pytest.approx((0.0, -1.0, 0.0), abs=1e-12)
    c = Contact.from_profile(prof, _body(), np.random.default_rng(1))
    assert c.h == pytest.approx(1e-3) and c.surfaces[0].name == "wall"
    mus = [draw_contact_truth(CP, np.random.default_rng(s)).rolling_friction for s in range(300)]
    assert min(mus) >= 0.021 and max(mus) <= 0.039
    assert min(mus) < 0.022 and max(mus) > 0.038  # uniform over the whole +-30 %
    assert Contact.from_profile(prof, _body()).truth.rolling_friction == CP.rolling_friction


# -------------------------------------------------------------------------------------- tip
def test_tip_force_normal_friction_and_extent():
    wall = _plane(90.0, 180.0, point=(1.0, 0.0, 1.0), half=(0.5, 0.5))  # faces -x
    c = Contact(CP, [wall], _body(), DT)
    f, info = c.tip_force((1.001, 0.2, 1.1), (0.0, 0.0, 0.0))  # 1 mm into the board
    k = CP.tip_stiffness_n_per_m
    assert f == pytest.approx((-k * 1e-3, 0.0, 0.0))
    assert info.in_contact and info.plane == "p" and not info.sliding
    # drawing at 0.1 m/s along +z: sliding friction mu F_n against the motion
    f, info = c.tip_force((1.001, 0.2, 1.1), (0.0, 0.0, 0.1))
    assert f == pytest.approx((-k * 1e-3, 0.0, -CP.tip_friction * k * 1e-3))
    assert info.sliding
    # slow: viscous below mu F_n / c_t (the regularised Coulomb)
    f, _ = c.tip_force((1.001, 0.2, 1.1), (0.0, 0.001, 0.0))
    assert f[1] == pytest.approx(-CP.tip_tangent_damping_ns_per_m * 0.001)
    # pulled away faster than k d / c: no force (it never pulls)
    f, info = c.tip_force((1.001, 0.2, 1.1), (-0.2, 0.0, 0.0))
    assert f == (0.0, 0.0, 0.0) and not info.in_contact
    # off the board, or in front of it
    assert c.tip_force((1.001, 0.2, 1.6), (0.0, 0.0, 0.0))[0] == (0.0, 0.0, 0.0)
    assert c.tip_force((0.999, 0.2, 1.1), (0.0, 0.0, 0.0))[0] == (0.0, 0.0, 0.0)
