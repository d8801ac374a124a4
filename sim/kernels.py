"""The simulator's per-physics-step arithmetic, compiled by numba: the rigid body's step
(sim/vehicle.py) and PX4's attitude/rate loops and mixer (sim/fcu.py).

Why compiled: written out on Python floats the vehicle's step cost ~12 us and the FCU's update
~10 us, for one to two hundred float operations; CPython's charge per bytecode, not the
arithmetic, was the cost, 10,000 and 4,000 times per simulated second. Each kernel here is one
call of under a microsecond. The arithmetic is the Python code's, operation for operation and in
its order (numba compiles without fast-math: no reassociation, no fused multiply-add), so the
runs are the same bit for bit.

State lives in float64 arrays that the kernels update in place; the classes read them through
properties. Compiled once and cached on disk (`cache=True`, in __pycache__).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

# the GIL held: each call is a microsecond, and releasing it would let the real-time HIL
# simulator's other threads (MAVLink, servo bus) take it for a switch interval (5 ms) at every step
_jit = nb.njit(cache=True, error_model="numpy")

# Vehicle state layout (`Vehicle._x`): what the sensors and the arm read after every step first
P, V, W, Q = 0, 3, 6, 9  # CoM position (world), velocity, body rate (body), q_wb
SF, AW, DW = 13, 16, 19  # outputs: specific force (body), CoM acceleration, body rate derivative
N_READ = 22  # the entries above, read through Vehicle's cache
S, DIST, EXT_F, EXT_T = 22, 26, 29, 32  # rotor speeds, disturbance force, external wrench
IMU_ACC = 35  # sums of specific force and rates since the IMU's last read, and their count
T_FLIGHT = 42
N_STATE = 43


@_jit
def vehicle_step(x, k, dt, u, k_motor):
    """Vehicle.step on the state array x (layout above) with constants k (Vehicle._k's order)
    and motor commands u; k_motor = 1 - exp(-dt / tau_m)."""
    x[T_FLIGHT] += dt
    sag_frac, sag_time, tmax, kappa, drag, m, g = k[0], k[1], k[3], k[4], k[5], k[6], k[7]
    ixx, iyy, izz = k[8], k[9], k[10]
    ly0, ly1, ly2, ly3, lx0, lx1, lx2, lx3 = k[11], k[12], k[13], k[14], k[15], k[16], k[17], k[18]
    xs = x[T_FLIGHT] / sag_time
    sag = 1.0 - sag_frac * (xs if xs < 1.0 else 1.0)
    # rotors: speed fraction through the first-order lag toward sqrt(u * sag), T = T_max s^2
    s0, s1, s2, s3 = x[S], x[S + 1], x[S + 2], x[S + 3]
    u0, u1, u2, u3 = u[0], u[1], u[2], u[3]
    s0 += (math.sqrt((0.0 if u0 < 0.0 else (1.0 if u0 > 1.0 else u0)) * sag) - s0) * k_motor
    s1 += (math.sqrt((0.0 if u1 < 0.0 else (1.0 if u1 > 1.0 else u1)) * sag) - s1) * k_motor
    s2 += (math.sqrt((0.0 if u2 < 0.0 else (1.0 if u2 > 1.0 else u2)) * sag) - s2) * k_motor
    s3 += (math.sqrt((0.0 if u3 < 0.0 else (1.0 if u3 > 1.0 else u3)) * sag) - s3) * k_motor
    x[S], x[S + 1], x[S + 2], x[S + 3] = s0, s1, s2, s3
    t0, t1, t2, t3 = tmax * (s0 * s0), tmax * (s1 * s1), tmax * (s2 * s2), tmax * (s3 * s3)
    total = t0 + t1 + t2 + t3
    # torques about the centre of mass, body axes
    tx = ly0 * t0 + ly1 * t1 + ly2 * t2 + ly3 * t3 + x[EXT_T]
    ty = -(lx0 * t0 + lx1 * t1 + lx2 * t2 + lx3 * t3) + x[EXT_T + 1]
    tz = kappa * (t0 + t1 - t2 - t3) + x[EXT_T + 2]
    qw, qx, qy, qz = x[Q], x[Q + 1], x[Q + 2], x[Q + 3]
    r00 = 1 - 2 * (qy * qy + qz * qz)
    r01 = 2 * (qx * qy - qw * qz)
    r02 = 2 * (qx * qz + qw * qy)
    r10 = 2 * (qx * qy + qw * qz)
    r11 = 1 - 2 * (qx * qx + qz * qz)
    r12 = 2 * (qy * qz - qw * qx)
    r20 = 2 * (qx * qz - qw * qy)
    r21 = 2 * (qy * qz + qw * qx)
    r22 = 1 - 2 * (qx * qx + qy * qy)
    vx, vy, vz = x[V], x[V + 1], x[V + 2]
    # rotor drag: horizontal in body, against the body-frame velocity
    fbx = -drag * (r00 * vx + r10 * vy + r20 * vz)
    fby = -drag * (r01 * vx + r11 * vy + r21 * vz)
    ax = (r00 * fbx + r01 * fby + r02 * total + x[DIST] + x[EXT_F]) / m
    ay = (r10 * fbx + r11 * fby + r12 * total + x[DIST + 1] + x[EXT_F + 1]) / m
    azg = (r20 * fbx + r21 * fby + r22 * total + x[DIST + 2] + x[EXT_F + 2]) / m  # az + g
    az = azg - g
    sfx = r00 * ax + r10 * ay + r20 * azg
    sfy = r01 * ax + r11 * ay + r21 * azg
    sfz = r02 * ax + r12 * ay + r22 * azg
    x[SF], x[SF + 1], x[SF + 2] = sfx, sfy, sfz
    x[AW], x[AW + 1], x[AW + 2] = ax, ay, az
    wx, wy, wz = x[W], x[W + 1], x[W + 2]
    x[IMU_ACC] += sfx
    x[IMU_ACC + 1] += sfy
    x[IMU_ACC + 2] += sfz
    x[IMU_ACC + 3] += wx
    x[IMU_ACC + 4] += wy
    x[IMU_ACC + 5] += wz
    x[IMU_ACC + 6] += 1.0
    vx = vx + ax * dt
    vy = vy + ay * dt
    vz = vz + az * dt
    x[V], x[V + 1], x[V + 2] = vx, vy, vz
    x[P] += vx * dt
    x[P + 1] += vy * dt
    x[P + 2] += vz * dt
    # Euler: I dw = tau - w x I w
    dwx = (tx - (wy * izz * wz - wz * iyy * wy)) / ixx
    dwy = (ty - (wz * ixx * wx - wx * izz * wz)) / iyy
    dwz = (tz - (wx * iyy * wy - wy * ixx * wx)) / izz
    x[DW], x[DW + 1], x[DW + 2] = dwx, dwy, dwz
    wx += dwx * dt
    wy += dwy * dt
    wz += dwz * dt
    x[W], x[W + 1], x[W + 2] = wx, wy, wz
    # q <- normalize(q * (1, w dt / 2)), the product written out
    h = 0.5 * dt
    bx, by, bz = wx * h, wy * h, wz * h
    nw = qw - qx * bx - qy * by - qz * bz
    nx = qw * bx + qx + qy * bz - qz * by
    ny = qw * by - qx * bz + qy + qz * bx
    nz = qw * bz + qx * by - qy * bx + qz
    r = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    x[Q], x[Q + 1], x[Q + 2], x[Q + 3] = nw / r, nx / r, ny / r, nz / r


@_jit
def imu_mean(x):
    """Vehicle.imu_average's sums: (mean specific force, mean body rate, count), the sums
    cleared; the count 0 (and zeros) when no step has run since the last call."""
    a = IMU_ACC
    n = x[a + 6]
    if n == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    r = (x[a] / n, x[a + 1] / n, x[a + 2] / n, x[a + 3] / n, x[a + 4] / n, x[a + 5] / n, n)
    for i in range(a, a + 7):
        x[i] = 0.0
    return r


# FCU state layout (`Fcu._f`)
Q_SP, THRUST_SP, HOVER, LAST_SP, FAILSAFE = 0, 4, 5, 6, 7
LPF = 8  # the gyro filters' (d1, d2) per axis
DTERM, RATE_PREV, INTEG, SAT, U = 14, 17, 20, 23, 26
N_FCU = 30
# FCU constants (`Fcu._c`)
C_ATT_P, C_RATE_P, C_RATE_I, C_RATE_D, C_RATE_MAX = 0, 3, 6, 9, 12
C_LPF = 15  # b0, b1, b2, a1, a2 (the three axes' filters share them)
C_DLPF, C_DT, C_YAW_W, C_INT_LIM, C_LOSS = 20, 21, 22, 23, 24
N_FCU_C = 25
_I_ERR_SCALE = math.radians(400.0)  # see sim/fcu.py


@_jit
def fcu_attitude(c, qw, qx, qy, qz, dw, dx, dy, dz):
    """Fcu._attitude: PX4's AttitudeControl::update (see sim/fcu.py), the rate setpoint."""
    # thrust axes: the third columns of R(q) and R(qd)
    ex = 2.0 * (qx * qz + qw * qy)
    ey = 2.0 * (qy * qz - qw * qx)
    ez = 1.0 - 2.0 * (qx * qx + qy * qy)
    fx = 2.0 * (dx * dz + dw * dy)
    fy = 2.0 * (dy * dz - dw * dx)
    fz = 1.0 - 2.0 * (dx * dx + dy * dy)
    # shortest rotation taking the current thrust axis to the desired one (reduced attitude)
    cx = ey * fz - ez * fy
    cy = ez * fx - ex * fz
    cz = ex * fy - ey * fx
    dot = ex * fx + ey * fy + ez * fz
    if dot > -0.99999:
        rw = 1.0 + dot
        n = math.sqrt(rw * rw + cx * cx + cy * cy + cz * cz)
        rw, rx, ry, rz = rw / n, cx / n, cy / n, cz / n
    else:
        rw, rx, ry, rz = 0.0, 1.0, 0.0, 0.0
    # qd_red = qr * q
    aw = rw * qw - rx * qx - ry * qy - rz * qz
    ax = rw * qx + rx * qw + ry * qz - rz * qy
    ay = rw * qy - rx * qz + ry * qw + rz * qx
    az = rw * qz + rx * qy - ry * qx + rz * qw
    # blend in the yaw with MC_YAW_WEIGHT: qm = conj(qd_red) * qd, its w and z
    mw = aw * dw + ax * dx + ay * dy + az * dz
    mz = aw * dz - ax * dy + ay * dx - az * dw
    if mw < 0.0:
        mw, mz = -mw, -mz
    w = mw if mw < 1.0 else 1.0
    zq = mz if mz < 1.0 else 1.0
    zq = zq if zq > -1.0 else -1.0
    yw = c[C_YAW_W]
    cc, s = math.cos(yw * math.acos(w)), math.sin(yw * math.asin(zq))
    # qd = qd_red * (c, 0, 0, s)
    nw = aw * cc - az * s
    nx = ax * cc + ay * s
    ny = -ax * s + ay * cc
    nz = aw * s + az * cc
    # qe = conj(q) * qd
    ew = qw * nw + qx * nx + qy * ny + qz * nz
    e1 = qw * nx - qx * nw - qy * nz + qz * ny
    e2 = qw * ny + qx * nz - qy * nw - qz * nx
    e3 = qw * nz - qx * ny + qy * nx - qz * nw
    sg = 2.0 if ew >= 0.0 else -2.0
    l0, l1, l2 = c[C_RATE_MAX], c[C_RATE_MAX + 1], c[C_RATE_MAX + 2]
    r0 = sg * e1 * c[C_ATT_P]
    r1 = sg * e2 * c[C_ATT_P + 1]
    r2 = sg * e3 * c[C_ATT_P + 2]
    if yw > 1e-4:
        r2 /= yw  # PX4 compensates the yaw weight in the gain
    return (-l0 if r0 < -l0 else (l0 if r0 > l0 else r0),
            -l1 if r1 < -l1 else (l1 if r1 > l1 else r1),
            -l2 if r2 < -l2 else (l2 if r2 > l2 else r2))


@_jit
def fcu_update(f, c, t_s, qw, qx, qy, qz, g0, g1, g2):
    """Fcu.update: the offboard-loss check, the attitude P, the rate PID and the mixer; the
    motor commands in f[U:U + 4]."""
    if t_s - f[LAST_SP] > c[C_LOSS]:
        f[FAILSAFE] = 1.0
        yaw = math.atan2(2 * (qx * qy + qw * qz), 1 - 2 * (qy * qy + qz * qz))  # yaw_of
        f[Q_SP], f[Q_SP + 1], f[Q_SP + 2], f[Q_SP + 3] = (math.cos(yaw / 2), 0.0, 0.0,
                                                          math.sin(yaw / 2))
        f[THRUST_SP] = 0.9 * f[HOVER]  # descend (land failsafe)
    sp0, sp1, sp2 = fcu_attitude(c, qw, qx, qy, qz, f[Q_SP], f[Q_SP + 1], f[Q_SP + 2],
                                 f[Q_SP + 3])
    # the rate loop (Fcu._rate)
    dt = c[C_DT]
    lim = c[C_INT_LIM]
    a = c[C_DLPF]
    b0, b1, b2, a1, a2 = c[C_LPF], c[C_LPF + 1], c[C_LPF + 2], c[C_LPF + 3], c[C_LPF + 4]
    tq0 = tq1 = tq2 = 0.0
    for i in range(3):
        gyro = g0 if i == 0 else (g1 if i == 1 else g2)
        rate_sp = sp0 if i == 0 else (sp1 if i == 1 else sp2)
        d1, d2 = f[LPF + 2 * i], f[LPF + 2 * i + 1]
        d0 = gyro - a1 * d1 - a2 * d2
        rate = b0 * d0 + b1 * d1 + b2 * d2
        f[LPF + 2 * i + 1], f[LPF + 2 * i] = d1, d0
        accel = (rate - f[RATE_PREV + i]) / dt
        f[RATE_PREV + i] = rate
        dt_i = f[DTERM + i]
        dt_i += a * (accel - dt_i)
        f[DTERM + i] = dt_i
        err = rate_sp - rate
        it = f[INTEG + i]
        tq = c[C_RATE_P + i] * err + it - c[C_RATE_D + i] * dt_i
        if i == 0:
            tq0 = tq
        elif i == 1:
            tq1 = tq
        else:
            tq2 = tq
        if f[SAT + i] == 0.0:
            r = err / _I_ERR_SCALE
            r = 1.0 - r * r
            if not r > 0.0:
                r = 0.0
            it = it + r * c[C_RATE_I + i] * err * dt
            f[INTEG + i] = -lim if it < -lim else (lim if it > lim else it)
    _mix(f, tq0, tq1, tq2, f[THRUST_SP])


@_jit
def _mix(f, r, p, y, thrust):
    """Fcu._mix: roll/pitch first, the collective shifted to fit, yaw with what room is left."""
    r = -1.0 if r < -1.0 else (1.0 if r > 1.0 else r)
    p = -1.0 if p < -1.0 else (1.0 if p > 1.0 else p)
    y = -1.0 if y < -1.0 else (1.0 if y > 1.0 else y)
    a, b = 0.5 * (r + p), 0.5 * (r - p)
    na, nb = -a, -b
    rp0, rp1, rp2, rp3 = na, a, b, nb
    hi = lo = na
    if a > hi:
        hi = a
    if a < lo:
        lo = a
    if b > hi:
        hi = b
    if b < lo:
        lo = b
    if nb > hi:
        hi = nb
    if nb < lo:
        lo = nb
    spread = hi - lo
    sat_rp = spread > 1.0
    if sat_rp:  # not even roll/pitch fit: scale them down
        k = 1.0 / spread
        rp0, rp1, rp2, rp3 = rp0 * k, rp1 * k, rp2 * k, rp3 * k
        hi, lo = hi * k, lo * k
    if hi + thrust > 1.0:
        thrust = 1.0 - hi
    elif lo + thrust < 0.0:
        thrust = -lo
    u0, u1, u2, u3 = thrust + rp0, thrust + rp1, thrust + rp2, thrust + rp3
    m = u0
    for xx in (u1, u2, u3, 1.0 - u0, 1.0 - u1, 1.0 - u2, 1.0 - u3):
        if xx < m:
            m = xx
    room = 2.0 * m
    sat_y = abs(y) > room
    if sat_y:
        y = room if y > 0.0 else -room
    hy = 0.5 * y
    f[SAT] = f[SAT + 1] = 1.0 if sat_rp else 0.0
    f[SAT + 2] = 1.0 if sat_y else 0.0
    f[U], f[U + 1], f[U + 2], f[U + 3] = u0 + hy, u1 + hy, u2 - hy, u3 - hy


@_jit
def fcu_update_plant(f, c, t_s, x, qe, sigma, n0, n1, n2):
    """The engine's FCU cycle: PX4's attitude estimate qmul(q_wb, qe) (Px4Attitude.q_est) and
    the gyro w + sigma * n, from the vehicle's state array x, then fcu_update."""
    aw, ax, ay, az = x[Q], x[Q + 1], x[Q + 2], x[Q + 3]
    bw, bx, by, bz = qe[0], qe[1], qe[2], qe[3]
    fcu_update(f, c, t_s,
               aw * bw - ax * bx - ay * by - az * bz,
               aw * bx + ax * bw + ay * bz - az * by,
               aw * by - ax * bz + ay * bw + az * bx,
               aw * bz + ax * by - ay * bx + az * bw,
               x[W] + sigma * n0, x[W + 1] + sigma * n1, x[W + 2] + sigma * n2)


def warm_up() -> None:
    """Run every kernel once (loads the cached machine code, or compiles it on a new machine)
    so that no step of a run, and no real-time HIL step, pays for it."""
    x, k, u = np.zeros(N_STATE), np.ones(19), np.zeros(4)
    x[Q] = 1.0
    vehicle_step(x, k, 0.001, u, 0.03)
    imu_mean(x)
    f, c = np.zeros(N_FCU), np.ones(N_FCU_C)
    fcu_update(f, c, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    fcu_update_plant(f, c, 0.0, x, (1.0, 0.0, 0.0, 0.0), 0.1, 0.0, 0.0, 0.0)


warm_up()
